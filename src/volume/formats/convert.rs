//! Shared byte-level work for every format: file bytes to [`Voxels`], the value-range scan, the
//! mapping of signed and float data into 16 bits, capped decompression, box-filter downsampling,
//! and voxels back to bytes for the writers.
//!
//! The mapping follows SPEC §2: 8-bit data stays `U8`, unsigned 16-bit stays `U16`, everything
//! else is scanned for its min and max and mapped linearly, `round(65535 (v - min) / (max - min))`
//! (a constant volume maps to 0). Non-finite float samples are left out of the scan; NaN maps to 0
//! and the infinities clamp to the ends. Knows nothing of any header.

use std::io::Read;
use std::path::Path;

use crate::error::{Error, Result};
use crate::volume::{SourceType, Volume, Voxels, checked_voxel_count};

use super::Endian;

/// The voxels of `count` samples of `ty` starting at `offset` in `bytes`, and their value range
/// in file units after `v * slope + inter` (`scale`, NIfTI's scl_slope and scl_inter).
///
/// `bytes` is consumed so 8-bit data reuses its allocation. Trailing bytes are ignored; the
/// caller decides whether they are allowed.
pub(crate) fn voxels_from_bytes(
    path: &Path,
    mut bytes: Vec<u8>,
    offset: usize,
    ty: SourceType,
    endian: Endian,
    count: u64,
    scale: Option<(f64, f64)>,
) -> Result<(Voxels, (f64, f64))> {
    let needed = count
        .checked_mul(ty.size() as u64)
        .ok_or_else(|| Error::volume(path, "voxel byte count overflows"))?;
    let available = (bytes.len() as u64).saturating_sub(offset as u64);
    if needed > available {
        return Err(Error::volume(
            path,
            format!(
                "truncated: needs {needed} bytes of {} voxel data after offset {offset}, has {available}",
                ty.name()
            ),
        ));
    }
    // `needed <= bytes.len()`, so it fits a usize.
    let needed = needed as usize;
    let (slope, inter) = scale.unwrap_or((1.0, 0.0));
    let scaled = |lo: f64, hi: f64| {
        let (a, b) = (lo * slope + inter, hi * slope + inter);
        (a.min(b), a.max(b))
    };
    match ty {
        SourceType::U8 => {
            bytes.drain(..offset);
            bytes.truncate(needed);
            let (lo, hi) = bytes
                .iter()
                .fold((u8::MAX, 0u8), |(lo, hi), &v| (lo.min(v), hi.max(v)));
            Ok((Voxels::U8(bytes), scaled(f64::from(lo), f64::from(hi))))
        }
        SourceType::U16 => {
            let data: Vec<u16> = bytes[offset..offset + needed]
                .chunks_exact(2)
                .map(|c| match endian {
                    Endian::Little => u16::from_le_bytes([c[0], c[1]]),
                    Endian::Big => u16::from_be_bytes([c[0], c[1]]),
                })
                .collect();
            let (lo, hi) = data
                .iter()
                .fold((u16::MAX, 0u16), |(lo, hi), &v| (lo.min(v), hi.max(v)));
            Ok((Voxels::U16(data), scaled(f64::from(lo), f64::from(hi))))
        }
        _ => {
            let raw = &bytes[offset..offset + needed];
            let read = sample_reader(ty, endian);
            let value = |c: &[u8]| read(c) * slope + inter;
            let (lo, hi) = raw
                .chunks_exact(ty.size())
                .map(value)
                .filter(|v| v.is_finite())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                    (lo.min(v), hi.max(v))
                });
            let (lo, hi) = if lo <= hi { (lo, hi) } else { (0.0, 0.0) };
            let span = hi - lo;
            let data: Vec<u16> = raw
                .chunks_exact(ty.size())
                .map(|c| map_to_u16(value(c), lo, span))
                .collect();
            Ok((Voxels::U16(data), (lo, hi)))
        }
    }
}

