//! One level's chunks: which store key holds a chunk (or which bytes of which shard), its
//! bytes decoded, and the 3D block of one (t, c) cut out of it, mapped into the renderer's
//! precision. Every chunk read checks its decoded size against the array's chunk shape.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use super::codecs;
use super::metadata::{ArrayMeta, Compressor};
use super::sharding::{self, Entry};
use super::store::{MAX_VALUE_BYTES, Range, Store};
use crate::error::{Error, Result};
use crate::volume::SourceType;
use crate::volume::Voxels;
use crate::volume::bricks::Precision;
use crate::voxel::Endian;

/// One level: its array, the array's key prefix in the store, its (x, y, z) dimensions.
#[derive(Clone, Debug)]
pub struct Level {
    /// The array's metadata.
    pub meta: ArrayMeta,
    /// The array's folder key (`0/s0`), no trailing slash.
    pub key: String,
    /// Voxels along x, y, z.
    pub dims: [u32; 3],
}

/// Which array axis is x, y, z, t and c, and the t and c read.
#[derive(Clone, Debug, PartialEq)]
pub struct Axes {
    /// The array axes of x, y and z (`None`: a 2D image, depth 1).
    pub space: [Option<usize>; 3],
    /// The array axis of t.
    pub t: Option<usize>,
    /// The array axis of c.
    pub c: Option<usize>,
    /// The time point read.
    pub t_at: u64,
    /// The channel read.
    pub c_at: u64,
}

/// How file values become stored values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Map {
    /// u8 and u16 data, as they are.
    Direct,
    /// `round(65535 (v - lo) / span)`, clamped (span 0: all 0).
    Linear {
        /// The value mapped to 0.
        lo: f64,
        /// The value range mapped to 65535.
        span: f64,
    },
}

/// A decoded block: the chunk's part inside the level, x fastest.
#[derive(Clone, Debug)]
pub struct Block {
    /// Voxels along x, y, z.
    pub dims: [usize; 3],
    /// The voxels, in the source's precision.
    pub voxels: Voxels,
}

impl Block {
    /// Bytes the block holds.
    pub fn bytes(&self) -> usize {
        self.voxels.len() * self.voxels.bytes_per_voxel()
    }
}

/// Shard indexes read so far (bounded: cleared when it passes [`MAX_INDEXES`]).
pub type IndexCache = Mutex<HashMap<String, Arc<Option<Vec<Entry>>>>>;
/// The most shard indexes kept.
pub const MAX_INDEXES: usize = 4096;

/// The chunk-grid index (all axes) of the read chunk at spatial grid index `g`.
fn grid_index(level: &Level, axes: &Axes, g: [u64; 3]) -> Vec<u64> {
    let chunks = level.meta.read_chunks();
    let mut idx = vec![0u64; chunks.len()];
    for (i, a) in axes.space.iter().enumerate() {
        if let Some(a) = a {
            idx[*a] = g[i];
        }
    }
    if let Some(t) = axes.t {
        idx[t] = axes.t_at / chunks[t];
    }
    if let Some(c) = axes.c {
        idx[c] = axes.c_at / chunks[c];
    }
    idx
}

