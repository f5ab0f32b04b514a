//! PVM, the V^3 / Volume Library format by Stefan Roettger, plain or DDS-wrapped.
//!
//! The payload (after [`super::dds`] decoding, when the file starts `DDS v3d`/`DDS v3e`) is
//! a text header and the raw voxels:
//!
//! ```text
//! PVM\n            (then optional `#` comment lines)   | PVM2\n or PVM3\n
//! <nx> <ny> <nz>\n                                    | <nx> <ny> <nz>\n
//!                                                     | <sx> <sy> <sz>\n   (relative spacing)
//! <bytes per voxel>\n                                 | <bytes per voxel>\n
//! voxels, x fastest; 2-byte voxels are big-endian
//! PVM3 only: four zero-terminated strings: description, courtesy, parameter, comment
//! ```
//!
//! Only 1 and 2 bytes per voxel are supported (3 and 4 would be colour volumes). The trailing
//! strings go to [`crate::volume::SourceInfo::credits`], empty ones left out.

use std::path::Path;

use crate::error::{Error, Result};
use crate::volume::{SourceInfo, SourceType, Volume};

use super::convert::{data_bytes, voxels_from_bytes};
use super::{Endian, dds};

/// The longest header line we look at: past this the "header" is binary junk.
const MAX_LINE: usize = 256;

/// Loads a PVM file from its bytes (DDS-wrapped or plain).
///
/// # Errors
/// [`Error::Volume`] for a bad DDS stream, a malformed header, unsupported bytes per voxel, or
/// fewer voxel bytes than the header declares.
pub fn load_bytes(path: &Path, file: Vec<u8>) -> Result<Volume> {
    let (payload, wrapper) = match dds::version(path, &file)? {
        Some(v3e) => {
            let payload = dds::decode(path, &file)?;
            drop(file); // hold the compressed bytes no longer than needed
            (payload, if v3e { " (DDS v3e)" } else { " (DDS v3d)" })
        }
        None => (file, ""),
    };
    let header = parse_header(path, &payload)?;
    let ty = match header.bytes_per_voxel {
        1 => SourceType::U8,
        2 => SourceType::U16,
        n => {
            return Err(Error::volume(
                path,
                format!("{n} bytes per voxel is not supported (only 1 and 2)"),
            ));
        }
    };
    let needed = data_bytes(path, header.dims, ty)?;
    let have = (payload.len() - header.data_offset) as u64;
    if needed > have {
        let [nx, ny, nz] = header.dims;
        return Err(Error::volume(
            path,
            format!(
                "truncated: header declares {nx}x{ny}x{nz} voxels of {} byte(s) ({needed} bytes), \
                 {have} follow the header",
                header.bytes_per_voxel
            ),
        ));
    }
    let credits = if header.version == 3 {
        // `needed <= have`, so the end of the voxels is inside `payload`.
        trailing_strings(&payload[header.data_offset + needed as usize..])
    } else {
        Vec::new()
    };
    let count = needed / ty.size() as u64;
    let (voxels, value_range) = voxels_from_bytes(
        path,
        payload,
        header.data_offset,
        ty,
        Endian::Big,
        count,
        None,
    )?;
    let magic = if header.version == 1 {
        "PVM".to_string()
    } else {
        format!("PVM{}", header.version)
    };
    let info = SourceInfo {
        format: format!("{magic}{wrapper}"),
        source_type: ty,
        value_range,
        credits,
    };
    Volume::new(
        &path.display().to_string(),
        header.dims,
        header.spacing,
        voxels,
        info,
    )
}

/// What the text header says.
#[derive(Debug)]
struct Header {
    version: u32,
    dims: [u32; 3],
    spacing: [f64; 3],
    bytes_per_voxel: u32,
    /// Where the voxels start in the payload.
    data_offset: usize,
}

