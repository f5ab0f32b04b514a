//! Zarr v3 array metadata (`zarr.json` of an array): data type, regular chunk grid, chunk key
//! encoding, fill value and the codec chain, `sharding_indexed` included. The words shared with
//! v2 (keys, bounds, the [`ArrayMeta`] it fills) are in [`super::metadata`].

use serde_json::Value;

use super::metadata::{
    ArrayMeta, Chain, Compressor, MAX_SHARD_CHUNKS, Shard, as_array, as_str, check_chunks, dims,
    dtype_word, get, key_error, level, number,
};
use crate::error::Result;
use crate::volume::SourceType;
use crate::voxel::Endian;

/// Parses a v3 `codecs` list for chunks of `shape`.
fn v3_chain(list: &Value, file: &str, key: &str, shape: &[u64], depth: u32) -> Result<Chain> {
    let list = as_array(list, file, key)?;
    let mut chain = Chain {
        order: (0..shape.len()).collect(),
        endian: Endian::Little,
        compressors: vec![],
        shard: None,
    };
    let mut seen_bytes = false;
    for (i, codec) in list.iter().enumerate() {
        let k = format!("{key}[{i}]");
        let name = as_str(get(codec, file, &k, "name")?, file, &format!("{k}.name"))?;
        let config = codec.get("configuration").cloned().unwrap_or(Value::Null);
        let ck = format!("{k}.configuration");
        match name {
            "transpose" if !seen_bytes => {
                let order = as_array(get(&config, file, &ck, "order")?, file, &ck)?;
                let order: Option<Vec<usize>> = order
                    .iter()
                    .map(|v| v.as_u64().map(|n| n as usize))
                    .collect();
                let mut sorted = order.clone().unwrap_or_default();
                sorted.sort_unstable();
                if sorted != (0..shape.len()).collect::<Vec<_>>() {
                    return Err(key_error(file, &format!("{ck}.order"), "not a permutation"));
                }
                let order = order.unwrap_or_default();
                chain.order = order;
            }
            "bytes" if !seen_bytes => {
                seen_bytes = true;
                chain.endian = match config.get("endian").and_then(Value::as_str) {
                    None | Some("little") => Endian::Little,
                    Some("big") => Endian::Big,
                    Some(e) => {
                        return Err(key_error(
                            file,
                            &format!("{ck}.endian"),
                            format!("`{e}` is not little or big"),
                        ));
                    }
                };
            }
            "sharding_indexed" if !seen_bytes && depth == 0 => {
                seen_bytes = true;
                chain.shard = Some(Box::new(v3_shard(&config, file, &ck, shape)?));
            }
            "blosc" if seen_bytes => {
                chain
                    .compressors
                    .push(Compressor::Blosc(super::blosc::Settings::from_json(
                        &config,
                    )))
            }
            "zstd" if seen_bytes => chain
                .compressors
                .push(Compressor::Zstd(level(&config, "level") as i32)),
            "gzip" if seen_bytes => chain
                .compressors
                .push(Compressor::Gzip(level(&config, "level").clamp(0, 9) as u32)),
            "crc32c" if seen_bytes => chain.compressors.push(Compressor::Crc32c),
            other => {
                let why = match other {
                    "transpose" | "bytes" | "sharding_indexed" | "blosc" | "zstd" | "gzip"
                    | "crc32c" => "in a place the codec chain does not allow",
                    _ => "unknown codec",
                };
                return Err(key_error(
                    file,
                    &format!("{k}.name"),
                    format!(
                        "{why} `{other}`: transpose, bytes, sharding_indexed, blosc, zstd, \
                         gzip and crc32c are supported"
                    ),
                ));
            }
        }
    }
    if !seen_bytes {
        return Err(key_error(
            file,
            key,
            "no `bytes` or `sharding_indexed` codec",
        ));
    }
    Ok(chain)
}

