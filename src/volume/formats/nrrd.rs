//! NRRD: attached (`.nrrd`, data after the blank line) and detached (`.nhdr` with
//! `data file:`), encodings `raw` and `gzip`.
//!
//! Fields read: `dimension` (3, or 2 read as one slice), `type` (every alias of the NRRD spec
//! for 8-, 16- and 32-bit integers, `float`, `double`), `sizes`, `endian`, `encoding`,
//! `spacings` or else `space directions` (spacing = length of each direction vector; `none` and
//! `nan` give 1), `byte skip` (`-1` = data at the end of a raw file) and `line skip`. Key/value
//! pairs (`key:=value`) and comments are ignored; unknown fields too. The writer emits
//! `NRRD0004` with raw encoding, the stored 8/16-bit type and `spacings`.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::volume::{SourceInfo, SourceType, Volume};

use super::convert::{data_bytes, inflate, rename, voxel_bytes, voxels_from_bytes};
use super::{DataLayout, Endian, paged_data_bytes, parse_type, read_head};

/// The longest header we read before deciding it is not a header.
const MAX_HEADER: usize = 1 << 20;

/// Loads a `.nrrd` or `.nhdr` file.
///
/// # Errors
/// [`Error::Volume`] for a malformed or unsupported header, a missing data file, corrupt gzip,
/// or less data than the header declares; [`Error::Io`] when a file cannot be read.
pub fn load(path: &Path) -> Result<Volume> {
    let file = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if !file.starts_with(b"NRRD") {
        return Err(Error::volume(path, "not a NRRD file (no `NRRD` magic)"));
    }
    let (fields, data_start) = header_fields(path, &file)?;
    let Header {
        dims,
        ty,
        endian,
        gzip,
        spacing,
        byte_skip,
        line_skip,
    } = parse(path, &fields)?;
    let get = |k: &str| {
        fields
            .iter()
            .find(|(key, _)| key == k)
            .map(|(_, v)| v.as_str())
    };
    let needed = data_bytes(path, dims, ty)?;

    let data_file = get("data file").or(get("datafile"));
    let (mut data, data_offset, data_path) = match data_file {
        Some(name) => {
            if name.starts_with("LIST") || name.contains('%') {
                return Err(Error::volume(
                    path,
                    format!("data file `{name}`: lists and patterns are not supported"),
                ));
            }
            let data_path = resolve(path, name);
            let bytes = std::fs::read(&data_path).map_err(|e| Error::io(&data_path, e))?;
            (bytes, 0usize, data_path)
        }
        None => {
            let start = data_start.ok_or_else(|| {
                Error::volume(path, "truncated: header has no blank line and no data file")
            })?;
            (file, start, path.to_path_buf())
        }
    };
    let mut offset = skip_lines(&data_path, &data, data_offset, line_skip)?;
    if gzip {
        let skip = u64::try_from(byte_skip)
            .map_err(|_| Error::volume(path, "byte skip -1 is only allowed with raw encoding"))?;
        let expected = needed.saturating_add(skip);
        data = inflate(&data_path, &data[offset..], false, Some(expected), u64::MAX)?;
        offset = skip as usize; // the inflated stream holds `skip + needed` bytes
    } else if byte_skip == -1 {
        let at_end = (data.len() as u64).checked_sub(needed).ok_or_else(|| {
            Error::volume(
                &data_path,
                format!(
                    "truncated: needs {needed} bytes of data, file has {}",
                    data.len()
                ),
            )
        })?;
        offset = at_end as usize; // below `data.len()`
    } else {
        let skip = usize::try_from(byte_skip)
            .map_err(|_| Error::volume(path, format!("byte skip {byte_skip} is negative")))?;
        offset = offset.saturating_add(skip);
    }
    let count = needed / ty.size() as u64;
    let (voxels, value_range) =
        voxels_from_bytes(&data_path, data, offset, ty, endian, count, None)
            .map_err(|e| rename(e, path))?;
    let info = SourceInfo {
        format: format!("NRRD ({})", if gzip { "gzip" } else { "raw" }),
        source_type: ty,
        value_range,
        credits: Vec::new(),
    };
    Volume::new(&path.display().to_string(), dims, spacing, voxels, info)
        .map_err(|e| rename(e, path))
}

