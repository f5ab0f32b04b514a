//! [`ZarrSource`]: an OME-Zarr image as a [`BrickSource`]. Opening finds the image (the
//! folder or URL given, its parent when that is one array, a `bioformats2raw.layout` series),
//! reads every multiscales level's array metadata, maps the axes, checks that the levels halve
//! as SPEC §8's do, and fixes the value mapping. Reads decode only the chunks a box touches,
//! in parallel, through a chunk cache bounded in bytes.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use rayon::prelude::*;

use super::chunks::{self, Axes, Block, IndexCache, Level, Map};
use super::hierarchy::{Pick, array_meta, check_levels, child, map_axes, node, pick_series};
use super::metadata::{self, GroupKind, Image, key_error};
use super::store::Store;
use crate::error::{Error, Result};
use crate::volume::bricks::{BrickSource, Precision, Region};
use crate::volume::{SourceInfo, SourceType, Voxels};

/// The chunk-cache budget of a source opened outside any host budget (benchmarks, whole
/// loads): 256 MiB of decoded blocks. A paged source takes its share of the host budget
/// instead ([`crate::volume::budget::chunk_cache_share`]).
pub const DEFAULT_CACHE_BYTES: usize = crate::volume::budget::MAX_CHUNK_CACHE as usize;
/// Levels up to this many voxels are scanned whole for a float or signed value range; larger
/// ones take the range of the coarsest level the file holds.
pub const SCAN_VOXELS: u64 = 1 << 27;
/// The most chunks a value-range scan visits.
pub const MAX_SCAN_CHUNKS: u64 = 1 << 20;

/// An OME-Zarr image's levels, read through a store.
pub struct ZarrSource {
    store: Arc<dyn Store>,
    name: String,
    /// The image group's key in the store.
    pub image_key: String,
    /// The image's multiscales and channels.
    pub image: Image,
    levels: Vec<Level>,
    dims: Vec<[u32; 3]>,
    axes: Axes,
    spacing: [f64; 3],
    /// Level 0's translation along x, y, z, when the file gives one.
    pub translation: Option<[f64; 3]>,
    precision: Precision,
    map: Map,
    info: SourceInfo,
    /// The series picked and how many there were, for `bioformats2raw.layout`.
    pub series: Option<(String, usize, usize)>,
    cache: Mutex<Cache>,
    indexes: IndexCache,
}

struct Cache {
    blocks: HashMap<(u32, [u64; 3]), (Arc<Block>, u64)>,
    bytes: usize,
    budget: usize,
    tick: u64,
}

impl Cache {
    fn get(&mut self, key: &(u32, [u64; 3])) -> Option<Arc<Block>> {
        self.tick += 1;
        let tick = self.tick;
        self.blocks.get_mut(key).map(|(b, t)| {
            *t = tick;
            b.clone()
        })
    }

    fn put(&mut self, key: (u32, [u64; 3]), block: Arc<Block>) {
        self.tick += 1;
        let size = block.bytes();
        if size > self.budget {
            return;
        }
        while self.bytes + size > self.budget {
            let Some(oldest) = self
                .blocks
                .iter()
                .min_by_key(|(_, (_, t))| *t)
                .map(|(k, _)| *k)
            else {
                break;
            };
            if let Some((b, _)) = self.blocks.remove(&oldest) {
                self.bytes -= b.bytes();
            }
        }
        if let Some((old, _)) = self.blocks.insert(key, (block, self.tick)) {
            self.bytes -= old.bytes();
        }
        self.bytes += size;
    }
}

