//! NIfTI-1 single files (`.nii`, `.nii.gz`): a 348-byte binary header, then the voxels at
//! `vox_offset`.
//!
//! The byte order is the one in which `sizeof_hdr` reads 348. Fields used: `dim` (up to 7; a
//! 4D+ file gives its first 3D volume), `datatype` (2 u8, 4 i16, 8 i32, 16 f32, 64 f64, 256 i8,
//! 512 u16, 768 u32), `pixdim[1..=3]` (absolute values; 0 or non-finite read as 1),
//! `vox_offset`, `scl_slope`/`scl_inter` (slope 0 means none; the value range and the float
//! mapping are in scaled units), and the magic `n+1`. Header pairs (`ni1`, `.hdr` + `.img`) are
//! not supported. The writer emits `vox_offset` 352, no extensions, the stored 8/16-bit type,
//! pixdim as f32 (so spacing round-trips exactly only when it is an f32 value); a volume with a
//! patient frame (DICOM) also gets `qform` and `sform` (code 1, scanner anatomical) in NIfTI's
//! RAS+ millimetres (LPS with x and y negated), and its value mapping as `scl_slope` and
//! `scl_inter`.

use std::io::{Read, Write};
use std::path::Path;

use crate::error::{Error, Result};
use crate::volume::{SourceInfo, SourceType, Volume};

use super::convert::{data_bytes, is_gzip, rename, voxel_bytes, voxels_from_bytes};
use super::{DataLayout, Endian, read_head};

/// The header size, and the value of its first field.
const HEADER: usize = 348;
/// Where the voxels start in the files we write (header + 4-byte extension flag).
const WRITE_OFFSET: usize = 352;

/// True when `head` is the start of a single-file NIfTI-1 header in either byte order.
pub fn looks_like(head: &[u8]) -> bool {
    head.len() >= HEADER
        && (head[..4] == 348i32.to_le_bytes() || head[..4] == 348i32.to_be_bytes())
        && &head[344..347] == b"n+1"
}

/// A little reader of header fields in one byte order.
struct Fields<'a> {
    h: &'a [u8],
    endian: Endian,
}

impl Fields<'_> {
    fn i16(&self, at: usize) -> i16 {
        let b = [self.h[at], self.h[at + 1]];
        match self.endian {
            Endian::Little => i16::from_le_bytes(b),
            Endian::Big => i16::from_be_bytes(b),
        }
    }

    fn f32(&self, at: usize) -> f32 {
        let b = [self.h[at], self.h[at + 1], self.h[at + 2], self.h[at + 3]];
        match self.endian {
            Endian::Little => f32::from_le_bytes(b),
            Endian::Big => f32::from_be_bytes(b),
        }
    }
}

/// What the header says.
struct Header {
    endian: Endian,
    dims: [u32; 3],
    volumes: u64,
    ty: SourceType,
    spacing: [f64; 3],
    offset: u64,
    scale: Option<(f64, f64)>,
}

fn parse_header(path: &Path, h: &[u8]) -> Result<Header> {
    if h.len() < HEADER {
        return Err(Error::volume(
            path,
            format!(
                "truncated: {} bytes is shorter than the 348-byte NIfTI-1 header",
                h.len()
            ),
        ));
    }
    let endian = if h[..4] == 348i32.to_le_bytes() {
        Endian::Little
    } else if h[..4] == 348i32.to_be_bytes() {
        Endian::Big
    } else {
        return Err(Error::volume(
            path,
            "not NIfTI-1: sizeof_hdr is not 348 in either byte order",
        ));
    };
    match &h[344..348] {
        b"n+1\0" => {}
        b"ni1\0" => {
            return Err(Error::volume(
                path,
                "NIfTI-1 header pairs (.hdr + .img) are not supported",
            ));
        }
        m => {
            return Err(Error::volume(
                path,
                format!("not NIfTI-1: magic {m:?} is not `n+1`"),
            ));
        }
    }
    let f = Fields { h, endian };
    let ndim = f.i16(40);
    if !(1..=7).contains(&ndim) {
        return Err(Error::volume(path, format!("dim[0] = {ndim} is not 1..=7")));
    }
    let mut dims = [1u32; 3];
    let mut volumes = 1u64;
    for i in 1..=ndim as usize {
        let d = f.i16(40 + 2 * i);
        let d = u32::try_from(d)
            .map_err(|_| Error::volume(path, format!("dim[{i}] = {d} is negative")))?;
        if i <= 3 {
            dims[i - 1] = d;
        } else {
            volumes = volumes.saturating_mul(u64::from(d));
        }
    }
    let code = f.i16(70);
    let ty = match code {
        2 => SourceType::U8,
        4 => SourceType::I16,
        8 => SourceType::I32,
        16 => SourceType::F32,
        64 => SourceType::F64,
        256 => SourceType::I8,
        512 => SourceType::U16,
        768 => SourceType::U32,
        _ => {
            return Err(Error::volume(
                path,
                format!("datatype {code} is not supported"),
            ));
        }
    };
    let spacing = [1, 2, 3].map(|i| {
        let s = f64::from(f.f32(76 + 4 * i)).abs();
        if s.is_finite() && s > 0.0 { s } else { 1.0 }
    });
    let vox_offset = f.f32(108);
    if !(vox_offset.is_finite() && vox_offset >= HEADER as f32 && vox_offset.fract() == 0.0) {
        return Err(Error::volume(
            path,
            format!("vox_offset {vox_offset} is not a whole number >= 348"),
        ));
    }
    let slope = f64::from(f.f32(112));
    let inter = f64::from(f.f32(116));
    let scale = (slope != 0.0 && slope.is_finite())
        .then_some((slope, if inter.is_finite() { inter } else { 0.0 }))
        .filter(|&s| s != (1.0, 0.0));
    Ok(Header {
        endian,
        dims,
        volumes,
        ty,
        spacing,
        offset: vox_offset as u64,
        scale,
    })
}

