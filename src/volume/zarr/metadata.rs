//! Zarr and OME-Zarr metadata: Zarr v2 (`.zarray`, `.zattrs`, `.zgroup`) and v3 (`zarr.json`)
//! arrays, OME-NGFF 0.4 / 0.5 `multiscales`, `omero` channels and `bioformats2raw.layout`.
//!
//! Everything here is parsed from `serde_json::Value`s so each error can name the file and the
//! key (`s0/zarr.json: key `codecs[1].name`: unknown codec `lzma``). Array shapes and chunk
//! shapes are checked against fixed bounds before anything is allocated from them.

use serde_json::Value;

use crate::error::{Error, Result};
use crate::volume::SourceType;
use crate::voxel::Endian;

/// The most voxels one chunk (or one shard's inner chunk) may hold: 2^26 (256 MiB of f32).
pub const MAX_CHUNK_ELEMENTS: u64 = 1 << 26;
/// The most inner chunks one shard may index (a 16 MiB index).
pub const MAX_SHARD_CHUNKS: u64 = 1 << 20;

/// A bytes-to-bytes codec (v3) or compressor (v2).
#[derive(Clone, Debug, PartialEq)]
pub enum Compressor {
    /// Blosc 1 frames (decoding reads the inner codec and shuffle from the frame header).
    Blosc(super::blosc::Settings),
    /// Zstandard at a level.
    Zstd(i32),
    /// gzip (RFC 1952) at a level.
    Gzip(u32),
    /// zlib (RFC 1950) at a level.
    Zlib(u32),
    /// A CRC-32C of the bytes, appended (4 bytes, little-endian).
    Crc32c,
}

impl Compressor {
    /// The codec's name as the metadata spells it.
    pub fn name(&self) -> String {
        match self {
            Compressor::Blosc(b) => format!(
                "blosc ({}, level {}, {})",
                b.cname,
                b.clevel,
                b.shuffle.v3_name()
            ),
            Compressor::Zstd(l) => format!("zstd (level {l})"),
            Compressor::Gzip(l) => format!("gzip (level {l})"),
            Compressor::Zlib(l) => format!("zlib (level {l})"),
            Compressor::Crc32c => "crc32c".into(),
        }
    }
}

/// How a chunk's bytes become elements: an optional axis order, the element byte order, the
/// bytes codecs (applied in this order when encoding), or a shard of inner chunks.
#[derive(Clone, Debug, PartialEq)]
pub struct Chain {
    /// The stored axis order: stored axis `k` is logical axis `order[k]` (identity: C order).
    pub order: Vec<usize>,
    /// Element byte order.
    pub endian: Endian,
    /// Bytes codecs, in encoding order.
    pub compressors: Vec<Compressor>,
    /// `sharding_indexed`: the chunk is a shard of inner chunks.
    pub shard: Option<Box<Shard>>,
}

/// A `sharding_indexed` codec's configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct Shard {
    /// The inner chunks' shape (divides the shard's).
    pub inner: Vec<u64>,
    /// The inner chunks' codecs.
    pub chain: Chain,
    /// The index's bytes codecs after its little-endian u64 pairs (`crc32c` or none).
    pub index_crc: bool,
    /// Whether the index is at the shard's end (`index_location`, default `end`).
    pub index_at_end: bool,
}

/// One Zarr array's metadata.
#[derive(Clone, Debug, PartialEq)]
pub struct ArrayMeta {
    /// 2 or 3.
    pub zarr_format: u8,
    /// The array's shape, slowest axis first.
    pub shape: Vec<u64>,
    /// The chunk grid's chunk shape (for a sharded array, the shard's shape).
    pub chunks: Vec<u64>,
    /// The element type.
    pub dtype: SourceType,
    /// The fill value of chunks the store lacks (NaN allowed: a read of it then fails).
    pub fill: f64,
    /// The codecs.
    pub chain: Chain,
    /// Chunk keys: the separator between indices.
    pub separator: char,
    /// Chunk keys: v3's default encoding prefixes `c`.
    pub key_prefix: bool,
}

impl ArrayMeta {
    /// The key of the chunk at grid index `idx`, relative to the array's folder.
    pub fn chunk_key(&self, idx: &[u64]) -> String {
        let mut key = String::new();
        if self.key_prefix {
            key.push('c');
        }
        for (i, v) in idx.iter().enumerate() {
            if i > 0 || self.key_prefix {
                key.push(self.separator);
            }
            key.push_str(&v.to_string());
        }
        if idx.is_empty() && !self.key_prefix {
            key.push('0');
        }
        key
    }

