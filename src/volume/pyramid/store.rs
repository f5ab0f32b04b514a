//! A cached level on disk: a 64-byte header (magic, version, level, dims, precision, the hash of
//! the source's identity, the hash of the voxels), then the voxels, x fastest, little-endian.
//! An entry is trusted only when its header is the expected one, its length is exact and its
//! voxels hash to the header's value.

use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::Path;

use crate::volume::bricks::Precision;

/// A cached level file's first bytes.
const MAGIC: &[u8; 8] = b"VKVOLPYR";
/// The cache format's version: bump it when the layout or the mean rule changes.
const VERSION: u32 = 1;
/// Header bytes before the voxels.
pub(super) const HEADER: u64 = 64;
/// Bytes per read when a cached level's hash is checked.
const HASH_CHUNK: usize = 4 << 20;

/// A cached level's header.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Header {
    /// The level.
    pub level: u32,
    /// Its voxel counts.
    pub dims: [u32; 3],
    /// Its voxels' precision.
    pub precision: Precision,
    /// The hash of the source's identity.
    pub key: u64,
    /// The hash of the voxels' bytes.
    pub hash: u64,
}

impl Header {
    pub(super) fn to_bytes(self) -> [u8; HEADER as usize] {
        let mut b = [0u8; HEADER as usize];
        b[..8].copy_from_slice(MAGIC);
        let words = [
            VERSION,
            self.level,
            self.dims[0],
            self.dims[1],
            self.dims[2],
        ];
        for (i, w) in words.iter().enumerate() {
            b[8 + 4 * i..12 + 4 * i].copy_from_slice(&w.to_le_bytes());
        }
        b[28..32].copy_from_slice(&(self.precision.bytes() as u32).to_le_bytes());
        b[32..40].copy_from_slice(&self.key.to_le_bytes());
        b[40..48].copy_from_slice(&self.hash.to_le_bytes());
        b
    }
}

/// The cached level at `path` when it is whole and is `expected` (all but the voxel hash,
/// which is checked against the voxels); `Err(None)` when there is none, `Err(Some(why))` when
/// there is one that cannot be trusted.
pub(super) fn cached(path: &Path, expected: &Header) -> std::result::Result<File, Option<String>> {
    let Ok(file) = File::open(path) else {
        return Err(None);
    };
    let bytes = expected.dims.iter().map(|&n| u64::from(n)).product::<u64>()
        * expected.precision.bytes() as u64;
    let len = file.metadata().map(|m| m.len()).unwrap_or(0);
    if len != HEADER + bytes {
        return Err(Some(format!("has {len} bytes, not {}", HEADER + bytes)));
    }
    let mut head = [0u8; HEADER as usize];
    file.read_exact_at(&mut head, 0)
        .map_err(|e| Some(format!("cannot be read ({e})")))?;
    let hash = u64::from_le_bytes(head[40..48].try_into().unwrap_or_default());
    if head != (Header { hash, ..*expected }).to_bytes() {
        return Err(Some(
            "has another header (version, level, size or source)".into(),
        ));
    }
    match hash_file(&file, bytes) {
        Ok(h) if h == hash => Ok(file),
        Ok(_) => Err(Some("does not match its hash (corrupt)".into())),
        Err(e) => Err(Some(format!("cannot be read ({e})"))),
    }
}

/// The hash of the `bytes` voxel bytes after the header, read in chunks.
pub(super) fn hash_file(file: &File, bytes: u64) -> std::io::Result<u64> {
    let mut buf = vec![0u8; HASH_CHUNK.min(bytes as usize)];
    let (mut h, mut done) = (0u64, 0u64);
    while done < bytes {
        let n = (bytes - done).min(buf.len() as u64) as usize;
        file.read_exact_at(&mut buf[..n], HEADER + done)?;
        h = hash_bytes(h, &buf[..n]);
        done += n as u64;
    }
    Ok(h)
}

/// A 64-bit running hash of `bytes` from `h` (8 bytes a step, multiply-rotate: for telling a
/// corrupt or truncated cache entry, not for security). Chunks must be multiples of 8 but for
/// the last, so that the chunking does not change the hash.
pub(super) fn hash_bytes(mut h: u64, bytes: &[u8]) -> u64 {
    const K: u64 = 0x9E37_79B9_7F4A_7C15;
    for c in bytes.chunks(8) {
        let mut w = [0u8; 8];
        w[..c.len()].copy_from_slice(c);
        h = (h.rotate_left(23) ^ u64::from_le_bytes(w)).wrapping_mul(K) ^ c.len() as u64;
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hash_does_not_depend_on_the_chunking_and_sees_one_bit() {
        let data: Vec<u8> = (0..1003u32).map(|i| (i * 7 % 251) as u8).collect();
        let whole = hash_bytes(0, &data);
        let chunked = hash_bytes(hash_bytes(0, &data[..512]), &data[512..]);
        assert_eq!(whole, chunked);
        let mut flipped = data.clone();
        flipped[700] ^= 1;
        assert_ne!(hash_bytes(0, &flipped), whole);
        assert_ne!(
            hash_bytes(0, &data[..1002]),
            whole,
            "a shorter input hashes differently"
        );
    }

    #[test]
    fn a_header_differs_in_every_field() {
        let h = Header {
            level: 2,
            dims: [3, 4, 5],
            precision: Precision::U16,
            key: 9,
            hash: 11,
        };
        let b = h.to_bytes();
        assert_eq!(&b[..8], MAGIC);
        for other in [
            Header { level: 3, ..h },
            Header {
                dims: [3, 4, 6],
                ..h
            },
            Header {
                precision: Precision::U8,
                ..h
            },
            Header { key: 10, ..h },
            Header { hash: 12, ..h },
        ] {
            assert_ne!(other.to_bytes(), b, "{other:?}");
        }
    }
}