impl ZarrSource {
    /// Opens the image at the store's root (or the series `pick` names below it).
    ///
    /// # Errors
    /// [`Error::Volume`] naming the file and key: no metadata, no multiscales, a level naming
    /// a missing array, levels that do not halve, axes without x and y, `t` or `c` out of
    /// range, unsupported codecs or types, non-finite values in a float level.
    pub fn open(store: Arc<dyn Store>, pick: &Pick) -> Result<ZarrSource> {
        let s = store.as_ref();
        let (mut format, mut attrs, array) = node(s, "")?.ok_or_else(|| {
            Error::volume(
                s.root(),
                "no zarr.json, .zattrs or .zarray: not a Zarr hierarchy",
            )
        })?;
        if array {
            return Err(Error::volume(
                s.root(),
                "is one array: open the image group above it (the folder whose metadata has \
                 `multiscales`)",
            ));
        }
        let mut image_key = String::new();
        let mut series = None;
        let meta_file = |key: &str, format: u8| {
            s.name_of(&child(
                key,
                if format == 3 { "zarr.json" } else { ".zattrs" },
            ))
        };
        let mut kind = metadata::parse_group(&attrs, &meta_file("", format))?;
        if kind == GroupKind::Bioformats2raw {
            let (name, index, count) = pick_series(s, pick.series.as_deref())?;
            let (f, a, _) = node(s, &name)?
                .ok_or_else(|| Error::volume(s.name_of(&name), "series has no metadata"))?;
            (format, attrs) = (f, a);
            kind = metadata::parse_group(&attrs, &meta_file(&name, format))?;
            series = Some((name.clone(), index, count));
            image_key = name;
        }
        let GroupKind::Image(mut image) = kind else {
            return Err(key_error(
                &meta_file(&image_key, format),
                "multiscales",
                "missing: not an OME-Zarr image",
            ));
        };
        let file = meta_file(&image_key, format);
        if let Some(array) = &pick.array {
            let at = image
                .datasets
                .iter()
                .position(|d| d.path.trim_matches('/') == array);
            let Some(at) = at else {
                return Err(key_error(
                    &file,
                    "multiscales[0].datasets",
                    format!("no level `{array}`"),
                ));
            };
            image.datasets.drain(..at);
        }
        let axes = map_axes(&image, &file, pick)?;
        let mut levels = Vec::new();
        for (i, d) in image.datasets.iter().enumerate() {
            let key = child(&image_key, &d.path);
            let meta = array_meta(s, &key, format)?.ok_or_else(|| {
                key_error(
                    &file,
                    &format!("multiscales[0].datasets[{i}].path"),
                    format!("names `{}`, which holds no array", d.path),
                )
            })?;
            if meta.shape.len() != image.axes.len() {
                return Err(key_error(
                    &s.name_of(&key),
                    "shape",
                    format!(
                        "{} axes, the multiscales has {}",
                        meta.shape.len(),
                        image.axes.len()
                    ),
                ));
            }
            let dims = [0, 1, 2].map(|j| axes.space[j].map_or(1, |a| meta.shape[a] as u32));
            levels.push(Level { meta, key, dims });
        }
        check_levels(&levels, &axes, &file)?;
        let scale = &image.datasets[0].scale;
        let spacing = [0, 1, 2].map(|j| axes.space[j].map_or(1.0, |a| scale[a]));
        if let Some((j, v)) = spacing
            .iter()
            .enumerate()
            .find(|(_, v)| v.partial_cmp(&&0.0) != Some(std::cmp::Ordering::Greater))
        {
            return Err(key_error(
                &file,
                "multiscales[0].datasets[0].coordinateTransformations",
                format!("scale {v} of axis {} is not > 0", ["x", "y", "z"][j]),
            ));
        }
        let translation = image.datasets[0]
            .translation
            .as_ref()
            .map(|t| [0, 1, 2].map(|j| axes.space[j].map_or(0.0, |a| t[a])));
        let dtype = levels[0].meta.dtype;
        let precision = if dtype == SourceType::U8 {
            Precision::U8
        } else {
            Precision::U16
        };
        let version = format!(
            "OME-Zarr {} (Zarr v{format}){}",
            image.version,
            series
                .as_ref()
                .map(|(n, i, c): &(String, usize, usize)| format!(
                    ", series `{n}` ({} of {c})",
                    i + 1
                ))
                .unwrap_or_default()
        );
        let dims: Vec<[u32; 3]> = levels.iter().map(|l| l.dims).collect();
        let mut source = ZarrSource {
            name: s.root().to_string(),
            store: store.clone(),
            image_key,
            image,
            levels,
            dims,
            axes,
            spacing,
            translation,
            precision,
            map: Map::Direct,
            info: SourceInfo {
                format: version,
                source_type: dtype,
                value_range: (0.0, 0.0),
                credits: vec![],
            },
            series,
            cache: Mutex::new(Cache {
                blocks: HashMap::new(),
                bytes: 0,
                budget: DEFAULT_CACHE_BYTES,
                tick: 0,
            }),
            indexes: Mutex::new(HashMap::new()),
        };
        if let Some(n) = &source.image.name {
            source.info.credits.push(format!("name: {n}"));
        }
        // u8 and u16 map as they are: no scan (a whole load reports the voxels' own range).
        let (lo, hi) = if matches!(dtype, SourceType::U8 | SourceType::U16) {
            (
                0.0,
                if dtype == SourceType::U8 {
                    255.0
                } else {
                    65535.0
                },
            )
        } else {
            source.scan_range()?
        };
        source.info.value_range = (lo, hi);
        if !matches!(dtype, SourceType::U8 | SourceType::U16) {
            source.map = Map::Linear { lo, span: hi - lo };
        }
        Ok(source)
    }