    /// The shape of the chunks whose voxels are decoded at once: inner chunks when sharded.
    pub fn read_chunks(&self) -> &[u64] {
        match &self.chain.shard {
            Some(s) => &s.inner,
            None => &self.chunks,
        }
    }
}

/// One axis of a multiscales image.
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    /// `x`, `y`, `z`, `c`, `t`, ...
    pub name: String,
    /// `space`, `time`, `channel` (or empty when the file says none).
    pub kind: String,
    /// The unit, when given.
    pub unit: Option<String>,
}

/// One multiscales level.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    /// The array's path, relative to the image group.
    pub path: String,
    /// Per-axis scale (ones when absent), the multiscales-wide scale folded in.
    pub scale: Vec<f64>,
    /// Per-axis translation, when given.
    pub translation: Option<Vec<f64>>,
}

/// An `omero` channel.
#[derive(Clone, Debug, PartialEq)]
pub struct Channel {
    /// `label`.
    pub label: Option<String>,
    /// `color` (hex RRGGBB).
    pub color: Option<String>,
    /// `window.start`, `window.end`.
    pub window: Option<(f64, f64)>,
}

/// An OME-Zarr image group: its multiscales (the first one) and channels.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// The NGFF version (`0.4`, `0.5`).
    pub version: String,
    /// The axes, slowest first.
    pub axes: Vec<Axis>,
    /// The levels, finest first.
    pub datasets: Vec<Dataset>,
    /// `omero.channels`.
    pub channels: Vec<Channel>,
    /// `multiscales[0].name`.
    pub name: Option<String>,
}

/// What a group's attributes say it is.
#[derive(Clone, Debug, PartialEq)]
pub enum GroupKind {
    /// An image with multiscales.
    Image(Image),
    /// A `bioformats2raw.layout` root: series are subgroups.
    Bioformats2raw,
    /// Neither.
    Other,
}

/// A one-line error naming `file` and `key`.
pub fn key_error(file: &str, key: &str, reason: impl std::fmt::Display) -> Error {
    Error::volume(file, format!("key `{key}`: {reason}"))
}

pub(super) fn get<'a>(v: &'a Value, file: &str, key: &str, name: &str) -> Result<&'a Value> {
    v.get(name)
        .ok_or_else(|| key_error(file, &join(key, name), "missing"))
}

pub(super) fn join(key: &str, name: &str) -> String {
    if key.is_empty() {
        name.to_string()
    } else {
        format!("{key}.{name}")
    }
}

pub(super) fn as_str<'a>(v: &'a Value, file: &str, key: &str) -> Result<&'a str> {
    v.as_str()
        .ok_or_else(|| key_error(file, key, format!("expected a string, found {v}")))
}

pub(super) fn as_array<'a>(v: &'a Value, file: &str, key: &str) -> Result<&'a Vec<Value>> {
    v.as_array()
        .ok_or_else(|| key_error(file, key, "expected a list"))
}

/// A list of positive integers, each at most `max`, 1 to 5 entries.
pub(super) fn dims(v: &Value, file: &str, key: &str, max: u64) -> Result<Vec<u64>> {
    let list = as_array(v, file, key)?;
    if list.is_empty() || list.len() > 5 {
        return Err(key_error(
            file,
            key,
            format!("{} axes: 1 to 5 are supported", list.len()),
        ));
    }
    list.iter()
        .enumerate()
        .map(|(i, n)| {
            n.as_u64().filter(|&n| n >= 1 && n <= max).ok_or_else(|| {
                key_error(
                    file,
                    &format!("{key}[{i}]"),
                    format!("{n} is not an integer in [1, {max}]"),
                )
            })
        })
        .collect()
}

pub(super) fn number(v: &Value, file: &str, key: &str) -> Result<f64> {
    match v {
        Value::Number(n) => n
            .as_f64()
            .ok_or_else(|| key_error(file, key, "not a number")),
        Value::String(s) => match s.as_str() {
            "NaN" => Ok(f64::NAN),
            "Infinity" => Ok(f64::INFINITY),
            "-Infinity" => Ok(f64::NEG_INFINITY),
            _ => Err(key_error(file, key, format!("`{s}` is not a number"))),
        },
        _ => Err(key_error(file, key, format!("{v} is not a number"))),
    }
}