fn v3_shard(config: &Value, file: &str, key: &str, shard: &[u64]) -> Result<Shard> {
    let ik = format!("{key}.chunk_shape");
    let inner = dims(
        get(config, file, key, "chunk_shape")?,
        file,
        &ik,
        u64::from(u32::MAX),
    )?;
    check_chunks(shard, &inner, file, &ik)?;
    let mut count = 1u64;
    for (s, c) in shard.iter().zip(&inner) {
        if s % c != 0 {
            return Err(key_error(
                file,
                &ik,
                format!("{inner:?} does not divide the shard shape {shard:?}"),
            ));
        }
        count = count.saturating_mul(s / c);
    }
    if count > MAX_SHARD_CHUNKS {
        return Err(key_error(
            file,
            &ik,
            format!("{count} inner chunks per shard, more than {MAX_SHARD_CHUNKS}"),
        ));
    }
    let codecs = get(config, file, key, "codecs")?;
    let chain = v3_chain(codecs, file, &format!("{key}.codecs"), &inner, 1)?;
    let index_key = format!("{key}.index_codecs");
    let index_crc = match config.get("index_codecs") {
        None => false,
        Some(list) => {
            let c = v3_chain(list, file, &index_key, &[count, 2], 1)?;
            match c.compressors.as_slice() {
                [] => false,
                [Compressor::Crc32c] => true,
                _ => {
                    return Err(key_error(
                        file,
                        &index_key,
                        "only `bytes` (little) and `crc32c` are supported for shard indexes",
                    ));
                }
            }
        }
    };
    let index_at_end = match config.get("index_location").and_then(Value::as_str) {
        None | Some("end") => true,
        Some("start") => false,
        Some(s) => {
            return Err(key_error(
                file,
                &format!("{key}.index_location"),
                format!("`{s}` is not start or end"),
            ));
        }
    };
    Ok(Shard {
        inner,
        chain,
        index_crc,
        index_at_end,
    })
}

/// Parses a v3 array `zarr.json`.
///
/// # Errors
/// [`Error::Volume`] naming `file` and the key.
pub fn parse_v3_array(v: &Value, file: &str) -> Result<ArrayMeta> {
    let shape = dims(
        get(v, file, "", "shape")?,
        file,
        "shape",
        u64::from(u32::MAX),
    )?;
    let dtype = as_str(get(v, file, "", "data_type")?, file, "data_type")?;
    let dtype = dtype_word(dtype, file, "data_type", dtype)?;
    let grid = get(v, file, "", "chunk_grid")?;
    let name = as_str(
        get(grid, file, "chunk_grid", "name")?,
        file,
        "chunk_grid.name",
    )?;
    if name != "regular" {
        return Err(key_error(
            file,
            "chunk_grid.name",
            format!("`{name}`: only the regular grid is supported"),
        ));
    }
    let ck = "chunk_grid.configuration.chunk_shape";
    let chunk_value = grid
        .get("configuration")
        .and_then(|c| c.get("chunk_shape"))
        .ok_or_else(|| key_error(file, ck, "missing"))?;
    let chunks = dims(chunk_value, file, ck, u64::from(u32::MAX))?;
    let chain = v3_chain(get(v, file, "", "codecs")?, file, "codecs", &chunks, 0)?;
    // A shard may hold more than one chunk's bound (its inner chunks are checked); its axes
    // must still match.
    if chain.shard.is_none() || shape.len() != chunks.len() {
        check_chunks(&shape, &chunks, file, ck)?;
    }
    let fill = match v.get("fill_value") {
        None | Some(Value::Null) => 0.0,
        Some(Value::String(s)) if s.starts_with("0x") => {
            let bits = u64::from_str_radix(&s[2..], 16)
                .map_err(|_| key_error(file, "fill_value", format!("`{s}` is not hex")))?;
            match dtype {
                SourceType::F32 => f64::from(f32::from_bits(bits as u32)),
                SourceType::F64 => f64::from_bits(bits),
                _ => bits as f64,
            }
        }
        Some(f) => number(f, file, "fill_value")?,
    };
    let (separator, key_prefix) = match v.get("chunk_key_encoding") {
        None => ('/', true),
        Some(e) => {
            let name = e.get("name").and_then(Value::as_str).unwrap_or("default");
            let sep = e
                .get("configuration")
                .and_then(|c| c.get("separator"))
                .and_then(Value::as_str);
            let prefix = match name {
                "default" => true,
                "v2" => false,
                n => {
                    return Err(key_error(
                        file,
                        "chunk_key_encoding.name",
                        format!("`{n}` is not default or v2"),
                    ));
                }
            };
            let sep = match sep {
                None if prefix => '/',
                None => '.',
                Some("/") => '/',
                Some(".") => '.',
                Some(s) => {
                    return Err(key_error(
                        file,
                        "chunk_key_encoding.configuration.separator",
                        format!("`{s}` is not . or /"),
                    ));
                }
            };
            (sep, prefix)
        }
    };
    Ok(ArrayMeta {
        zarr_format: 3,
        shape,
        chunks,
        dtype,
        fill,
        chain,
        separator,
        key_prefix,
    })
}
