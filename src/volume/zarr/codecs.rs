//! Chunk bytes: the bytes codecs of a [`Chain`] undone (or applied, for the writer) with every
//! output bounded by the chunk's own size, CRC-32C, and elements read in their byte order.

use std::cell::RefCell;
use std::io::{Read, Write};

use super::blosc;
use super::metadata::Compressor;
use crate::volume::SourceType;
use crate::voxel::Endian;

/// CRC-32C (Castagnoli, reflected polynomial 0x82F63B78), as Zarr's `crc32c` codec stores it.
pub fn crc32c(data: &[u8]) -> u32 {
    const fn table() -> [u32; 256] {
        let mut t = [0u32; 256];
        let mut i = 0;
        while i < 256 {
            let mut c = i as u32;
            let mut k = 0;
            while k < 8 {
                c = if c & 1 == 1 {
                    0x82F6_3B78 ^ (c >> 1)
                } else {
                    c >> 1
                };
                k += 1;
            }
            t[i] = c;
            i += 1;
        }
        t
    }
    static TABLE: [u32; 256] = table();
    let mut c = !0u32;
    for &b in data {
        c = TABLE[((c ^ u32::from(b)) & 0xff) as usize] ^ (c >> 8);
    }
    !c
}

/// Undoes `compressors` (last applied first) on `data`; no step may give more than `max`
/// bytes. Returns the bytes, or a message for the caller to put beside the chunk's name.
///
/// # Errors
/// A message naming the codec that failed.
pub fn decode(
    compressors: &[Compressor],
    mut data: Vec<u8>,
    max: usize,
) -> Result<Vec<u8>, String> {
    for c in compressors.iter().rev() {
        data = match c {
            Compressor::Crc32c => {
                if data.len() < 4 {
                    return Err("crc32c: fewer than 4 bytes".into());
                }
                let body = data.len() - 4;
                let stored = u32::from_le_bytes([
                    data[body],
                    data[body + 1],
                    data[body + 2],
                    data[body + 3],
                ]);
                if crc32c(&data[..body]) != stored {
                    return Err("crc32c checksum does not match".into());
                }
                data.truncate(body);
                data
            }
            Compressor::Zstd(_) => with_zstd(|z| z.decompress(&data, max))?,
            Compressor::Gzip(_) => bounded(flate2::read::GzDecoder::new(&data[..]), max, "gzip")?,
            Compressor::Zlib(_) => bounded(flate2::read::ZlibDecoder::new(&data[..]), max, "zlib")?,
            Compressor::Blosc(_) => blosc::decode(&data, max)?,
        };
    }
    Ok(data)
}

thread_local! {
    /// Each thread's zstd decompression context, made once: a fresh one per chunk costs its
    /// allocation and set-up every time.
    static ZSTD: RefCell<Option<zstd::bulk::Decompressor<'static>>> = const { RefCell::new(None) };
}

/// Runs `f` with this thread's zstd context; errors read `zstd: ...`.
fn with_zstd<T>(
    f: impl FnOnce(&mut zstd::bulk::Decompressor<'static>) -> std::io::Result<T>,
) -> Result<T, String> {
    ZSTD.with(|cell| {
        let mut slot = cell.borrow_mut();
        if slot.is_none() {
            *slot = Some(zstd::bulk::Decompressor::new().map_err(|e| format!("zstd: {e}"))?);
        }
        match slot.as_mut() {
            Some(z) => f(z).map_err(|e| format!("zstd: {e}")),
            None => Err("zstd: no context".into()),
        }
    })
}

/// Undoes `compressors` on `data` straight into `out`, which must end up exactly full: the
/// read path's way to skip a copy. Only a lone `zstd` (or no codec) decodes in place; for any
/// other chain, or when the decoded size is not `out.len()`, it returns `false` and leaves the
/// caller to take [`decode`]'s path (and its messages).
pub fn decode_into(compressors: &[Compressor], data: &[u8], out: &mut [u8]) -> bool {
    match compressors {
        [] if data.len() == out.len() => {
            out.copy_from_slice(data);
            true
        }
        [Compressor::Zstd(_)] => {
            with_zstd(|z| z.decompress_to_buffer(data, &mut *out)).is_ok_and(|n| n == out.len())
        }
        _ => false,
    }
}

fn bounded(reader: impl Read, max: usize, name: &str) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    reader
        .take(max as u64 + 1)
        .read_to_end(&mut out)
        .map_err(|e| format!("{name}: {e}"))?;
    if out.len() > max {
        return Err(format!("{name}: decompresses past the chunk's {max} bytes"));
    }
    Ok(out)
}

