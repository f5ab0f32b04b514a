//! Headerless raw voxels, optionally gzipped, and the QVis `.dat` header that often names them.
//!
//! Dimensions and type come from, first to last: [`LoadOptions`]; a QVis `.dat` with the same
//! stem beside the file (or the `.dat` being loaded); the scivis naming convention
//! `name_256x256x256_uint8.raw` (type token optional, default uint8); and finally the *cube
//! rule*: when nothing else tells, a file whose voxel byte count (after `header_skip`, after
//! decompression) is exactly `n^3` samples of the type is read as an `n x n x n` cube. For gzip
//! without dimensions the size comes from the gzip trailer (ISIZE) and is then checked against
//! the stream. The byte count must match the dimensions exactly: extra bytes mean the
//! dimensions or type are wrong. Byte order is little-endian unless the options say otherwise.
//!
//! QVis `.dat` keys used: `ObjectFileName`, `Resolution`, `SliceThickness`, `Format` (`UCHAR`,
//! `USHORT`, `FLOAT`, and the other C type names). QVis has no byte-order key: little-endian.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::volume::{SourceInfo, SourceType, Volume, checked_voxel_count};

use super::convert::{data_bytes, inflate, is_gzip, rename, voxel_bytes, voxels_from_bytes};
use super::{DataLayout, Endian, LoadOptions, parse_type, read_head};

/// What a header (or the name) says about a raw file.
#[derive(Clone, Debug, Default)]
struct RawSpec {
    dims: Option<[u32; 3]>,
    source_type: Option<SourceType>,
    spacing: Option<[f64; 3]>,
    /// Where the dims came from, for the format name.
    origin: &'static str,
}

/// Loads a raw (or `.raw.gz`) file.
///
/// # Errors
/// [`Error::Volume`] when the dimensions cannot be told, the byte count does not match them,
/// or the gzip stream is corrupt; [`Error::Io`] when the file cannot be read.
pub fn load(path: &Path, options: &LoadOptions) -> Result<Volume> {
    let beside = dat_beside(path);
    let spec = match beside {
        Some(dat) if options.dims.is_none() => parse_dat(&dat)?.1,
        _ => spec_from_name(path),
    };
    load_with(path, options, spec)
}

/// Loads the raw file a QVis `.dat` header names.
///
/// # Errors
/// As [`load`], plus a malformed `.dat`.
pub fn load_dat(path: &Path, options: &LoadOptions) -> Result<Volume> {
    let (data, spec) = parse_dat(path)?;
    load_with(&data, options, spec)
}

/// Where an uncompressed raw file's voxels lie, from the options, a `.dat` beside it, its
/// name or the cube rule on its size, without reading any voxel: for paged reads. `.dat`
/// files give the raw file they name.
///
/// # Errors
/// As [`load`] for the dimensions; [`Error::Volume`] for a gzipped file.
pub fn layout(path: &Path, options: &LoadOptions, dat: bool) -> Result<DataLayout> {
    let (path, spec) = if dat {
        let (data, spec) = parse_dat(path)?;
        (data, spec)
    } else {
        let spec = match dat_beside(path) {
            Some(dat) if options.dims.is_none() => parse_dat(&dat)?.1,
            _ => spec_from_name(path),
        };
        (path.to_path_buf(), spec)
    };
    let path = path.as_path();
    if is_gzip(&read_head(path, 2)?) {
        return Err(Error::volume(
            path,
            "a gzipped raw file cannot be read in bricks: gunzip it first",
        ));
    }
    let ty = options
        .source_type
        .or(spec.source_type)
        .unwrap_or(SourceType::U8);
    let skip = options.header_skip;
    let dims = match options.dims.or(spec.dims) {
        Some(d) => d,
        None => {
            let len = std::fs::metadata(path)
                .map_err(|e| Error::io(path, e))?
                .len();
            let body = len.checked_sub(skip).ok_or_else(|| {
                Error::volume(
                    path,
                    format!("header skip {skip} is past the end ({len} bytes)"),
                )
            })?;
            cube_of(path, body, ty, false)?
        }
    };
    Ok(DataLayout {
        data_path: path.to_path_buf(),
        offset: skip,
        dims,
        source_type: ty,
        endian: options.endian.unwrap_or_default(),
        scale: None,
        spacing: spec.spacing.unwrap_or([1.0; 3]),
        format: "raw".into(),
    })
}

/// The `.dat` with the same stem as `path`, if one exists.
fn dat_beside(path: &Path) -> Option<PathBuf> {
    let name = path.file_name()?.to_string_lossy().to_string();
    let stem = name
        .strip_suffix(".gz")
        .unwrap_or(&name)
        .rsplit_once('.')
        .map_or(name.as_str(), |(s, _)| s)
        .to_string();
    let dat = path.with_file_name(format!("{stem}.dat"));
    (dat != path && dat.is_file()).then_some(dat)
}