/// The encoded bytes of the read chunk at grid index `idx` (`None`: the store lacks it).
fn fetch(
    store: &dyn Store,
    level: &Level,
    idx: &[u64],
    indexes: &IndexCache,
) -> Result<Option<Vec<u8>>> {
    let meta = &level.meta;
    let Some(spec) = &meta.chain.shard else {
        let key = format!("{}/{}", level.key, meta.chunk_key(idx));
        return store.get(&key, MAX_VALUE_BYTES);
    };
    let per = sharding::per_shard(&meta.chunks, spec);
    let shard: Vec<u64> = idx.iter().zip(&per).map(|(i, p)| i / p).collect();
    let mut inner = 0u64;
    for ((i, p), _) in idx.iter().zip(&per).zip(&shard) {
        inner = inner * p + i % p;
    }
    let key = format!("{}/{}", level.key, meta.chunk_key(&shard));
    let cached = indexes.lock().ok().and_then(|m| m.get(&key).cloned());
    let index = match cached {
        Some(i) => i,
        None => {
            let count: u64 = per.iter().product();
            let len = sharding::index_len(count, spec.index_crc);
            let range = if spec.index_at_end {
                Range::Suffix(len)
            } else {
                Range::At { offset: 0, len }
            };
            let parsed = match store.get_range(&key, range)? {
                None => None,
                Some(bytes) => Some(
                    sharding::parse_index(&bytes, count, spec.index_crc, None)
                        .map_err(|e| Error::volume(store.name_of(&key), e))?,
                ),
            };
            let parsed = Arc::new(parsed);
            if let Ok(mut m) = indexes.lock() {
                if m.len() >= MAX_INDEXES {
                    m.clear();
                }
                m.insert(key.clone(), parsed.clone());
            }
            parsed
        }
    };
    let Some(entries) = index.as_ref() else {
        return Ok(None);
    };
    let Some((offset, len)) = entries.get(inner as usize).copied().flatten() else {
        return Ok(None);
    };
    if len > MAX_VALUE_BYTES {
        return Err(Error::volume(
            store.name_of(&key),
            format!("inner chunk {inner} of {len} bytes is too large"),
        ));
    }
    let bytes = store
        .get_range(&key, Range::At { offset, len })?
        .ok_or_else(|| Error::volume(store.name_of(&key), "shard vanished while read"))?;
    if bytes.len() as u64 != len {
        return Err(Error::volume(
            store.name_of(&key),
            format!(
                "inner chunk {inner} truncated: {} of {len} bytes",
                bytes.len()
            ),
        ));
    }
    Ok(Some(bytes))
}

/// The encoded bytes of spatial chunk `g` as the store holds them (`None`: the store lacks it),
/// for benchmarks that time the codecs apart from the reads.
///
/// # Errors
/// As [`values`].
pub fn encoded(
    store: &dyn Store,
    level: &Level,
    axes: &Axes,
    g: [u64; 3],
    indexes: &IndexCache,
) -> Result<Option<Vec<u8>>> {
    fetch(store, level, &grid_index(level, axes, g), indexes)
}

/// The decoded elements of a read chunk (little- or big-endian bytes), or `None` for fill.
fn decoded(
    store: &dyn Store,
    level: &Level,
    idx: &[u64],
    indexes: &IndexCache,
) -> Result<Option<Vec<u8>>> {
    match fetch(store, level, idx, indexes)? {
        Some(bytes) => decode_fetched(store, level, idx, bytes).map(Some),
        None => Ok(None),
    }
}

/// The decoded elements of the read chunk at `idx` from its stored `bytes`.
fn decode_fetched(
    store: &dyn Store,
    level: &Level,
    idx: &[u64],
    bytes: Vec<u8>,
) -> Result<Vec<u8>> {
    let meta = &level.meta;
    let chain = match &meta.chain.shard {
        Some(s) => &s.chain,
        None => &meta.chain,
    };
    let elements: u64 = meta.read_chunks().iter().product();
    let expected = elements as usize * meta.dtype.size();
    let name = || store.name_of(&format!("{}/{}", level.key, meta.chunk_key(idx)));
    let out = codecs::decode(&chain.compressors, bytes, expected)
        .map_err(|e| Error::volume(name(), e))?;
    if out.len() != expected {
        return Err(Error::volume(
            name(),
            format!(
                "chunk of the wrong size: {} bytes decoded, the chunk shape {:?} of {} needs {expected}",
                out.len(),
                meta.read_chunks(),
                meta.dtype.name()
            ),
        ));
    }
    Ok(out)
}

/// The block of spatial chunk `g` (its part inside the level) as file values.
///
/// # Errors
/// [`Error::Volume`] naming the chunk or shard for a failed read or a bad chunk.
pub fn values(
    store: &dyn Store,
    level: &Level,
    axes: &Axes,
    g: [u64; 3],
    indexes: &IndexCache,
) -> Result<([usize; 3], Vec<f64>)> {
    let meta = &level.meta;
    match present_values(store, level, axes, g, indexes)? {
        Some(v) => Ok(v),
        None => {
            let (dims, _, _) = layout(level, axes, g);
            Ok((dims, vec![meta.fill; dims.iter().product()]))
        }
    }
}

