//! `sharding_indexed`: where an inner chunk lies in its shard. The index is one (offset,
//! length) pair of little-endian u64 per inner chunk, in C order over the shard's inner grid,
//! `u64::MAX` twice for a chunk that is absent, optionally followed by its CRC-32C.

use super::codecs::crc32c;
use super::metadata::Shard;

/// One inner chunk's place: `None` when the shard does not hold it.
pub type Entry = Option<(u64, u64)>;

/// Inner chunks per shard along each axis.
pub fn per_shard(shard_shape: &[u64], spec: &Shard) -> Vec<u64> {
    shard_shape
        .iter()
        .zip(&spec.inner)
        .map(|(s, c)| s / c)
        .collect()
}

/// The index's byte length for `count` inner chunks.
pub fn index_len(count: u64, crc: bool) -> u64 {
    count * 16 + if crc { 4 } else { 0 }
}

/// Parses an index of `count` entries.
///
/// # Errors
/// A message for a short index, a checksum that does not match, or an entry past `limit`
/// (the shard's length, when known).
pub fn parse_index(
    bytes: &[u8],
    count: u64,
    crc: bool,
    limit: Option<u64>,
) -> Result<Vec<Entry>, String> {
    let want = index_len(count, crc);
    if bytes.len() as u64 != want {
        return Err(format!(
            "shard index truncated: {} of {want} bytes",
            bytes.len()
        ));
    }
    let body = &bytes[..(count * 16) as usize];
    if crc {
        let tail = &bytes[body.len()..];
        let stored = u32::from_le_bytes([tail[0], tail[1], tail[2], tail[3]]);
        if crc32c(body) != stored {
            return Err("shard index crc32c does not match".into());
        }
    }
    let word = |c: &[u8]| u64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]);
    body.chunks_exact(16)
        .map(|e| {
            let (offset, len) = (word(&e[..8]), word(&e[8..]));
            if offset == u64::MAX && len == u64::MAX {
                return Ok(None);
            }
            let end = offset.checked_add(len);
            match (end, limit) {
                (None, _) => Err(format!("shard index entry {offset}+{len} overflows")),
                (Some(end), Some(l)) if end > l => Err(format!(
                    "shard index entry {offset}+{len} past the shard's {l} bytes"
                )),
                _ => Ok(Some((offset, len))),
            }
        })
        .collect()
}

/// Encodes an index (the writer's side).
pub fn encode_index(entries: &[Entry], crc: bool) -> Vec<u8> {
    let mut out = Vec::with_capacity(entries.len() * 16 + 4);
    for e in entries {
        let (o, l) = e.unwrap_or((u64::MAX, u64::MAX));
        out.extend(o.to_le_bytes());
        out.extend(l.to_le_bytes());
    }
    if crc {
        let c = crc32c(&out);
        out.extend(c.to_le_bytes());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_round_trips_and_refuses_damage() {
        let entries = vec![Some((0, 10)), None, Some((10, 5))];
        let bytes = encode_index(&entries, true);
        assert_eq!(parse_index(&bytes, 3, true, Some(15)).unwrap(), entries);
        assert!(parse_index(&bytes, 3, true, Some(14)).is_err());
        assert!(parse_index(&bytes[1..], 3, true, None).is_err());
        let mut bad = bytes.clone();
        bad[3] ^= 1;
        assert!(
            parse_index(&bad, 3, true, None)
                .unwrap_err()
                .contains("crc32c")
        );
    }
}