    /// Sets the chunk cache's byte budget (and empties it): what
    /// [`BrickSource::cache_bytes`] reports from then on.
    pub fn set_cache_budget(&self, bytes: usize) {
        if let Ok(mut c) = self.cache.lock() {
            c.blocks.clear();
            c.bytes = 0;
            c.budget = bytes;
        }
    }

    /// The store the source reads.
    pub fn store(&self) -> &dyn Store {
        self.store.as_ref()
    }

    /// Each level's array metadata and key.
    pub fn level_arrays(&self) -> &[Level] {
        &self.levels
    }

    /// The axes picked (x, y, z, t, c).
    pub fn axes(&self) -> &Axes {
        &self.axes
    }

    /// The min and max file value of the first level of at most [`SCAN_VOXELS`] (level 0 for
    /// all but large volumes; the coarsest held when none is that small).
    fn scan_range(&self) -> Result<(f64, f64)> {
        let level = self
            .levels
            .iter()
            .position(|l| l.dims.iter().map(|&n| u64::from(n)).product::<u64>() <= SCAN_VOXELS)
            .unwrap_or(self.levels.len() - 1);
        self.scan_level(level)
    }

    /// The min and max file value of `level`; a non-finite value is an error.
    fn scan_level(&self, level: usize) -> Result<(f64, f64)> {
        let grid = self.grid(level as u32);
        if grid.iter().product::<u64>() > MAX_SCAN_CHUNKS {
            return Err(Error::volume(
                self.store.name_of(&self.levels[level].key),
                format!(
                    "{grid:?} chunks to scan for the value range of a {} level: more than                      {MAX_SCAN_CHUNKS}",
                    self.levels[level].meta.dtype.name()
                ),
            ));
        }
        let all: Vec<[u64; 3]> = (0..grid[2])
            .flat_map(|z| (0..grid[1]).flat_map(move |y| (0..grid[0]).map(move |x| [x, y, z])))
            .collect();
        let l = &self.levels[level];
        let ranges: Vec<(f64, f64)> = all
            .par_iter()
            .map(|g| {
                // A chunk the store lacks holds the fill value only.
                let v =
                    match chunks::present_values(self.store(), l, &self.axes, *g, &self.indexes)? {
                        Some((_, v)) => v,
                        None => vec![l.meta.fill],
                    };
                let mut r = (f64::INFINITY, f64::NEG_INFINITY);
                for x in v {
                    if !x.is_finite() {
                        return Err(Error::volume(
                            self.store.name_of(&l.key),
                            format!(
                                "non-finite value {x} in chunk {g:?} (x, y, z) of level {level}"
                            ),
                        ));
                    }
                    r = (r.0.min(x), r.1.max(x));
                }
                Ok(r)
            })
            .collect::<Result<_>>()?;
        let r = ranges
            .into_iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |a, b| {
                (a.0.min(b.0), a.1.max(b.1))
            });
        Ok(if r.0 <= r.1 { r } else { (0.0, 0.0) })
    }

    /// The encoded bytes of read chunk `g` (x, y, z) of `level` as stored (`None`: absent),
    /// and the decoded size it must have: for benchmarks that time the codecs alone.
    ///
    /// # Errors
    /// As [`BrickSource::read_region`].
    pub fn encoded_chunk(&self, level: u32, g: [u64; 3]) -> Result<Option<(Vec<u8>, usize)>> {
        let l = self.level(level)?;
        let bytes = chunks::encoded(self.store(), l, &self.axes, g, &self.indexes)?;
        let size = l.meta.read_chunks().iter().product::<u64>() as usize * l.meta.dtype.size();
        Ok(bytes.map(|b| (b, size)))
    }

    /// Read chunks per axis (x, y, z) of `level`.
    pub fn grid(&self, level: u32) -> [u64; 3] {
        let l = &self.levels[level as usize];
        let c = l.meta.read_chunks();
        [0, 1, 2].map(|j| self.axes.space[j].map_or(1, |a| u64::from(l.dims[j]).div_ceil(c[a])))
    }

    fn chunk_side(&self, level: u32) -> [u64; 3] {
        let l = &self.levels[level as usize];
        let c = l.meta.read_chunks();
        [0, 1, 2].map(|j| self.axes.space[j].map_or(1, |a| c[a]))
    }

    fn block(&self, level: u32, g: [u64; 3]) -> Result<Arc<Block>> {
        if let Some(b) = self.cache.lock().ok().and_then(|mut c| c.get(&(level, g))) {
            return Ok(b);
        }
        let l = &self.levels[level as usize];
        let b = Arc::new(chunks::block(
            self.store(),
            l,
            &self.axes,
            g,
            &self.indexes,
            self.map,
            self.precision,
        )?);
        if let Ok(mut c) = self.cache.lock() {
            c.put((level, g), b.clone());
        }
        Ok(b)
    }

    /// The file values of a box of `level` (no mapping, no cache): for tests and `info`.
    ///
    /// # Errors
    /// As [`BrickSource::read_region`].
    pub fn read_values(&self, level: u32, origin: [u64; 3], size: [u64; 3]) -> Result<Vec<f64>> {
        let l = self.level(level)?;
        let side = self.chunk_side(level);
        let mut out = vec![0.0; size.iter().product::<u64>() as usize];
        let lo = [0, 1, 2].map(|j| origin[j] / side[j]);
        let hi =
            [0, 1, 2].map(|j| (origin[j] + size[j] - 1).min(u64::from(l.dims[j]) - 1) / side[j]);
        for gz in lo[2]..=hi[2] {
            for gy in lo[1]..=hi[1] {
                for gx in lo[0]..=hi[0] {
                    let g = [gx, gy, gz];
                    let (d, v) = chunks::values(self.store(), l, &self.axes, g, &self.indexes)?;
                    for z in 0..d[2] {
                        for y in 0..d[1] {
                            for x in 0..d[0] {
                                let p = [x, y, z].map(|i| i as u64);
                                let w = [0, 1, 2].map(|j| g[j] * side[j] + p[j]);
                                if (0..3).all(|j| w[j] >= origin[j] && w[j] < origin[j] + size[j]) {
                                    let o = [0, 1, 2].map(|j| (w[j] - origin[j]) as usize);
                                    let i =
                                        o[0] + size[0] as usize * (o[1] + size[1] as usize * o[2]);
                                    out[i] = v[x + d[0] * (y + d[1] * z)];
                                }
                            }
                        }
                    }
                }
            }
        }
        Ok(out)
    }

    fn level(&self, level: u32) -> Result<&Level> {
        self.levels.get(level as usize).ok_or_else(|| {
            Error::volume(
                &self.name,
                format!("no level {level}: the file holds {}", self.levels.len()),
            )
        })
    }
}