/// Parses a QVis `.dat`: the data file's path and what the header says.
fn parse_dat(path: &Path) -> Result<(PathBuf, RawSpec)> {
    let text = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if text.len() > 1 << 16 {
        return Err(Error::volume(
            path,
            "a QVis .dat header over 64 KiB is not a header",
        ));
    }
    let text = String::from_utf8_lossy(&text);
    let mut spec = RawSpec {
        origin: "QVis .dat",
        ..RawSpec::default()
    };
    let mut file = None;
    for line in text.lines() {
        let Some((key, value)) = line.split_once(':') else {
            continue;
        };
        let value = value.trim();
        match key.trim() {
            "ObjectFileName" => file = Some(value.to_string()),
            "Resolution" => spec.dims = Some(three(path, "Resolution", value)?),
            "SliceThickness" => {
                let s: [f64; 3] = three(path, "SliceThickness", value)?;
                if s.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
                    return Err(Error::volume(
                        path,
                        format!("SliceThickness `{value}` must be finite and > 0"),
                    ));
                }
                spec.spacing = Some(s);
            }
            "Format" => {
                spec.source_type = Some(
                    parse_type(value)
                        .ok_or_else(|| Error::volume(path, format!("unknown Format `{value}`")))?,
                )
            }
            _ => {}
        }
    }
    let file = file.ok_or_else(|| Error::volume(path, "no ObjectFileName in the .dat header"))?;
    if spec.dims.is_none() {
        return Err(Error::volume(path, "no Resolution in the .dat header"));
    }
    Ok((path.with_file_name(file), spec))
}

/// Three numbers separated by whitespace, `x` or commas.
pub(crate) fn three<T: std::str::FromStr>(path: &Path, key: &str, value: &str) -> Result<[T; 3]> {
    let bad = || Error::volume(path, format!("{key} `{value}` is not three numbers"));
    let parts: Vec<&str> = value
        .split(|c: char| c.is_whitespace() || c == 'x' || c == ',')
        .filter(|s| !s.is_empty())
        .collect();
    if parts.len() != 3 {
        return Err(bad());
    }
    let mut out = Vec::with_capacity(3);
    for p in parts {
        out.push(p.parse::<T>().map_err(|_| bad())?);
    }
    out.try_into().map_err(|_| bad())
}

/// Dims and type from `name_NXxNYxNZ_type.raw[.gz]`.
fn spec_from_name(path: &Path) -> RawSpec {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let stem = name.split('.').next().unwrap_or("");
    let tokens: Vec<&str> = stem.split('_').collect();
    for (i, token) in tokens.iter().enumerate() {
        let parts: Vec<&str> = token.split('x').collect();
        if parts.len() != 3 {
            continue;
        }
        let dims: Option<Vec<u32>> = parts.iter().map(|p| p.parse().ok()).collect();
        if let Some(Ok(dims)) = dims.map(<[u32; 3]>::try_from) {
            return RawSpec {
                dims: Some(dims),
                source_type: tokens.get(i + 1).and_then(|t| parse_type(t)),
                spacing: None,
                origin: "name",
            };
        }
    }
    RawSpec::default()
}

/// Reads `path` with what the options and `spec` say (options win).
fn load_with(path: &Path, options: &LoadOptions, spec: RawSpec) -> Result<Volume> {
    let ty = options
        .source_type
        .or(spec.source_type)
        .unwrap_or(SourceType::U8);
    let endian = options.endian.unwrap_or_default();
    let dims = options.dims.or(spec.dims);
    let skip = options.header_skip;
    let file = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let gzip = is_gzip(&file);
    let bytes = if gzip {
        let expected = match dims {
            Some(d) => Some(skip.saturating_add(data_bytes(path, d, ty)?)),
            None => gzip_isize(&file),
        };
        let inflated = inflate(path, &file, false, expected, u64::MAX)?;
        drop(file); // hold the compressed bytes no longer than needed
        inflated
    } else {
        file
    };
    let body = (bytes.len() as u64).checked_sub(skip).ok_or_else(|| {
        Error::volume(
            path,
            format!("header skip {skip} is past the end ({} bytes)", bytes.len()),
        )
    })?;
    let (dims, origin) = match dims {
        Some(d) => (
            d,
            if options.dims.is_some() {
                "options"
            } else {
                spec.origin
            },
        ),
        None => (cube(path, body, ty)?, "cube rule"),
    };
    let needed = data_bytes(path, dims, ty)?;
    if body != needed {
        let [nx, ny, nz] = dims;
        let what = if body < needed { "truncated: " } else { "" };
        return Err(Error::volume(
            path,
            format!(
                "{what}{nx}x{ny}x{nz} {} needs {needed} bytes, the file has {body} after the \
                 {skip}-byte skip",
                ty.name()
            ),
        ));
    }
    let count = needed / ty.size() as u64;
    let offset = skip as usize; // `skip <= bytes.len()`
    let (voxels, value_range) = voxels_from_bytes(path, bytes, offset, ty, endian, count, None)?;
    let gz = if gzip { ", gzip" } else { "" };
    let info = SourceInfo {
        format: format!("raw ({origin}{gz})"),
        source_type: ty,
        value_range,
        credits: Vec::new(),
    };
    Volume::new(
        &path.display().to_string(),
        dims,
        spec.spacing.unwrap_or([1.0; 3]),
        voxels,
        info,
    )
    .map_err(|e| rename(e, path))
}