fn v2_dtype(s: &str, file: &str) -> Result<(SourceType, Endian)> {
    let (order, ty) = s.split_at(s.len().min(1));
    let endian = match order {
        "<" | "|" => Endian::Little,
        ">" => Endian::Big,
        _ => return Err(key_error(file, "dtype", format!("`{s}` has no byte order"))),
    };
    Ok((dtype_word(ty, file, "dtype", s)?, endian))
}

pub(super) fn dtype_word(word: &str, file: &str, key: &str, whole: &str) -> Result<SourceType> {
    Ok(match word {
        "u1" | "uint8" => SourceType::U8,
        "i1" | "int8" => SourceType::I8,
        "u2" | "uint16" => SourceType::U16,
        "i2" | "int16" => SourceType::I16,
        "u4" | "uint32" => SourceType::U32,
        "i4" | "int32" => SourceType::I32,
        "f4" | "float32" => SourceType::F32,
        "f8" | "float64" => SourceType::F64,
        _ => {
            return Err(key_error(
                file,
                key,
                format!(
                    "data type `{whole}` is not supported: use uint8, int8, uint16, int16, \
                     uint32, int32, float32 or float64"
                ),
            ));
        }
    })
}

pub(super) fn level(v: &Value, name: &str) -> i64 {
    v.get(name).and_then(Value::as_i64).unwrap_or(0)
}

/// A v2 `compressor` object.
fn v2_compressor(v: &Value, file: &str) -> Result<Compressor> {
    let id = as_str(get(v, file, "compressor", "id")?, file, "compressor.id")?;
    Ok(match id {
        "blosc" => Compressor::Blosc(super::blosc::Settings::from_json(v)),
        "zstd" => Compressor::Zstd(level(v, "level") as i32),
        "gzip" => Compressor::Gzip(level(v, "level").clamp(0, 9) as u32),
        "zlib" => Compressor::Zlib(level(v, "level").clamp(0, 9) as u32),
        other => {
            return Err(key_error(
                file,
                "compressor.id",
                format!("unknown codec `{other}`: blosc, zstd, gzip and zlib are supported"),
            ));
        }
    })
}

/// Parses a `.zarray` (Zarr v2) document.
///
/// # Errors
/// [`Error::Volume`] naming `file` and the key.
pub fn parse_v2_array(v: &Value, file: &str) -> Result<ArrayMeta> {
    let format = get(v, file, "", "zarr_format")?.as_u64();
    if format != Some(2) {
        return Err(key_error(file, "zarr_format", "expected 2 in a .zarray"));
    }
    let shape = dims(
        get(v, file, "", "shape")?,
        file,
        "shape",
        u64::from(u32::MAX),
    )?;
    let chunks = dims(
        get(v, file, "", "chunks")?,
        file,
        "chunks",
        u64::from(u32::MAX),
    )?;
    check_chunks(&shape, &chunks, file, "chunks")?;
    let dtype = as_str(get(v, file, "", "dtype")?, file, "dtype")?;
    let (dtype, endian) = v2_dtype(dtype, file)?;
    let fill = match v.get("fill_value") {
        None | Some(Value::Null) => 0.0,
        Some(f) => number(f, file, "fill_value")?,
    };
    let order = match v.get("order").and_then(Value::as_str).unwrap_or("C") {
        "C" => (0..shape.len()).collect(),
        "F" => (0..shape.len()).rev().collect(),
        o => return Err(key_error(file, "order", format!("`{o}` is not C or F"))),
    };
    let compressors = match v.get("compressor") {
        None | Some(Value::Null) => vec![],
        Some(c) => vec![v2_compressor(c, file)?],
    };
    if let Some(f) = v.get("filters").and_then(Value::as_array)
        && let Some(first) = f.first()
    {
        let id = first.get("id").and_then(Value::as_str).unwrap_or("?");
        return Err(key_error(
            file,
            "filters[0].id",
            format!("unknown codec `{id}`: filters are not supported"),
        ));
    }
    let separator = match v.get("dimension_separator").and_then(Value::as_str) {
        None | Some(".") => '.',
        Some("/") => '/',
        Some(s) => {
            return Err(key_error(
                file,
                "dimension_separator",
                format!("`{s}` is not . or /"),
            ));
        }
    };
    Ok(ArrayMeta {
        zarr_format: 2,
        shape,
        chunks,
        dtype,
        fill,
        chain: Chain {
            order,
            endian,
            compressors,
            shard: None,
        },
        separator,
        key_prefix: false,
    })
}