/// Where an uncompressed (`raw` encoding) NRRD's voxels lie, from its header alone (at most
/// 1 MiB of it is read): for paged reads.
///
/// # Errors
/// As [`load`] for the header; [`Error::Volume`] for gzip encoding, `line skip` (the data's
/// start would need a scan) or a data file shorter than the header declares.
pub fn layout(path: &Path) -> Result<DataLayout> {
    let head = read_head(path, MAX_HEADER + 1)?;
    if !head.starts_with(b"NRRD") {
        return Err(Error::volume(path, "not a NRRD file (no `NRRD` magic)"));
    }
    let (fields, data_start) = header_fields(path, &head)?;
    let h = parse(path, &fields)?;
    if h.gzip {
        return Err(Error::volume(
            path,
            "gzip encoding cannot be read in bricks: convert it to raw encoding (vkvol convert)",
        ));
    }
    if h.line_skip > 0 {
        return Err(Error::volume(
            path,
            "`line skip` cannot be read in bricks: rewrite the file without it",
        ));
    }
    let data_file = fields
        .iter()
        .find(|(k, _)| k == "data file" || k == "datafile")
        .map(|(_, v)| v.as_str());
    let (data_path, start) = match data_file {
        Some(name) if name.starts_with("LIST") || name.contains('%') => {
            return Err(Error::volume(
                path,
                format!("data file `{name}`: lists and patterns are not supported"),
            ));
        }
        Some(name) => (resolve(path, name), 0u64),
        None => {
            let start = data_start.ok_or_else(|| {
                Error::volume(path, "truncated: header has no blank line and no data file")
            })?;
            (path.to_path_buf(), start as u64)
        }
    };
    let needed = paged_data_bytes(path, h.dims, h.ty)?;
    let offset = if h.byte_skip == -1 {
        let len = std::fs::metadata(&data_path)
            .map_err(|e| Error::io(&data_path, e))?
            .len();
        len.checked_sub(needed).ok_or_else(|| {
            Error::volume(
                &data_path,
                format!("truncated: needs {needed} bytes of data, file has {len}"),
            )
        })?
    } else {
        let skip = u64::try_from(h.byte_skip)
            .map_err(|_| Error::volume(path, format!("byte skip {} is negative", h.byte_skip)))?;
        start.saturating_add(skip)
    };
    Ok(DataLayout {
        data_path,
        offset,
        dims: h.dims,
        source_type: h.ty,
        endian: h.endian,
        scale: None,
        spacing: h.spacing,
        format: "NRRD (raw)".into(),
    })
}

/// What the header's fields say about the voxels.
struct Header {
    dims: [u32; 3],
    ty: SourceType,
    endian: Endian,
    gzip: bool,
    spacing: [f64; 3],
    byte_skip: i64,
    line_skip: u64,
}

/// Reads the fields every NRRD needs (dimension, type, sizes, endian, encoding, spacing, skips).
fn parse(path: &Path, fields: &Fields) -> Result<Header> {
    let get = |k: &str| {
        fields
            .iter()
            .find(|(key, _)| key == k)
            .map(|(_, v)| v.as_str())
    };
    let dimension = get("dimension").ok_or_else(|| Error::volume(path, "no `dimension` field"))?;
    let dimension: usize = match dimension.parse() {
        Ok(n @ (2 | 3)) => n,
        _ => {
            return Err(Error::volume(
                path,
                format!("dimension `{dimension}` is not supported (only 2 and 3)"),
            ));
        }
    };
    let type_name = get("type").ok_or_else(|| Error::volume(path, "no `type` field"))?;
    let ty = parse_type(type_name)
        .ok_or_else(|| Error::volume(path, format!("type `{type_name}` is not supported")))?;
    let sizes = get("sizes").ok_or_else(|| Error::volume(path, "no `sizes` field"))?;
    let sizes: Vec<u32> = numbers(path, "sizes", sizes, dimension)?;
    let dims = [sizes[0], sizes[1], sizes.get(2).copied().unwrap_or(1)];
    let endian = match get("endian") {
        None | Some("little") => Endian::Little,
        Some("big") => Endian::Big,
        Some(other) => {
            return Err(Error::volume(
                path,
                format!("endian `{other}` is not little or big"),
            ));
        }
    };
    let gzip = match get("encoding").unwrap_or("raw") {
        "raw" => false,
        "gzip" | "gz" => true,
        other => {
            return Err(Error::volume(
                path,
                format!("encoding `{other}` is not supported (only raw and gzip)"),
            ));
        }
    };
    let spacing = spacing(path, get("spacings"), get("space directions"), dimension)?;
    let byte_skip: i64 = parse_field(path, "byte skip", get("byte skip").unwrap_or("0"))?;
    let line_skip: u64 = parse_field(path, "line skip", get("line skip").unwrap_or("0"))?;
    Ok(Header {
        dims,
        ty,
        endian,
        gzip,
        spacing,
        byte_skip,
        line_skip,
    })
}

/// Header fields in file order: (lowercase name, value).
type Fields = Vec<(String, String)>;