/// Parses the text header at the start of `payload`.
fn parse_header(path: &Path, payload: &[u8]) -> Result<Header> {
    let (version, mut pos) = if payload.starts_with(b"PVM\n") {
        (1, 4)
    } else if payload.starts_with(b"PVM2\n") {
        (2, 5)
    } else if payload.starts_with(b"PVM3\n") {
        (3, 5)
    } else {
        return Err(Error::volume(
            path,
            "not a PVM file (no `PVM`, `PVM2` or `PVM3` magic)",
        ));
    };
    let mut line = |what: &str| -> Result<String> {
        loop {
            let rest = &payload[pos..];
            let end = rest
                .iter()
                .take(MAX_LINE)
                .position(|&b| b == b'\n')
                .ok_or_else(|| {
                    Error::volume(
                        path,
                        format!("truncated or malformed header: no {what} line"),
                    )
                })?;
            let text = std::str::from_utf8(&rest[..end])
                .map_err(|_| Error::volume(path, format!("{what} line is not text")))?;
            pos += end + 1;
            // Version 1 allows comment lines before the dimensions.
            if !(version == 1 && text.starts_with('#')) {
                return Ok(text.to_string());
            }
        }
    };
    let dims_line = line("dimensions")?;
    let dims = parse_numbers::<u32>(path, &dims_line, "dimensions")?;
    let spacing = if version >= 2 {
        let scale_line = line("scale")?;
        let s = parse_numbers::<f64>(path, &scale_line, "scale")?;
        if let Some(bad) = s.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
            return Err(Error::volume(
                path,
                format!("scale {bad} must be finite and > 0"),
            ));
        }
        s
    } else {
        [1.0; 3]
    };
    let bpv_line = line("bytes per voxel")?;
    let bytes_per_voxel: u32 = bpv_line.trim().parse().map_err(|_| {
        Error::volume(
            path,
            format!("bytes per voxel `{}` is not a number", bpv_line.trim()),
        )
    })?;
    Ok(Header {
        version,
        dims,
        spacing,
        bytes_per_voxel,
        data_offset: pos,
    })
}

/// Three whitespace-separated numbers from a header line.
fn parse_numbers<T: std::str::FromStr>(path: &Path, text: &str, what: &str) -> Result<[T; 3]> {
    let bad = || Error::volume(path, format!("{what} line `{text}` is not three numbers"));
    let mut it = text.split_whitespace().map(|t| t.parse::<T>());
    let mut next = || it.next().and_then(|r| r.ok()).ok_or_else(bad);
    let out = [next()?, next()?, next()?];
    if it.next().is_some() {
        return Err(bad());
    }
    Ok(out)
}

/// Up to four zero-terminated strings (the last may lack its zero), non-empty ones kept.
fn trailing_strings(tail: &[u8]) -> Vec<String> {
    tail.split(|&b| b == 0)
        .take(4)
        .map(|s| String::from_utf8_lossy(s).trim().to_string())
        .filter(|s| !s.is_empty())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_pvm3_parses_header_voxels_and_credits() {
        let mut f = b"PVM3\n2 1 2\n1 1 2.5\n2\n".to_vec();
        f.extend([0, 1, 0x12, 0x34, 0, 2, 0xff, 0xff]);
        f.extend(b"desc\0court\0\0comment\0");
        let v = load_bytes(Path::new("t.pvm"), f).unwrap();
        assert_eq!(v.dims, [2, 1, 2]);
        assert_eq!(v.spacing, [1.0, 1.0, 2.5]);
        assert_eq!(
            v.voxels,
            crate::volume::Voxels::U16(vec![1, 0x1234, 2, 0xffff])
        );
        assert_eq!(v.info.credits, vec!["desc", "court", "comment"]);
        assert_eq!(v.info.value_range, (1.0, 65535.0));
    }

    #[test]
    fn version_one_skips_comments() {
        let mut f = b"PVM\n# hello\n2 2 1\n1\n".to_vec();
        f.extend([5, 6, 7, 8]);
        let v = load_bytes(Path::new("t.pvm"), f).unwrap();
        assert_eq!(v.info.value_range, (5.0, 8.0));
    }

    #[test]
    fn short_voxels_are_an_error() {
        let f = b"PVM2\n4 4 4\n1 1 1\n1\nabc".to_vec();
        let e = load_bytes(Path::new("t.pvm"), f).unwrap_err().to_string();
        assert!(e.contains("truncated") && e.contains("4x4x4"), "{e}");
    }
}