/// Applies `compressors` in order (the writer's side) to elements of `typesize` bytes (what
/// Blosc's shuffle needs).
///
/// # Errors
/// A message for a Blosc inner codec the writer does not produce or a failing encoder.
pub fn encode(
    compressors: &[Compressor],
    mut data: Vec<u8>,
    typesize: usize,
) -> Result<Vec<u8>, String> {
    for c in compressors {
        data = match c {
            Compressor::Crc32c => {
                let crc = crc32c(&data);
                data.extend(crc.to_le_bytes());
                data
            }
            Compressor::Zstd(level) => {
                zstd::bulk::compress(&data, *level).map_err(|e| format!("zstd: {e}"))?
            }
            Compressor::Gzip(level) => {
                let mut e =
                    flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::new(*level));
                e.write_all(&data).map_err(|e| format!("gzip: {e}"))?;
                e.finish().map_err(|e| format!("gzip: {e}"))?
            }
            Compressor::Zlib(level) => {
                let mut e =
                    flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::new(*level));
                e.write_all(&data).map_err(|e| format!("zlib: {e}"))?;
                e.finish().map_err(|e| format!("zlib: {e}"))?
            }
            Compressor::Blosc(settings) => blosc::encode(&data, typesize, settings)?,
        };
    }
    Ok(data)
}

/// Reads element `i` of `bytes` (elements of `ty` in `endian` order) as f64.
#[inline]
pub fn element(bytes: &[u8], i: usize, ty: SourceType, endian: Endian) -> f64 {
    macro_rules! read {
        ($t:ty, $n:expr) => {{
            let mut a = [0u8; $n];
            a.copy_from_slice(&bytes[i * $n..i * $n + $n]);
            match endian {
                Endian::Little => <$t>::from_le_bytes(a) as f64,
                Endian::Big => <$t>::from_be_bytes(a) as f64,
            }
        }};
    }
    match ty {
        SourceType::U8 => f64::from(bytes[i]),
        SourceType::I8 => f64::from(bytes[i] as i8),
        SourceType::U16 => read!(u16, 2),
        SourceType::I16 => read!(i16, 2),
        SourceType::U32 => read!(u32, 4),
        SourceType::I32 => read!(i32, 4),
        SourceType::F32 => read!(f32, 4),
        SourceType::F64 => read!(f64, 8),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_of_the_standard_check_string() {
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
    }

    #[test]
    fn every_written_codec_reads_back_and_bounds_hold() {
        let data: Vec<u8> = (0..5000u32).map(|i| (i % 251) as u8).collect();
        for chain in [
            vec![Compressor::Zstd(3)],
            vec![Compressor::Gzip(5)],
            vec![Compressor::Zlib(1), Compressor::Crc32c],
        ] {
            let enc = encode(&chain, data.clone(), 1).unwrap();
            assert_eq!(decode(&chain, enc.clone(), data.len()).unwrap(), data);
            assert!(decode(&chain, enc, data.len() - 1).is_err(), "{chain:?}");
        }
        let z = encode(&[Compressor::Zstd(3)], data.clone(), 1).unwrap();
        let mut out = vec![0u8; data.len()];
        assert!(decode_into(&[Compressor::Zstd(3)], &z, &mut out));
        assert_eq!(out, data);
        let mut short = vec![0u8; data.len() - 1];
        assert!(!decode_into(&[Compressor::Zstd(3)], &z, &mut short));
        let mut long = vec![0u8; data.len() + 1];
        assert!(!decode_into(&[Compressor::Zstd(3)], &z, &mut long));
        assert!(!decode_into(&[Compressor::Gzip(5)], &z, &mut out));
        let mut enc = encode(&[Compressor::Crc32c], data.clone(), 1).unwrap();
        enc[10] ^= 1;
        assert!(decode(&[Compressor::Crc32c], enc, 10_000).is_err());
    }
}