/// The header's fields (lowercase names) and where the attached data starts (after the
/// blank line), if there is one.
fn header_fields(path: &Path, file: &[u8]) -> Result<(Fields, Option<usize>)> {
    let mut fields = Vec::new();
    let mut pos = 0;
    let mut first = true;
    while pos < file.len() {
        if pos > MAX_HEADER {
            return Err(Error::volume(path, "header is longer than 1 MiB"));
        }
        let end = file[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(file.len(), |e| pos + e);
        let line = String::from_utf8_lossy(&file[pos..end]);
        let line = line.trim_end_matches('\r');
        pos = (end + 1).min(file.len());
        if first {
            first = false;
            continue; // the magic line
        }
        if line.is_empty() {
            return Ok((fields, Some(pos)));
        }
        if line.starts_with('#') || line.contains(":=") {
            continue;
        }
        let (key, value) = line.split_once(": ").ok_or_else(|| {
            Error::volume(path, format!("header line `{line}` is not `field: value`"))
        })?;
        fields.push((key.trim().to_ascii_lowercase(), value.trim().to_string()));
    }
    Ok((fields, None))
}

/// `n` whitespace-separated numbers.
fn numbers<T: std::str::FromStr>(path: &Path, key: &str, value: &str, n: usize) -> Result<Vec<T>> {
    let out: Option<Vec<T>> = value.split_whitespace().map(|t| t.parse().ok()).collect();
    match out {
        Some(v) if v.len() == n => Ok(v),
        _ => Err(Error::volume(
            path,
            format!("{key} `{value}` is not {n} numbers"),
        )),
    }
}

fn parse_field<T: std::str::FromStr>(path: &Path, key: &str, value: &str) -> Result<T> {
    value
        .trim()
        .parse()
        .map_err(|_| Error::volume(path, format!("{key} `{value}` is not a valid number")))
}

/// The spacing from `spacings` or, failing that, the lengths of `space directions`.
fn spacing(
    path: &Path,
    spacings: Option<&str>,
    directions: Option<&str>,
    dimension: usize,
) -> Result<[f64; 3]> {
    let mut out = [1.0; 3];
    if let Some(s) = spacings {
        let parts: Vec<&str> = s.split_whitespace().collect();
        if parts.len() != dimension {
            return Err(Error::volume(
                path,
                format!("spacings `{s}` is not {dimension} numbers"),
            ));
        }
        for (o, p) in out.iter_mut().zip(parts) {
            let v: f64 = p
                .parse()
                .map_err(|_| Error::volume(path, format!("spacing `{p}` is not a number")))?;
            if !v.is_nan() {
                *o = v.abs();
            }
        }
    } else if let Some(d) = directions {
        let parts: Vec<&str> = d.split_whitespace().collect();
        if parts.len() != dimension {
            return Err(Error::volume(
                path,
                format!("space directions `{d}` is not {dimension} vectors"),
            ));
        }
        for (o, p) in out.iter_mut().zip(parts) {
            if p == "none" {
                continue;
            }
            let inner = p
                .strip_prefix('(')
                .and_then(|p| p.strip_suffix(')'))
                .ok_or_else(|| {
                    Error::volume(path, format!("space direction `{p}` is not (a,b,c)"))
                })?;
            let mut len2 = 0.0;
            for c in inner.split(',') {
                let v: f64 = c.trim().parse().map_err(|_| {
                    Error::volume(path, format!("space direction `{p}` is not numbers"))
                })?;
                len2 += v * v;
            }
            *o = len2.sqrt();
        }
    }
    if let Some(bad) = out.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
        return Err(Error::volume(
            path,
            format!("spacing {bad} must be finite and > 0"),
        ));
    }
    Ok(out)
}

/// `name` relative to the header's folder (unless absolute).
fn resolve(header: &Path, name: &str) -> PathBuf {
    let p = Path::new(name);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        header.with_file_name("").join(p)
    }
}

/// The offset after skipping `lines` newline-terminated lines from `start`.
fn skip_lines(path: &Path, data: &[u8], start: usize, lines: u64) -> Result<usize> {
    let mut pos = start;
    for _ in 0..lines {
        let nl = data
            .get(pos..)
            .and_then(|rest| rest.iter().position(|&b| b == b'\n'))
            .ok_or_else(|| Error::volume(path, "truncated: line skip passes the end"))?;
        pos += nl + 1;
    }
    Ok(pos)
}

/// Writes `volume` as NRRD: attached at `path`, or (`detached`) a header at `path` and the
/// voxels in a `.raw` beside it.
///
/// # Errors
/// [`Error::Io`] when a file cannot be written.
pub fn save(volume: &Volume, path: &Path, endian: Endian, detached: bool) -> Result<()> {
    let ty = if volume.voxels.bytes_per_voxel() == 1 {
        SourceType::U8
    } else {
        SourceType::U16
    };
    let [nx, ny, nz] = volume.dims;
    let [sx, sy, sz] = volume.spacing;
    let endian_name = match endian {
        Endian::Little => "little",
        Endian::Big => "big",
    };
    let mut header = format!(
        "NRRD0004\n# written by vkvol\ntype: {}\ndimension: 3\nsizes: {nx} {ny} {nz}\n\
         spacings: {sx} {sy} {sz}\nendian: {endian_name}\nencoding: raw\n",
        ty.name()
    );
    let bytes = voxel_bytes(&volume.voxels, endian);
    if detached {
        let data_path = path.with_extension("raw");
        let name = data_path
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        header.push_str(&format!("data file: {name}\n"));
        std::fs::write(&data_path, bytes).map_err(|e| Error::io(&data_path, e))?;
        std::fs::write(path, header).map_err(|e| Error::io(path, e))
    } else {
        header.push('\n');
        let mut out = header.into_bytes();
        out.extend(bytes);
        std::fs::write(path, out).map_err(|e| Error::io(path, e))
    }
}