impl BrickSource for ZarrSource {
    fn name(&self) -> &str {
        &self.name
    }

    fn spacing(&self) -> [f64; 3] {
        self.spacing
    }

    fn precision(&self) -> Precision {
        self.precision
    }

    fn levels(&self) -> &[[u32; 3]] {
        &self.dims
    }

    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn cache_bytes(&self) -> u64 {
        self.cache.lock().map_or(0, |c| c.budget as u64)
    }

    fn read_region(&self, region: &Region, out: &mut Voxels) -> Result<()> {
        let l = self.level(region.level)?;
        if region.count() == 0 {
            return Err(Error::volume(&self.name, "an empty region"));
        }
        let dims = l.dims;
        let side = self.chunk_side(region.level);
        // Per axis: each output coordinate's (chunk, offset in chunk) after clamping.
        let place = |j: usize| -> Vec<(u64, usize)> {
            (0..i64::from(region.size[j]))
                .map(|k| {
                    let v = (region.origin[j] + k).clamp(0, i64::from(dims[j]) - 1) as u64;
                    (v / side[j], (v % side[j]) as usize)
                })
                .collect()
        };
        let (px, py, pz) = (place(0), place(1), place(2));
        let span = |p: &[(u64, usize)]| (p[0].0, p[p.len() - 1].0);
        let (sx, sy, sz) = (span(&px), span(&py), span(&pz));
        let n = [sx.1 - sx.0 + 1, sy.1 - sy.0 + 1, sz.1 - sz.0 + 1];
        let keys: Vec<[u64; 3]> = (sz.0..=sz.1)
            .flat_map(|z| (sy.0..=sy.1).flat_map(move |y| (sx.0..=sx.1).map(move |x| [x, y, z])))
            .collect();
        // A reader on a thread of its own (a streaming worker) fetches the chunks in parallel.
        // Inside the thread pool (callers reading many bricks at once) they are fetched in
        // turn: a nested parallel fetch lets a waiting thread take another brick's read and
        // hold its chunks too, without bound, beside the chunk cache's share of the budget.
        let fetch = |g: &[u64; 3]| self.block(region.level, *g);
        let blocks: Vec<Arc<Block>> = if rayon::current_thread_index().is_some() {
            keys.iter().map(fetch).collect::<Result<_>>()?
        } else {
            keys.par_iter().map(fetch).collect::<Result<_>>()?
        };
        // Runs along x inside one chunk with consecutive offsets copy as slices; a clamped
        // edge repeats its voxel as runs of one.
        let mut runs: Vec<(u64, usize, usize)> = Vec::new();
        for &(cx, wx) in &px {
            match runs.last_mut() {
                Some((c, start, len)) if *c == cx && *start + *len == wx => *len += 1,
                _ => runs.push((cx, wx, 1)),
            }
        }
        let mut buf = self.precision.buffer(region.count());
        for &(cz, wz) in &pz {
            for &(cy, wy) in &py {
                let base = ((cz - sz.0) * n[1] + (cy - sy.0)) * n[0];
                for &(cx, wx, len) in &runs {
                    let b = &blocks[(base + cx - sx.0) as usize];
                    let i = wx + b.dims[0] * (wy + b.dims[1] * wz);
                    match (&mut buf, &b.voxels) {
                        (Voxels::U8(o), Voxels::U8(v)) => o.extend_from_slice(&v[i..i + len]),
                        (Voxels::U16(o), Voxels::U16(v)) => o.extend_from_slice(&v[i..i + len]),
                        (Voxels::U16(o), Voxels::U8(v)) => {
                            o.extend(v[i..i + len].iter().map(|&x| u16::from(x)));
                        }
                        (Voxels::U8(o), Voxels::U16(v)) => {
                            o.extend(v[i..i + len].iter().map(|&x| x as u8));
                        }
                    }
                }
            }
        }
        *out = buf;
        Ok(())
    }
}
