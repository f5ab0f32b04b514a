//! MetaImage (ITK's MetaIO): a `Key = Value` text header, either with the voxels after it
//! (`.mha`, `ElementDataFile = LOCAL`) or beside it in another file (`.mhd`).
//!
//! Keys used (case-insensitive): `NDims` (3, or 2 read as one slice), `DimSize`,
//! `ElementType` (`MET_CHAR`, `MET_UCHAR`, `MET_SHORT`, `MET_USHORT`, `MET_INT`, `MET_UINT`,
//! `MET_FLOAT`, `MET_DOUBLE`), `ElementSpacing` (else `ElementSize`), `BinaryDataByteOrderMSB`
//! or `ElementByteOrderMSB`, `CompressedData` (zlib, or gzip when the stream says so),
//! `HeaderSize` (bytes to skip in the data file, `-1` = data at its end),
//! `ElementNumberOfChannels` (must be 1) and `ElementDataFile`, which ends the header. File
//! lists and patterns are not supported.

use std::path::Path;

use crate::error::{Error, Result};
use crate::volume::{SourceInfo, Volume};

use super::convert::{data_bytes, inflate, is_gzip, rename, voxel_bytes, voxels_from_bytes};
use super::{Endian, parse_type};

/// The longest header we read before deciding it is not one.
const MAX_HEADER: usize = 1 << 16;

/// Loads a `.mha` or `.mhd` file.
///
/// # Errors
/// [`Error::Volume`] for a malformed or unsupported header, corrupt compressed data, or less
/// data than the header declares; [`Error::Io`] when a file cannot be read.
pub fn load(path: &Path) -> Result<Volume> {
    let file = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let mut fields: Vec<(String, String)> = Vec::new();
    let mut pos = 0;
    let mut data_file = None;
    while pos < file.len() && pos <= MAX_HEADER {
        let end = file[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(file.len(), |e| pos + e);
        let line = String::from_utf8_lossy(&file[pos..end]).trim().to_string();
        pos = (end + 1).min(file.len());
        if line.is_empty() {
            continue;
        }
        let (key, value) = line.split_once('=').ok_or_else(|| {
            Error::volume(path, format!("header line `{line}` is not `Key = Value`"))
        })?;
        let (key, value) = (key.trim().to_ascii_lowercase(), value.trim().to_string());
        if key == "elementdatafile" {
            data_file = Some(value);
            break;
        }
        fields.push((key, value));
    }
    let data_file = data_file
        .ok_or_else(|| Error::volume(path, "truncated: no ElementDataFile in the header"))?;
    let get = |k: &str| {
        fields
            .iter()
            .find(|(key, _)| key == k)
            .map(|(_, v)| v.as_str())
    };
    let truth = |k: &str| get(k).is_some_and(|v| v.eq_ignore_ascii_case("true"));

    let ndims = get("ndims").unwrap_or("3");
    let ndims: usize = match ndims.parse() {
        Ok(n @ (2 | 3)) => n,
        _ => {
            return Err(Error::volume(
                path,
                format!("NDims `{ndims}` is not supported (only 2 and 3)"),
            ));
        }
    };
    let sizes: Vec<u32> = numbers(path, "DimSize", get("dimsize"), ndims)?
        .ok_or_else(|| Error::volume(path, "no DimSize in the header"))?;
    let dims = [sizes[0], sizes[1], sizes.get(2).copied().unwrap_or(1)];
    let type_name = get("elementtype").ok_or_else(|| Error::volume(path, "no ElementType"))?;
    let ty = parse_type(type_name).ok_or_else(|| {
        Error::volume(path, format!("ElementType `{type_name}` is not supported"))
    })?;
    if let Some(c) = get("elementnumberofchannels")
        && c != "1"
    {
        return Err(Error::volume(
            path,
            format!("ElementNumberOfChannels {c} is not supported (only 1)"),
        ));
    }
    let spacing_key = if get("elementspacing").is_some() {
        "elementspacing"
    } else {
        "elementsize"
    };
    let mut spacing = [1.0; 3];
    if let Some(s) = numbers::<f64>(path, "ElementSpacing", get(spacing_key), ndims)? {
        spacing[..ndims].copy_from_slice(&s);
    }
    if let Some(bad) = spacing.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
        return Err(Error::volume(
            path,
            format!("spacing {bad} must be finite and > 0"),
        ));
    }
    let endian = if truth("binarydatabyteordermsb") || truth("elementbyteordermsb") {
        Endian::Big
    } else {
        Endian::Little
    };
    let compressed = truth("compresseddata");
    let header_size: i64 = match get("headersize") {
        None => 0,
        Some(v) => v
            .parse()
            .map_err(|_| Error::volume(path, format!("HeaderSize `{v}` is not a number")))?,
    };

    let needed = data_bytes(path, dims, ty)?;
    let (data, start, data_path) = if data_file.eq_ignore_ascii_case("local") {
        (file, pos, path.to_path_buf())
    } else {
        if data_file.starts_with("LIST") || data_file.contains('%') || data_file.contains(' ') {
            return Err(Error::volume(
                path,
                format!("ElementDataFile `{data_file}`: lists and patterns are not supported"),
            ));
        }
        let p = path.with_file_name(&data_file);
        let bytes = std::fs::read(&p).map_err(|e| Error::io(&p, e))?;
        (bytes, 0, p)
    };
    let (bytes, offset) = if compressed {
        let stream = &data[start..];
        let raw = inflate(&data_path, stream, !is_gzip(stream), Some(needed), u64::MAX)?;
        (raw, 0)
    } else if header_size == -1 {
        let at = (data.len() as u64).checked_sub(needed).ok_or_else(|| {
            Error::volume(
                &data_path,
                format!("truncated: needs {needed} bytes of data"),
            )
        })?;
        (data, at as usize)
    } else {
        let skip = usize::try_from(header_size)
            .map_err(|_| Error::volume(path, format!("HeaderSize {header_size} is negative")))?;
        (data, start.saturating_add(skip))
    };
    let count = needed / ty.size() as u64;
    let (voxels, value_range) =
        voxels_from_bytes(&data_path, bytes, offset, ty, endian, count, None)
            .map_err(|e| rename(e, path))?;
    let info = SourceInfo {
        format: format!("MetaImage{}", if compressed { " (compressed)" } else { "" }),
        source_type: ty,
        value_range,
        credits: Vec::new(),
    };
    Volume::new(&path.display().to_string(), dims, spacing, voxels, info)
        .map_err(|e| rename(e, path))
}