/// As [`values`], `None` for a chunk the store lacks.
///
/// # Errors
/// As [`values`].
pub fn present_values(
    store: &dyn Store,
    level: &Level,
    axes: &Axes,
    g: [u64; 3],
    indexes: &IndexCache,
) -> Result<Option<([usize; 3], Vec<f64>)>> {
    let (dims, first, strides) = layout(level, axes, g);
    let count = dims.iter().product();
    let meta = &level.meta;
    let Some(bytes) = decoded(store, level, &grid_index(level, axes, g), indexes)? else {
        return Ok(None);
    };
    let (ty, endian) = (
        meta.dtype,
        meta.chain
            .shard
            .as_ref()
            .map_or(meta.chain.endian, |s| s.chain.endian),
    );
    let mut out = Vec::with_capacity(count);
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            let row = first + z * strides[2] + y * strides[1];
            for x in 0..dims[0] {
                out.push(codecs::element(&bytes, row + x * strides[0], ty, endian));
            }
        }
    }
    Ok(Some((dims, out)))
}

/// The spatial extent of chunk `g` inside the level, the element offset of its first voxel
/// (at the fixed t and c) and the element strides along x, y, z in the decoded chunk.
fn layout(level: &Level, axes: &Axes, g: [u64; 3]) -> ([usize; 3], usize, [usize; 3]) {
    let meta = &level.meta;
    let chunks = meta.read_chunks();
    let order = match &meta.chain.shard {
        Some(s) => &s.chain.order,
        None => &meta.chain.order,
    };
    // Stored axis k holds logical axis order[k]; C order over the stored shape.
    let mut stride = vec![0usize; chunks.len()];
    let mut s = 1usize;
    for &a in order.iter().rev() {
        stride[a] = s;
        s *= chunks[a] as usize;
    }
    let mut dims = [1usize; 3];
    let mut strides = [0usize; 3];
    for i in 0..3 {
        if let Some(a) = axes.space[i] {
            let c = chunks[a];
            let n = u64::from(level.dims[i]);
            dims[i] = c.min(n - g[i] * c) as usize;
            strides[i] = stride[a];
        }
    }
    let mut first = 0;
    if let Some(t) = axes.t {
        first += (axes.t_at % chunks[t]) as usize * stride[t];
    }
    if let Some(c) = axes.c {
        first += (axes.c_at % chunks[c]) as usize * stride[c];
    }
    (dims, first, strides)
}