/// Where an uncompressed `.nii`'s voxels lie (its first 3D volume), from the 348-byte header
/// alone: for paged reads.
///
/// # Errors
/// As [`load`] for the header; [`Error::Volume`] for a gzipped file.
pub fn layout(path: &Path) -> Result<DataLayout> {
    let head = read_head(path, HEADER)?;
    if is_gzip(&head) {
        return Err(Error::volume(
            path,
            "a gzipped NIfTI cannot be read in bricks: gunzip it to a .nii first",
        ));
    }
    let header = parse_header(path, &head)?;
    Ok(DataLayout {
        data_path: path.to_path_buf(),
        offset: header.offset,
        dims: header.dims,
        source_type: header.ty,
        endian: header.endian,
        scale: header.scale,
        spacing: header.spacing,
        format: "NIfTI-1".into(),
    })
}

/// Loads a `.nii` or `.nii.gz` file.
///
/// # Errors
/// [`Error::Volume`] for a malformed or unsupported header, corrupt gzip, or fewer voxel bytes
/// than the header declares; [`Error::Io`] when the file cannot be read.
pub fn load(path: &Path) -> Result<Volume> {
    let file = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let gzip = is_gzip(&file);
    let (bytes, header) = if gzip {
        let mut stream = flate2::read::MultiGzDecoder::new(&file[..]);
        let corrupt = |e: std::io::Error| Error::volume(path, format!("corrupt gzip data: {e}"));
        let mut head = Vec::with_capacity(HEADER);
        (&mut stream)
            .take(HEADER as u64)
            .read_to_end(&mut head)
            .map_err(corrupt)?;
        let header = parse_header(path, &head)?;
        let total = header
            .offset
            .checked_add(data_bytes(path, header.dims, header.ty)?)
            .ok_or_else(|| Error::volume(path, "vox_offset plus data overflows"))?;
        let mut bytes = head;
        bytes.reserve(total.min(file.len() as u64 * 8) as usize);
        stream
            .take(total - HEADER as u64 + 1)
            .read_to_end(&mut bytes)
            .map_err(corrupt)?;
        if bytes.len() as u64 > total {
            return Err(Error::volume(
                path,
                format!("gzip stream holds more than the {total} bytes the header declares"),
            ));
        }
        (bytes, header)
    } else {
        let header = parse_header(path, &file)?;
        (file, header)
    };
    let needed = data_bytes(path, header.dims, header.ty)?;
    let count = needed / header.ty.size() as u64;
    let offset = usize::try_from(header.offset).unwrap_or(usize::MAX);
    let (voxels, value_range) = voxels_from_bytes(
        path,
        bytes,
        offset,
        header.ty,
        header.endian,
        count,
        header.scale,
    )?;
    let mut format = format!("NIfTI-1{}", if gzip { " (gzip)" } else { "" });
    if header.volumes > 1 {
        format.push_str(&format!(", first of {} volumes", header.volumes));
    }
    let info = SourceInfo {
        format,
        source_type: header.ty,
        value_range,
        credits: Vec::new(),
    };
    Volume::new(
        &path.display().to_string(),
        header.dims,
        header.spacing,
        voxels,
        info,
    )
    .map_err(|e| rename(e, path))
}