/// `n` numbers from a header value, or `None` when the key is absent.
fn numbers<T: std::str::FromStr>(
    path: &Path,
    key: &str,
    value: Option<&str>,
    n: usize,
) -> Result<Option<Vec<T>>> {
    let Some(value) = value else { return Ok(None) };
    let out: Option<Vec<T>> = value.split_whitespace().map(|t| t.parse().ok()).collect();
    match out {
        Some(v) if v.len() == n => Ok(Some(v)),
        _ => Err(Error::volume(
            path,
            format!("{key} `{value}` is not {n} numbers"),
        )),
    }
}

/// Writes `volume` as MetaImage: `.mha` with the voxels inside, `.mhd` with them in a `.raw`
/// beside it. Uncompressed, stored 8/16-bit type, `endian` order.
///
/// # Errors
/// [`Error::Io`] when a file cannot be written.
pub fn save(volume: &Volume, path: &Path, endian: Endian) -> Result<()> {
    let [nx, ny, nz] = volume.dims;
    let [sx, sy, sz] = volume.spacing;
    let ty = if volume.voxels.bytes_per_voxel() == 1 {
        "MET_UCHAR"
    } else {
        "MET_USHORT"
    };
    let msb = if endian == Endian::Big {
        "True"
    } else {
        "False"
    };
    let local = path
        .to_string_lossy()
        .to_ascii_lowercase()
        .ends_with(".mha");
    let data_path = path.with_extension("raw");
    let data_name = if local {
        "LOCAL".to_string()
    } else {
        data_path
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default()
    };
    let header = format!(
        "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = {msb}\n\
         CompressedData = False\nElementSpacing = {sx} {sy} {sz}\nDimSize = {nx} {ny} {nz}\n\
         ElementType = {ty}\nElementDataFile = {data_name}\n"
    );
    let bytes = voxel_bytes(&volume.voxels, endian);
    if local {
        let mut out = header.into_bytes();
        out.extend(bytes);
        std::fs::write(path, out).map_err(|e| Error::io(path, e))
    } else {
        std::fs::write(&data_path, bytes).map_err(|e| Error::io(&data_path, e))?;
        std::fs::write(path, header).map_err(|e| Error::io(path, e))
    }
}