/// SPEC §2's mapping of a signed or float sample `v` (in scaled file units) into 16 bits by the
/// scanned `lo` and `span = hi - lo`: `round(65535 (v - lo) / span)` clamped; NaN and a
/// constant volume give 0. The one copy the loaders and the paged sources share.
pub(crate) fn map_to_u16(v: f64, lo: f64, span: f64) -> u16 {
    if span > 0.0 && !v.is_nan() {
        (65535.0 * ((v - lo) / span)).round().clamp(0.0, 65535.0) as u16
    } else {
        0
    }
}

/// A function reading one sample of `ty` in `endian` order as f64.
pub(crate) fn sample_reader(ty: SourceType, endian: Endian) -> fn(&[u8]) -> f64 {
    macro_rules! reader {
        ($t:ty, $n:expr) => {
            match endian {
                Endian::Little => |c: &[u8]| {
                    let mut a = [0u8; $n];
                    a.copy_from_slice(c);
                    <$t>::from_le_bytes(a) as f64
                },
                Endian::Big => |c: &[u8]| {
                    let mut a = [0u8; $n];
                    a.copy_from_slice(c);
                    <$t>::from_be_bytes(a) as f64
                },
            }
        };
    }
    match ty {
        SourceType::U8 => reader!(u8, 1),
        SourceType::I8 => reader!(i8, 1),
        SourceType::U16 => reader!(u16, 2),
        SourceType::I16 => reader!(i16, 2),
        SourceType::U32 => reader!(u32, 4),
        SourceType::I32 => reader!(i32, 4),
        SourceType::F32 => reader!(f32, 4),
        SourceType::F64 => reader!(f64, 8),
    }
}

/// The voxel bytes in their stored 8/16-bit type and `endian` order (what the writers emit).
pub(crate) fn voxel_bytes(voxels: &Voxels, endian: Endian) -> Vec<u8> {
    match (voxels, endian) {
        (Voxels::U8(v), _) => v.clone(),
        (Voxels::U16(v), Endian::Little) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
        (Voxels::U16(v), Endian::Big) => v.iter().flat_map(|x| x.to_be_bytes()).collect(),
    }
}

/// The number of bytes `count` voxels of `ty` take, or an error naming `path`.
pub(crate) fn data_bytes(path: &Path, dims: [u32; 3], ty: SourceType) -> Result<u64> {
    let count =
        checked_voxel_count(&path.display().to_string(), dims).map_err(|e| rename(e, path))?;
    count
        .checked_mul(ty.size() as u64)
        .ok_or_else(|| Error::volume(path, "voxel byte count overflows"))
}

/// Re-targets a volume error built with a string name onto `path`.
pub(crate) fn rename(error: Error, path: &Path) -> Error {
    match error {
        Error::Volume { reason, .. } => Error::volume(path, reason),
        other => other,
    }
}

/// Decompresses a gzip (`zlib = false`) or zlib stream, insisting on exactly `expected` bytes
/// when it is given and never holding more than `cap` bytes.
///
/// The output grows with the data actually decoded, so a lying header cannot make us allocate.
pub(crate) fn inflate(
    path: &Path,
    compressed: &[u8],
    zlib: bool,
    expected: Option<u64>,
    cap: u64,
) -> Result<Vec<u8>> {
    let limit = expected.unwrap_or(cap).min(cap);
    let reader: Box<dyn Read + '_> = if zlib {
        Box::new(flate2::read::ZlibDecoder::new(compressed))
    } else {
        Box::new(flate2::read::MultiGzDecoder::new(compressed))
    };
    // Never reserve more than a modest multiple of the input: the stream proves its size.
    let reserve = limit.min(compressed.len() as u64 * 8) as usize;
    let mut out = Vec::with_capacity(reserve);
    let kind = if zlib { "zlib" } else { "gzip" };
    reader
        .take(limit.saturating_add(1))
        .read_to_end(&mut out)
        .map_err(|e| Error::volume(path, format!("corrupt {kind} data: {e}")))?;
    let got = out.len() as u64;
    if got > limit {
        return Err(match expected {
            Some(n) if n <= cap => Error::volume(
                path,
                format!("{kind} stream holds more than the {n} bytes the header declares"),
            ),
            _ => Error::volume(
                path,
                format!("{kind} stream decompresses to more than {cap} bytes"),
            ),
        });
    }
    if let Some(n) = expected
        && got < n
    {
        return Err(Error::volume(
            path,
            format!("truncated: {kind} stream holds {got} bytes, the header declares {n}"),
        ));
    }
    Ok(out)
}