pub(super) fn check_chunks(shape: &[u64], chunks: &[u64], file: &str, key: &str) -> Result<()> {
    if shape.len() != chunks.len() {
        return Err(key_error(
            file,
            key,
            format!("{} axes, the shape has {}", chunks.len(), shape.len()),
        ));
    }
    let count = chunks.iter().try_fold(1u64, |a, &c| a.checked_mul(c));
    if count.is_none_or(|c| c > MAX_CHUNK_ELEMENTS) {
        return Err(key_error(
            file,
            key,
            format!("{chunks:?} holds more than {MAX_CHUNK_ELEMENTS} elements per chunk"),
        ));
    }
    Ok(())
}

/// What the attributes of a group say: an image, a bioformats2raw root, or neither. `attrs`
/// is `.zattrs` (v2) or `zarr.json`'s `attributes` (v3); OME 0.5 keeps its keys under `ome`.
///
/// # Errors
/// [`Error::Volume`] naming `file` and the key of a malformed `multiscales`.
pub fn parse_group(attrs: &Value, file: &str) -> Result<GroupKind> {
    let (ome, prefix) = match attrs.get("ome") {
        Some(o) => (o, "ome."),
        None => (attrs, ""),
    };
    let k = |s: &str| format!("{prefix}{s}");
    if ome.get("bioformats2raw.layout").is_some() && ome.get("multiscales").is_none() {
        return Ok(GroupKind::Bioformats2raw);
    }
    let Some(ms) = ome.get("multiscales") else {
        return Ok(GroupKind::Other);
    };
    let ms = as_array(ms, file, &k("multiscales"))?;
    let first = ms
        .first()
        .ok_or_else(|| key_error(file, &k("multiscales"), "empty"))?;
    let mk = k("multiscales[0]");
    let version = first
        .get("version")
        .or_else(|| ome.get("version"))
        .and_then(Value::as_str)
        .unwrap_or("0.4")
        .to_string();
    let axes_v = as_array(get(first, file, &mk, "axes")?, file, &format!("{mk}.axes"))?;
    if !(2..=5).contains(&axes_v.len()) {
        return Err(key_error(
            file,
            &format!("{mk}.axes"),
            format!("{} axes: 2 to 5 are supported", axes_v.len()),
        ));
    }
    let mut axes = Vec::new();
    for (i, a) in axes_v.iter().enumerate() {
        let ak = format!("{mk}.axes[{i}]");
        let axis = match a {
            Value::String(s) => Axis {
                name: s.clone(),
                kind: String::new(),
                unit: None,
            },
            _ => Axis {
                name: as_str(get(a, file, &ak, "name")?, file, &format!("{ak}.name"))?.into(),
                kind: a.get("type").and_then(Value::as_str).unwrap_or("").into(),
                unit: a.get("unit").and_then(Value::as_str).map(String::from),
            },
        };
        axes.push(axis);
    }
    let n = axes.len();
    let global = transforms(first.get("coordinateTransformations"), file, &mk, n)?;
    let ds = as_array(
        get(first, file, &mk, "datasets")?,
        file,
        &format!("{mk}.datasets"),
    )?;
    if ds.is_empty() {
        return Err(key_error(file, &format!("{mk}.datasets"), "empty"));
    }
    let mut datasets = Vec::new();
    for (i, d) in ds.iter().enumerate() {
        let dk = format!("{mk}.datasets[{i}]");
        let path = as_str(get(d, file, &dk, "path")?, file, &format!("{dk}.path"))?;
        let (scale, translation) = transforms(d.get("coordinateTransformations"), file, &dk, n)?;
        let scale = scale.iter().zip(&global.0).map(|(a, b)| a * b).collect();
        datasets.push(Dataset {
            path: path.to_string(),
            scale,
            translation,
        });
    }
    let channels = ome
        .get("omero")
        .and_then(|o| o.get("channels"))
        .and_then(Value::as_array)
        .map(|cs| cs.iter().map(channel).collect())
        .unwrap_or_default();
    Ok(GroupKind::Image(Image {
        version,
        axes,
        datasets,
        channels,
        name: first.get("name").and_then(Value::as_str).map(String::from),
    }))
}

fn channel(c: &Value) -> Channel {
    let w = c.get("window");
    let start = w.and_then(|w| w.get("start")).and_then(Value::as_f64);
    let end = w.and_then(|w| w.get("end")).and_then(Value::as_f64);
    Channel {
        label: c.get("label").and_then(Value::as_str).map(String::from),
        color: c.get("color").and_then(Value::as_str).map(String::from),
        window: start.zip(end),
    }
}

type Transforms = (Vec<f64>, Option<Vec<f64>>);