/// The block of spatial chunk `g`, mapped by `map` into `precision`.
///
/// # Errors
/// As [`values`], and for a non-finite value in a mapped (float) level.
pub fn block(
    store: &dyn Store,
    level: &Level,
    axes: &Axes,
    g: [u64; 3],
    indexes: &IndexCache,
    map: Map,
    precision: Precision,
) -> Result<Block> {
    let meta = &level.meta;
    let direct = map == Map::Direct
        && matches!(
            (meta.dtype, precision),
            (SourceType::U8, Precision::U8) | (SourceType::U16, Precision::U16)
        );
    if direct {
        let (dims, first, strides) = layout(level, axes, g);
        let count: usize = dims.iter().product();
        let idx = grid_index(level, axes, g);
        let bytes = match fetch(store, level, &idx, indexes)? {
            None => None,
            Some(stored) => match whole_in_place(level, axes, g, &stored, precision) {
                Some(block) => return Ok(block),
                None => Some(decode_fetched(store, level, &idx, stored)?),
            },
        };
        let endian = meta
            .chain
            .shard
            .as_ref()
            .map_or(meta.chain.endian, |s| s.chain.endian);
        let voxels = match (precision, bytes) {
            (Precision::U8, None) => Voxels::U8(vec![meta.fill.clamp(0.0, 255.0) as u8; count]),
            (Precision::U16, None) => {
                Voxels::U16(vec![meta.fill.clamp(0.0, 65535.0) as u16; count])
            }
            (Precision::U8, Some(b)) => {
                let mut v = Vec::with_capacity(count);
                rows(dims, first, strides, |row, n, step| {
                    v.extend((0..n).map(|x| b[row + x * step]));
                });
                Voxels::U8(v)
            }
            (Precision::U16, Some(b)) => {
                let mut v = Vec::with_capacity(count);
                let read = |i: usize| match endian {
                    Endian::Little => u16::from_le_bytes([b[2 * i], b[2 * i + 1]]),
                    Endian::Big => u16::from_be_bytes([b[2 * i], b[2 * i + 1]]),
                };
                rows(dims, first, strides, |row, n, step| {
                    if step == 1 && endian == Endian::Little {
                        v.extend(
                            b[2 * row..2 * (row + n)]
                                .chunks_exact(2)
                                .map(|c| u16::from_le_bytes([c[0], c[1]])),
                        );
                    } else {
                        v.extend((0..n).map(|x| read(row + x * step)));
                    }
                });
                Voxels::U16(v)
            }
        };
        return Ok(Block { dims, voxels });
    }
    let (dims, vals) = values(store, level, axes, g, indexes)?;
    if let Some(bad) = vals.iter().find(|v| !v.is_finite()) {
        return Err(Error::volume(
            store.name_of(&format!(
                "{}/{}",
                level.key,
                meta.chunk_key(&grid_index(level, axes, g))
            )),
            format!("non-finite value {bad} (a missing chunk reads the fill value)"),
        ));
    }
    let voxels = match map {
        Map::Direct => match precision {
            Precision::U8 => Voxels::U8(vals.iter().map(|v| v.clamp(0.0, 255.0) as u8).collect()),
            Precision::U16 => {
                Voxels::U16(vals.iter().map(|v| v.clamp(0.0, 65535.0) as u16).collect())
            }
        },
        Map::Linear { lo, span } => Voxels::U16(
            vals.iter()
                .map(|v| {
                    if span > 0.0 {
                        (65535.0 * ((v - lo) / span)).round().clamp(0.0, 65535.0) as u16
                    } else {
                        0
                    }
                })
                .collect(),
        ),
    };
    Ok(Block { dims, voxels })
}

/// The block of chunk `g` decoded from its `stored` bytes straight into its voxels, when that
/// needs no re-cut: u8, or little-endian u16 on a little-endian host, a chunk that is one whole
/// x-fastest block (no t or c inside it, not cut by the level's edge) and a chain
/// [`codecs::decode_into`] takes. `None` otherwise, and for any chunk that does not decode
/// exactly (the caller's general path then gives the message).
fn whole_in_place(
    level: &Level,
    axes: &Axes,
    g: [u64; 3],
    stored: &[u8],
    precision: Precision,
) -> Option<Block> {
    let meta = &level.meta;
    let (dims, first, strides) = layout(level, axes, g);
    let count: usize = dims.iter().product();
    let elements: u64 = meta.read_chunks().iter().product();
    let chain = match &meta.chain.shard {
        Some(s) => &s.chain,
        None => &meta.chain,
    };
    let contiguous = first == 0
        && strides == [1, dims[0], dims[0] * dims[1]]
        && count as u64 == elements
        && (precision == Precision::U8
            || (chain.endian == Endian::Little && cfg!(target_endian = "little")));
    if !contiguous || !matches!(chain.compressors.as_slice(), [] | [Compressor::Zstd(_)]) {
        return None;
    }
    let voxels = match precision {
        Precision::U8 => {
            let mut v = vec![0u8; count];
            codecs::decode_into(&chain.compressors, stored, &mut v).then_some(Voxels::U8(v))
        }
        Precision::U16 => {
            let mut v = vec![0u16; count];
            codecs::decode_into(&chain.compressors, stored, bytemuck::cast_slice_mut(&mut v))
                .then_some(Voxels::U16(v))
        }
    };
    voxels.map(|voxels| Block { dims, voxels })
}

/// Calls `f(first element, count, x stride)` for every row of a block.
fn rows(
    dims: [usize; 3],
    first: usize,
    strides: [usize; 3],
    mut f: impl FnMut(usize, usize, usize),
) {
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            f(first + z * strides[2] + y * strides[1], dims[0], strides[0]);
        }
    }
}