/// True when `bytes` starts with the gzip magic.
pub(crate) fn is_gzip(bytes: &[u8]) -> bool {
    bytes.starts_with(&[0x1f, 0x8b])
}

/// Box-filters `volume` by `k` on each axis. The new size is `ceil(n / k)`: an edge block that
/// is cut short averages the voxels it has. Spacing is multiplied by `k`. Averages round to
/// nearest; the value range is rescanned in stored units only when the data were 8/16-bit
/// (for mapped data the file-unit range is kept: the mapping is linear).
pub(crate) fn downsample(volume: Volume, k: u32) -> Result<Volume> {
    if k <= 1 {
        return Ok(volume);
    }
    let [nx, ny, nz] = volume.dims;
    let out_dims = volume.dims.map(|n| n.div_ceil(k));
    let [ox, oy, oz] = out_dims.map(|n| n as usize);
    let (nx, ny, nz, k) = (nx as usize, ny as usize, nz as usize, k as usize);
    let average = |get: &dyn Fn(usize) -> u64| -> Vec<u64> {
        let mut out = Vec::with_capacity(ox * oy * oz);
        for bz in 0..oz {
            for by in 0..oy {
                for bx in 0..ox {
                    let (mut sum, mut n) = (0u64, 0u64);
                    for z in bz * k..((bz + 1) * k).min(nz) {
                        for y in by * k..((by + 1) * k).min(ny) {
                            let row = nx * (y + ny * z);
                            for x in bx * k..((bx + 1) * k).min(nx) {
                                sum += get(row + x);
                                n += 1;
                            }
                        }
                    }
                    out.push((sum + n / 2) / n.max(1));
                }
            }
        }
        out
    };
    let voxels = match &volume.voxels {
        Voxels::U8(v) => Voxels::U8(
            average(&|i| u64::from(v[i]))
                .into_iter()
                .map(|x| x as u8)
                .collect(),
        ),
        Voxels::U16(v) => Voxels::U16(
            average(&|i| u64::from(v[i]))
                .into_iter()
                .map(|x| x as u16)
                .collect(),
        ),
    };
    let mut info = volume.info;
    if matches!(info.source_type, SourceType::U8 | SourceType::U16) {
        let (lo, hi) = (0..voxels.len()).fold((u32::MAX, 0u32), |(lo, hi), i| {
            let v = match &voxels {
                Voxels::U8(d) => u32::from(d[i]),
                Voxels::U16(d) => u32::from(d[i]),
            };
            (lo.min(v), hi.max(v))
        });
        info.value_range = (f64::from(lo), f64::from(hi));
    }
    let spacing = volume.spacing.map(|s| s * k as f64);
    Volume::new(&info.format.clone(), out_dims, spacing, voxels, info)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn float_maps_linearly_into_16_bits() {
        let bytes: Vec<u8> = [-1.0f32, 0.0, 1.0, f32::NAN]
            .iter()
            .flat_map(|v| v.to_be_bytes())
            .collect();
        let (v, range) = voxels_from_bytes(
            Path::new("t"),
            bytes,
            0,
            SourceType::F32,
            Endian::Big,
            4,
            None,
        )
        .unwrap();
        assert_eq!(range, (-1.0, 1.0));
        assert_eq!(v, Voxels::U16(vec![0, 32768, 65535, 0]));
    }

    #[test]
    fn short_input_is_an_error() {
        let e = voxels_from_bytes(
            Path::new("t"),
            vec![0; 5],
            2,
            SourceType::I16,
            Endian::Little,
            2,
            None,
        )
        .unwrap_err();
        assert!(e.to_string().contains("truncated"), "{e}");
    }
}