/// The gzip trailer's uncompressed size (mod 2^32), when the file is long enough to have one.
fn gzip_isize(file: &[u8]) -> Option<u64> {
    let tail: [u8; 4] = file.get(file.len().checked_sub(4)?..)?.try_into().ok()?;
    Some(u64::from(u32::from_le_bytes(tail)))
}

/// The cube rule: `body` bytes are `n^3` samples of `ty`.
fn cube(path: &Path, body: u64, ty: SourceType) -> Result<[u32; 3]> {
    cube_of(path, body, ty, true)
}

/// The cube rule, with the unpaged voxel limit when `unpaged`.
fn cube_of(path: &Path, body: u64, ty: SourceType, unpaged: bool) -> Result<[u32; 3]> {
    let size = ty.size() as u64;
    let fail = || {
        Error::volume(
            path,
            format!(
                "cannot tell the dimensions: {body} bytes is not a cube of {} samples; give \
                 dims in the options, name it name_XxYxZ_type.raw, or put a QVis .dat beside it",
                ty.name()
            ),
        )
    };
    if body == 0 || !body.is_multiple_of(size) {
        return Err(fail());
    }
    let count = body / size;
    let guess = (count as f64).cbrt().round() as u64;
    let n = (guess.saturating_sub(1)..=guess + 1)
        .find(|&n| n.checked_pow(3) == Some(count))
        .ok_or_else(fail)?;
    let n = u32::try_from(n).map_err(|_| fail())?;
    if unpaged {
        checked_voxel_count(&path.display().to_string(), [n; 3]).map_err(|e| rename(e, path))?;
    }
    Ok([n; 3])
}

/// Writes the voxels to `path` and a QVis `.dat` beside it. QVis cannot say big-endian, so a
/// big-endian file needs `LoadOptions::endian` to be read back.
///
/// # Errors
/// [`Error::Io`] when a file cannot be written.
pub fn save(volume: &Volume, path: &Path, endian: Endian) -> Result<()> {
    std::fs::write(path, voxel_bytes(&volume.voxels, endian)).map_err(|e| Error::io(path, e))?;
    let [nx, ny, nz] = volume.dims;
    let [sx, sy, sz] = volume.spacing;
    let format = if volume.voxels.bytes_per_voxel() == 1 {
        "UCHAR"
    } else {
        "USHORT"
    };
    let file = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let dat = format!(
        "ObjectFileName: {file}\nResolution:     {nx} {ny} {nz}\n\
         SliceThickness: {sx} {sy} {sz}\nFormat:         {format}\n"
    );
    let dat_path = path.with_extension("dat");
    std::fs::write(&dat_path, dat).map_err(|e| Error::io(dat_path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scivis_names_give_dims_and_type() {
        let s = spec_from_name(Path::new("/x/bonsai_256x256x256_uint16.raw"));
        assert_eq!(s.dims, Some([256, 256, 256]));
        assert_eq!(s.source_type, Some(SourceType::U16));
        let s = spec_from_name(Path::new("skull_64x32x16.raw.gz"));
        assert_eq!(s.dims, Some([64, 32, 16]));
        assert_eq!(s.source_type, None);
        assert!(spec_from_name(Path::new("aneurism.raw.gz")).dims.is_none());
    }

    #[test]
    fn cube_rule_is_exact() {
        let p = Path::new("t");
        assert_eq!(cube(p, 68921, SourceType::U8).unwrap(), [41; 3]);
        assert_eq!(cube(p, 2 * 64 * 64 * 64, SourceType::U16).unwrap(), [64; 3]);
        assert!(cube(p, 68920, SourceType::U8).is_err());
        assert!(cube(p, 0, SourceType::U8).is_err());
    }
}