/// The quaternion (b, c, d) with a >= 0 of the rotation whose columns are `axes` (NIfTI-1's
/// qform; the standard conversion, branching on the largest diagonal term for precision).
fn quaternion_bcd(axes: &[[f64; 3]; 3]) -> [f64; 3] {
    let m = |r: usize, c: usize| axes[c][r];
    let trace = m(0, 0) + m(1, 1) + m(2, 2);
    let (a, b, c, d) = if trace > 0.0 {
        let s = (trace + 1.0).sqrt() * 2.0;
        (
            s / 4.0,
            (m(2, 1) - m(1, 2)) / s,
            (m(0, 2) - m(2, 0)) / s,
            (m(1, 0) - m(0, 1)) / s,
        )
    } else if m(0, 0) > m(1, 1) && m(0, 0) > m(2, 2) {
        let s = (1.0 + m(0, 0) - m(1, 1) - m(2, 2)).sqrt() * 2.0;
        (
            (m(2, 1) - m(1, 2)) / s,
            s / 4.0,
            (m(0, 1) + m(1, 0)) / s,
            (m(0, 2) + m(2, 0)) / s,
        )
    } else if m(1, 1) > m(2, 2) {
        let s = (1.0 + m(1, 1) - m(0, 0) - m(2, 2)).sqrt() * 2.0;
        (
            (m(0, 2) - m(2, 0)) / s,
            (m(0, 1) + m(1, 0)) / s,
            s / 4.0,
            (m(1, 2) + m(2, 1)) / s,
        )
    } else {
        let s = (1.0 + m(2, 2) - m(0, 0) - m(1, 1)).sqrt() * 2.0;
        (
            (m(1, 0) - m(0, 1)) / s,
            (m(0, 2) + m(2, 0)) / s,
            (m(1, 2) + m(2, 1)) / s,
            s / 4.0,
        )
    };
    let sign = if a < 0.0 { -1.0 } else { 1.0 };
    [b * sign, c * sign, d * sign]
}

/// Writes `volume` as `.nii` (or gzipped when the name ends `.gz`) in `endian` order.
///
/// # Errors
/// [`Error::Volume`] when a dimension does not fit NIfTI's 16-bit `dim`; [`Error::Io`] when
/// writing fails.
pub fn save(volume: &Volume, path: &Path, endian: Endian) -> Result<()> {
    let mut h = vec![0u8; WRITE_OFFSET];
    let put =
        |h: &mut Vec<u8>, at: usize, bytes: &[u8]| h[at..at + bytes.len()].copy_from_slice(bytes);
    let i16b = |v: i16| match endian {
        Endian::Little => v.to_le_bytes(),
        Endian::Big => v.to_be_bytes(),
    };
    let f32b = |v: f32| match endian {
        Endian::Little => v.to_le_bytes(),
        Endian::Big => v.to_be_bytes(),
    };
    let i32b = |v: i32| match endian {
        Endian::Little => v.to_le_bytes(),
        Endian::Big => v.to_be_bytes(),
    };
    put(&mut h, 0, &i32b(HEADER as i32));
    let dims: Vec<i16> = volume
        .dims
        .iter()
        .map(|&d| i16::try_from(d))
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| Error::volume(path, "NIfTI-1 dimensions must be at most 32767"))?;
    for (i, d) in [3, dims[0], dims[1], dims[2], 1, 1, 1, 1]
        .into_iter()
        .enumerate()
    {
        put(&mut h, 40 + 2 * i, &i16b(d));
    }
    let (code, bits) = if volume.voxels.bytes_per_voxel() == 1 {
        (2, 8)
    } else {
        (512, 16)
    };
    put(&mut h, 70, &i16b(code));
    put(&mut h, 72, &i16b(bits));
    let [sx, sy, sz] = volume.spacing.map(|s| s as f32);
    for (i, p) in [1.0, sx, sy, sz, 0.0, 0.0, 0.0, 0.0]
        .into_iter()
        .enumerate()
    {
        put(&mut h, 76 + 4 * i, &f32b(p));
    }
    put(&mut h, 108, &f32b(WRITE_OFFSET as f32));
    put(&mut h, 112, &f32b(1.0));
    if let Some(p) = &volume.patient {
        let (slope, inter) = p.value_from_stored;
        if slope != 0.0 {
            put(&mut h, 112, &f32b(slope as f32));
            put(&mut h, 116, &f32b(inter as f32));
        }
        // RAS = diag(-1, -1, 1) LPS; a rotation stays a rotation (determinant +1, qfac 1).
        let ras = |v: [f64; 3]| [-v[0], -v[1], v[2]];
        let axes = p.axes_lps.map(ras);
        let origin = ras(p.origin_lps);
        put(&mut h, 252, &i16b(1));
        put(&mut h, 254, &i16b(1));
        let [b, c, d] = quaternion_bcd(&axes);
        for (i, v) in [b, c, d, origin[0], origin[1], origin[2]]
            .into_iter()
            .enumerate()
        {
            put(&mut h, 256 + 4 * i, &f32b(v as f32));
        }
        for (row, at) in [280, 296, 312].into_iter().enumerate() {
            for (col, (axis, s)) in axes.iter().zip(volume.spacing).enumerate() {
                put(&mut h, at + 4 * col, &f32b((axis[row] * s) as f32));
            }
            put(&mut h, at + 12, &f32b(origin[row] as f32));
        }
    }
    h[123] = 2; // xyzt_units: millimetres
    put(&mut h, 148, b"written by vkvol");
    put(&mut h, 344, b"n+1\0");
    h.extend(voxel_bytes(&volume.voxels, endian));
    let gzip = path.to_string_lossy().to_ascii_lowercase().ends_with(".gz");
    let out = if gzip {
        let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
        enc.write_all(&h)
            .and_then(|_| enc.finish())
            .map_err(|e| Error::io(path, e))?
    } else {
        h
    };
    std::fs::write(path, out).map_err(|e| Error::io(path, e))
}