/// A `coordinateTransformations` list: the product of its scales (ones when none) and its
/// translation.
fn transforms(v: Option<&Value>, file: &str, key: &str, n: usize) -> Result<Transforms> {
    let mut scale = vec![1.0; n];
    let mut translation = None;
    let Some(v) = v else {
        return Ok((scale, translation));
    };
    let tk = format!("{key}.coordinateTransformations");
    for (i, t) in as_array(v, file, &tk)?.iter().enumerate() {
        let k = format!("{tk}[{i}]");
        let kind = as_str(get(t, file, &k, "type")?, file, &format!("{k}.type"))?;
        let values = |name: &str| -> Result<Vec<f64>> {
            let vk = format!("{k}.{name}");
            let list = as_array(get(t, file, &k, name)?, file, &vk)?;
            if list.len() != n {
                return Err(key_error(
                    file,
                    &vk,
                    format!("{} values for {n} axes", list.len()),
                ));
            }
            list.iter()
                .enumerate()
                .map(|(j, x)| {
                    x.as_f64().filter(|x| x.is_finite()).ok_or_else(|| {
                        key_error(file, &format!("{vk}[{j}]"), format!("{x} is not finite"))
                    })
                })
                .collect()
        };
        match kind {
            "scale" => {
                for (s, v) in scale.iter_mut().zip(values("scale")?) {
                    *s *= v;
                }
            }
            "translation" => translation = Some(values("translation")?),
            "identity" => {}
            other => {
                return Err(key_error(
                    file,
                    &format!("{k}.type"),
                    format!("`{other}` is not scale, translation or identity"),
                ));
            }
        }
    }
    Ok((scale, translation))
}

/// A `bioformats2raw` root's series names: `OME`'s `series` list when it has one.
pub fn series_list(ome_attrs: &Value) -> Option<Vec<String>> {
    let ome = ome_attrs.get("ome").unwrap_or(ome_attrs);
    let list = ome.get("series")?.as_array()?;
    list.iter().map(|s| s.as_str().map(String::from)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::zarr::metadata_v3::parse_v3_array;
    use serde_json::json;

    #[test]
    fn v2_and_v3_arrays_parse() {
        let v2 = json!({"zarr_format": 2, "shape": [4, 6], "chunks": [2, 3], "dtype": "<u2",
            "compressor": {"id": "blosc", "cname": "lz4"}, "fill_value": 7, "order": "F",
            "filters": null, "dimension_separator": "/"});
        let a = parse_v2_array(&v2, "a/.zarray").unwrap();
        assert_eq!(a.chain.order, vec![1, 0]);
        assert_eq!(a.fill, 7.0);
        assert_eq!(a.chunk_key(&[1, 2]), "1/2");
        let v3 = json!({"zarr_format": 3, "node_type": "array", "shape": [8, 8],
            "data_type": "float32", "fill_value": "NaN",
            "chunk_grid": {"name": "regular", "configuration": {"chunk_shape": [4, 8]}},
            "codecs": [{"name": "sharding_indexed", "configuration": {"chunk_shape": [2, 4],
              "codecs": [{"name": "bytes", "configuration": {"endian": "little"}},
                         {"name": "zstd", "configuration": {"level": 3}}],
              "index_codecs": [{"name": "bytes"}, {"name": "crc32c"}]}}]});
        let a = parse_v3_array(&v3, "b/zarr.json").unwrap();
        assert!(a.fill.is_nan());
        assert_eq!(a.chunk_key(&[1, 0]), "c/1/0");
        let s = a.chain.shard.as_ref().unwrap();
        assert!(s.index_crc && s.index_at_end);
        assert_eq!(a.read_chunks(), &[2, 4]);
        let mut bad = v3.clone();
        bad["codecs"][0]["configuration"]["codecs"][1]["name"] = json!("lzma");
        let e = parse_v3_array(&bad, "b/zarr.json").unwrap_err().to_string();
        assert!(e.contains("b/zarr.json") && e.contains("codecs[0].configuration.codecs[1].name"));
        assert!(e.contains("unknown codec `lzma`"), "{e}");
    }

    #[test]
    fn huge_chunks_are_refused_before_allocation() {
        let v2 = json!({"zarr_format": 2, "shape": [70000, 70000, 70000],
            "chunks": [70000, 70000, 70000], "dtype": "<u2"});
        let e = parse_v2_array(&v2, "a/.zarray").unwrap_err().to_string();
        assert!(e.contains("key `chunks`"), "{e}");
    }
}
