//! The level pyramid (SPEC §8): any [`BrickSource`] with every level down to the coarsest,
//! itself a [`BrickSource`].
//!
//! Levels the source holds are read through it; the levels past them are built here brick by
//! brick from the previous level (each output brick the [`halve`] of the up to 2 x 2 x 2 input
//! voxels it covers, so a built level equals `halve` of the whole level exactly), within the
//! host budget, and cached on disk: one file per level under `<cache dir>/pyramid/<key>/`, the
//! key a hash of the source's identity (a file's path, length and mtime; a field's kind and
//! size), so a second run reuses them. Each cached level carries a header (magic, level,
//! dims, precision, the identity's hash) and a hash of its voxels, checked when it is opened:
//! an entry that is truncated, corrupt or of another source is rebuilt, never trusted.
//! [`Pyramid::ranges`] gives per level and brick the stored min and max over the brick and a
//! one-voxel apron (as `glsl/minmax.comp` does for the unpaged volume), for empty-space
//! skipping. [`PyramidDesc`] is the summary `vkvol info` and the pager read; it is computed from
//! the source's dimensions alone, so size checks need nothing built. No Vulkan.

use std::collections::HashMap;
use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use rayon::prelude::*;

mod store;

use store::{HEADER, Header, cached, hash_bytes, hash_file};

use crate::error::{Error, Result};
use crate::volume::bricks::{BrickSource, COARSEST_SIDE, Precision, Region, halve, level_dims};
use crate::volume::cache::VolumeKey;
use crate::volume::formats;
use crate::volume::sources::Grid;
use crate::volume::{
    SourceInfo, SourceType, Volume, Voxels, checked_voxel_count, paged_voxel_count,
};

/// Where a level's voxels come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LevelOrigin {
    /// The source reads it itself (a file's level 0, a field's every level, a multiscale's own).
    Source,
    /// Built from the previous level by the mean rule and cached on disk.
    Built,
}

/// One level of a pyramid.
#[derive(Clone, Debug, PartialEq)]
pub struct LevelDesc {
    /// Voxel counts.
    pub dims: [u32; 3],
    /// Bytes the level's voxels take in the source's precision.
    pub bytes: u64,
    /// Where its voxels come from.
    pub origin: LevelOrigin,
}

/// A pyramid's summary: its levels, their sizes and origins (for `vkvol info`, the budgets
/// and the pager).
#[derive(Clone, Debug, PartialEq)]
pub struct PyramidDesc {
    /// The source's name.
    pub name: String,
    /// The voxels' precision, every level the same.
    pub precision: Precision,
    /// Level 0 first, to the first whose longest side is at most 32 voxels.
    pub levels: Vec<LevelDesc>,
}

impl PyramidDesc {
    /// The levels a pyramid over `source` has: the source's own, then SPEC §8's halvings of the
    /// last of them until the longest side is at most [`COARSEST_SIDE`]. Reads no voxel.
    pub fn of(source: &dyn BrickSource) -> PyramidDesc {
        PyramidDesc::from_levels(source.name(), source.precision(), source.levels())
    }

    /// The levels of a pyramid over a source named `name` of `precision` that holds `held`
    /// (level 0 first, at least one): those, then SPEC §8's halvings of the last of them.
    pub fn from_levels(name: &str, precision: Precision, held: &[[u32; 3]]) -> PyramidDesc {
        let level = |dims: [u32; 3], origin| LevelDesc {
            dims,
            bytes: dims.iter().map(|&n| u64::from(n)).product::<u64>() * precision.bytes() as u64,
            origin,
        };
        let mut levels: Vec<LevelDesc> = held
            .iter()
            .map(|&d| level(d, LevelOrigin::Source))
            .collect();
        while let Some(last) = levels.last().map(|l| l.dims)
            && last.iter().max().copied().unwrap_or(0) > COARSEST_SIDE
        {
            levels.push(level(last.map(|n| n.div_ceil(2)), LevelOrigin::Built));
        }
        if levels.is_empty() {
            levels.push(level([1; 3], LevelOrigin::Source));
        }
        PyramidDesc {
            name: name.to_string(),
            precision,
            levels,
        }
    }

    /// The pyramid of the volume `key` names, from its header alone (a file's
    /// [`formats::data_layout`], a field's size): no voxel is generated, read or scanned, so
    /// this is what every size check starts from.
    ///
    /// # Errors
    /// As [`formats::data_layout`]; [`Error::Volume`] for a field of zero size or more voxels
    /// than 64 bits count.
    pub fn of_key(key: &VolumeKey) -> Result<PyramidDesc> {
        match key {
            VolumeKey::Synthetic { kind, n, .. } => {
                let name = format!("synthetic {}", kind.name());
                paged_voxel_count(&name, *n)?;
                Ok(PyramidDesc::from_levels(
                    &name,
                    Precision::U16,
                    &level_dims(*n),
                ))
            }
            VolumeKey::File { path, options } if crate::volume::sources::is_zarr(path) => {
                // Metadata only: an OME-Zarr image holds its own levels.
                let pick = crate::volume::sources::zarr_pick(options);
                let source = crate::volume::zarr::open(&path.to_string_lossy(), &pick)?;
                Ok(PyramidDesc::of(&source))
            }
            VolumeKey::File { path, options } => {
                let layout = formats::data_layout(path, options)?;
                let name = layout.data_path.display().to_string();
                paged_voxel_count(&name, layout.dims)?;
                let precision = if layout.source_type == SourceType::U8 {
                    Precision::U8
                } else {
                    Precision::U16
                };
                Ok(PyramidDesc::from_levels(&name, precision, &[layout.dims]))
            }
        }
    }

    /// The coarsest level (the one always resident).
    pub fn coarsest(&self) -> &LevelDesc {
        // `of` always gives at least the source's level 0.
        &self.levels[self.levels.len() - 1]
    }

    /// Bytes of the levels that must be built (and cached).
    pub fn built_bytes(&self) -> u64 {
        self.levels
            .iter()
            .filter(|l| l.origin == LevelOrigin::Built)
            .map(|l| l.bytes)
            .sum()
    }
}

/// The user's cache folder for vkvol: `$XDG_CACHE_HOME/vkvol`, else `~/.cache/vkvol`; `None`
/// when neither variable is set.
pub fn default_cache_dir() -> Option<PathBuf> {
    let from = |v: &str| {
        std::env::var_os(v)
            .filter(|s| !s.is_empty())
            .map(PathBuf::from)
    };
    from("XDG_CACHE_HOME")
        .map(|d| d.join("vkvol"))
        .or_else(|| from("HOME").map(|h| h.join(".cache").join("vkvol")))
}

/// How a pyramid builds and caches its levels.
#[derive(Clone, Debug)]
pub struct PyramidOptions {
    /// The cache folder (`--cache-dir`; [`default_cache_dir`] by default).
    pub cache_dir: PathBuf,
    /// The host memory the build may hold at once, in bytes.
    pub host_budget: u64,
}

/// Per brick, the stored `[min, max]` (see [`Pyramid::ranges`]).
pub type Ranges = Arc<Vec<[u16; 2]>>;

/// A level built and cached on disk.
struct BuiltLevel {
    file: File,
    name: String,
}

/// A [`BrickSource`] with every SPEC §8 level (see the module's documentation).
pub struct Pyramid {
    source: Arc<dyn BrickSource>,
    desc: PyramidDesc,
    dims: Vec<[u32; 3]>,
    /// Levels `held..`, in order.
    built: Vec<BuiltLevel>,
    held: usize,
    notes: Vec<String>,
    ranges: Mutex<HashMap<(u32, u32), Ranges>>,
}

impl Pyramid {
    /// The pyramid over `source`, whose voxels `identity` names (see
    /// [`crate::volume::sources::Opened`]). Levels past the source's are taken from the cache
    /// when a valid entry exists, else built, calling `progress(done, total, what)` per batch
    /// of bricks. Nothing touches the cache folder when the source holds every level.
    ///
    /// # Errors
    /// [`Error::Volume`] naming the source when the host budget cannot hold the coarsest level
    /// or one build brick, when the cache folder cannot be written (give `--cache-dir`), or
    /// when a read of the source fails.
    pub fn open(
        source: Arc<dyn BrickSource>,
        identity: &str,
        options: &PyramidOptions,
        progress: &mut dyn FnMut(usize, usize, &str),
    ) -> Result<Pyramid> {
        let desc = PyramidDesc::of(source.as_ref());
        let coarsest = desc.coarsest().bytes;
        if coarsest > options.host_budget {
            return Err(Error::volume(
                source.name(),
                format!(
                    "the host budget ({} bytes) is smaller than the coarsest level ({coarsest} \
                     bytes): raise --host-budget",
                    options.host_budget
                ),
            ));
        }
        let held = source.levels().len();
        let mut pyramid = Pyramid {
            dims: desc.levels.iter().map(|l| l.dims).collect(),
            desc,
            source,
            built: Vec::new(),
            held,
            notes: Vec::new(),
            ranges: Mutex::new(HashMap::new()),
        };
        if pyramid.dims.len() == held {
            return Ok(pyramid);
        }
        // The source's chunk cache holds its share of the budget while the levels build.
        let build_budget = options
            .host_budget
            .saturating_sub(pyramid.source.cache_bytes());
        let side = brick_side(build_budget, pyramid.desc.precision).ok_or_else(|| {
            Error::volume(
                pyramid.source.name(),
                format!(
                    "the host budget ({} bytes) cannot hold one brick of the level build \
                     beside the source's chunk cache: raise --host-budget",
                    options.host_budget
                ),
            )
        })?;
        let key = hash_bytes(0, identity.as_bytes());
        let dir = options
            .cache_dir
            .join("pyramid")
            .join(format!("{key:016x}"));
        let unwritable = |e: std::io::Error| {
            Error::volume(
                pyramid.source.name(),
                format!(
                    "cannot write the level cache in {}: {}; give --cache-dir a writable folder",
                    dir.display(),
                    crate::error::io_reason(&e)
                ),
            )
        };
        std::fs::create_dir_all(&dir).map_err(unwritable)?;
        std::fs::write(dir.join("source.txt"), format!("{identity}\n")).map_err(unwritable)?;
        // Per level, the output box: whole rows of `side` x `side` where the budget holds them
        // (few, long reads and writes), else `side`³.
        let boxes: Vec<[u32; 3]> = (held..pyramid.dims.len())
            .map(|l| build_box(pyramid.dims[l], side, build_budget, pyramid.desc.precision))
            .collect();
        let bricks: Vec<usize> = (held..pyramid.dims.len())
            .map(|l| {
                boxes_of(pyramid.dims[l], boxes[l - held])
                    .iter()
                    .product::<u32>() as usize
            })
            .collect();
        let total: usize = bricks.iter().sum();
        let mut done = 0;
        for l in held..pyramid.dims.len() {
            let path = dir.join(format!("level-{l}.vkl"));
            let header = Header {
                level: l as u32,
                dims: pyramid.dims[l],
                precision: pyramid.desc.precision,
                key,
                hash: 0,
            };
            let name = format!(
                "{} (level {l}, cached in {})",
                pyramid.source.name(),
                path.display()
            );
            match cached(&path, &header) {
                Ok(file) => {
                    pyramid.built.push(BuiltLevel { file, name });
                    done += bricks[l - held];
                    continue;
                }
                Err(Some(why)) => pyramid.notes.push(format!(
                    "level {l}: cache entry {} {why}: rebuilt",
                    path.display()
                )),
                Err(None) => {}
            }
            let file = pyramid
                .build(&path, header, boxes[l - held], &mut |k| {
                    progress(
                        done + k,
                        total,
                        &format!("building level {l} of {}", pyramid.dims.len() - 1),
                    )
                })
                .map_err(|e| match e {
                    Error::Io { error, .. } => unwritable(error),
                    other => other,
                })?;
            done += bricks[l - held];
            pyramid.built.push(BuiltLevel { file, name });
        }
        progress(total, total, "levels ready");
        Ok(pyramid)
    }

    /// The pyramid's summary.
    pub fn desc(&self) -> &PyramidDesc {
        &self.desc
    }

    /// What opening found worth saying: cache entries that were rebuilt and why.
    pub fn notes(&self) -> &[String] {
        &self.notes
    }

    /// Builds level `header.level` from the one before into `path` (through a temporary file
    /// renamed at the end), `side` (x, y, z) output voxels per box, boxes in parallel one
    /// z-layer at a time; `progress(k)` after each layer with the boxes done so far. A box as
    /// wide as the level writes each of its planes in one call.
    fn build(
        &self,
        path: &Path,
        mut header: Header,
        side: [u32; 3],
        progress: &mut dyn FnMut(usize),
    ) -> Result<File> {
        let l = header.level as usize;
        let (from, dims) = (self.dims[l - 1], self.dims[l]);
        let bpv = self.desc.precision.bytes() as u64;
        let bytes = dims.iter().map(|&n| u64::from(n)).product::<u64>() * bpv;
        // Unique per process and build: two opens of one entry at once each write their own
        // file, and the renames (atomic) leave one whole level.
        static BUILDS: AtomicU64 = AtomicU64::new(0);
        let n = BUILDS.fetch_add(1, Ordering::Relaxed);
        let tmp = path.with_extension(format!("tmp-{}-{n}", std::process::id()));
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(&tmp)
            .map_err(|e| Error::io(&tmp, e))?;
        file.set_len(HEADER + bytes)
            .map_err(|e| Error::io(&tmp, e))?;
        let g = boxes_of(dims, side);
        let mut done = 0;
        for bz in 0..g[2] {
            let layer: Vec<[u32; 3]> = (0..g[1])
                .flat_map(|by| (0..g[0]).map(move |bx| [bx, by, bz]))
                .collect();
            layer.par_iter().try_for_each(|&b| -> Result<()> {
                // Output voxels [o, o + size) read input voxels [2 o, 2 (o + size)) that exist.
                let o = [0, 1, 2].map(|a| b[a] * side[a]);
                let size = [0, 1, 2].map(|a| side[a].min(dims[a] - o[a]));
                let in_size = [0, 1, 2].map(|a| (2 * size[a]).min(from[a] - 2 * o[a]));
                let region = Region {
                    level: header.level - 1,
                    origin: o.map(|v| 2 * i64::from(v)),
                    size: in_size,
                };
                let mut input = Voxels::U8(Vec::new());
                self.read_region(&region, &mut input)?;
                let (out_size, out) = halve(in_size, &input);
                debug_assert_eq!(out_size, size);
                let bytes = out.to_le_bytes();
                // Rows, or whole planes where the box spans the level's rows (consecutive in
                // the file).
                let rows = if size[0] == dims[0] { size[1] } else { 1 };
                let run = (u64::from(size[0] * rows) * bpv) as usize;
                for (i, chunk) in bytes.chunks_exact(run).enumerate() {
                    let i = i as u64 * u64::from(rows);
                    let (y, z) = (i % u64::from(size[1]), i / u64::from(size[1]));
                    let at = ((u64::from(o[2]) + z) * u64::from(dims[1]) + u64::from(o[1]) + y)
                        * u64::from(dims[0])
                        + u64::from(o[0]);
                    file.write_all_at(chunk, HEADER + at * bpv)
                        .map_err(|e| Error::io(&tmp, e))?;
                }
                Ok(())
            })?;
            done += layer.len();
            progress(done);
        }
        header.hash = hash_file(&file, bytes).map_err(|e| Error::io(&tmp, e))?;
        file.write_all_at(&header.to_bytes(), 0)
            .and_then(|()| file.sync_all())
            .map_err(|e| Error::io(&tmp, e))?;
        drop(file);
        std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))?;
        File::open(path).map_err(|e| Error::io(path, e))
    }

    /// Per brick of `side`³ voxels of `level` (x fastest over `ceil(n / side)` bricks a side),
    /// the stored min and max over the brick and a one-voxel apron on every side, clamped to
    /// the level: every trilinear sample whose position lies in the brick reads only voxels
    /// the range covers. Computed once per level and side, then shared.
    ///
    /// # Errors
    /// [`Error::Volume`] for a level past the last, a zero side, or a failed read.
    pub fn ranges(&self, level: u32, side: u32) -> Result<Ranges> {
        if let Some(r) = self.lock_ranges().get(&(level, side)) {
            return Ok(r.clone());
        }
        let dims = self.level_for_bricks(level, side)?;
        let g = boxes_of(dims, [side; 3]);
        let bricks: Vec<[u32; 3]> = (0..g[2])
            .flat_map(|z| (0..g[1]).flat_map(move |y| (0..g[0]).map(move |x| [x, y, z])))
            .collect();
        let ranges = bricks
            .par_iter()
            .map(|&b| self.brick_range(level, side, b))
            .collect::<Result<Vec<_>>>()?;
        let ranges = Arc::new(ranges);
        self.lock_ranges().insert((level, side), ranges.clone());
        Ok(ranges)
    }

    /// The dimensions of `level`, for bricks of `side`: an error for a level past the last or a
    /// zero side.
    fn level_for_bricks(&self, level: u32, side: u32) -> Result<[u32; 3]> {
        self.dims
            .get(level as usize)
            .copied()
            .filter(|_| side > 0)
            .ok_or_else(|| {
                Error::volume(
                    self.name(),
                    format!("no level {level} or brick side {side}"),
                )
            })
    }

    /// One brick's entry of [`Pyramid::ranges`]: the stored `[min, max]` of brick `brick` (in
    /// bricks of `side`³) of `level` and its one-voxel apron, read now and not kept (for a
    /// pager that learns ranges brick by brick on levels too large to scan whole).
    ///
    /// # Errors
    /// [`Error::Volume`] for a level past the last, a zero side, a brick past the level, or a
    /// failed read.
    pub fn brick_range(&self, level: u32, side: u32, brick: [u32; 3]) -> Result<[u16; 2]> {
        let dims = self.level_for_bricks(level, side)?;
        if (0..3).any(|a| u64::from(brick[a]) * u64::from(side) >= u64::from(dims[a])) {
            return Err(Error::volume(
                self.name(),
                format!("brick {brick:?} of side {side} is past level {level}"),
            ));
        }
        let first = brick.map(|v| (i64::from(v) * i64::from(side) - 1).max(0));
        let last = [0, 1, 2]
            .map(|a| ((i64::from(brick[a]) + 1) * i64::from(side) + 1).min(i64::from(dims[a]) - 1));
        let region = Region {
            level,
            origin: first,
            size: [0, 1, 2].map(|a| (last[a] - first[a] + 1) as u32),
        };
        let mut v = Voxels::U8(Vec::new());
        self.read_region(&region, &mut v)?;
        Ok(match &v {
            Voxels::U8(d) => minmax(d.iter().map(|&x| u16::from(x))),
            Voxels::U16(d) => minmax(d.iter().copied()),
        })
    }

    fn lock_ranges(&self) -> std::sync::MutexGuard<'_, HashMap<(u32, u32), Ranges>> {
        // A panic elsewhere leaves only finished entries behind: the map stays usable.
        self.ranges.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Level `level` read whole as a [`Volume`] (its spacing level 0's doubled per level), for
    /// the reference renderer and tests: only for levels that fit the unpaged limit.
    ///
    /// # Errors
    /// [`Error::Volume`] for a level past the last, one over [`crate::volume::MAX_VOXELS`], or a
    /// failed read.
    pub fn level_volume(&self, level: u32) -> Result<Volume> {
        let dims = *self
            .dims
            .get(level as usize)
            .ok_or_else(|| Error::volume(self.name(), format!("no level {level}")))?;
        checked_voxel_count(self.name(), dims)?;
        let mut voxels = Voxels::U8(Vec::new());
        let region = Region {
            level,
            origin: [0; 3],
            size: dims,
        };
        self.read_region(&region, &mut voxels)?;
        let k = f64::from(1u32 << level.min(31));
        let spacing = self.spacing().map(|s| s * k);
        Volume::new(self.name(), dims, spacing, voxels, self.info().clone())
    }
}

/// The min and max of `values` (`[u16::MAX, 0]` for none).
fn minmax(values: impl Iterator<Item = u16>) -> [u16; 2] {
    values.fold([u16::MAX, 0], |[lo, hi], v| [lo.min(v), hi.max(v)])
}

/// Boxes per axis of a `dims` level in boxes of `side` (x, y, z).
fn boxes_of(dims: [u32; 3], side: [u32; 3]) -> [u32; 3] {
    [0, 1, 2].map(|a| dims[a].div_ceil(side[a]))
}

/// The output box of a level build of a `dims` level at brick side `side` (from
/// [`brick_side`]) under `host_budget`: the level's whole rows by `side` x `side` when that
/// working set, on every worker thread, fits a quarter of the budget as [`brick_side`]'s does;
/// else `side`³.
fn build_box(dims: [u32; 3], side: u32, host_budget: u64, precision: Precision) -> [u32; 3] {
    let threads = rayon::current_num_threads() as u64;
    let out = u64::from(dims[0].max(side)) * u64::from(side).pow(2) * precision.bytes() as u64;
    if threads * (8 * out * 2 + out * 3) <= host_budget / 4 {
        [dims[0].max(1), side, side]
    } else {
        [side; 3]
    }
}

/// The output brick side of a level build under `host_budget`: the largest power of two from
/// 64 down to 8 whose working set (the 8x input, its copy in `halve`, the output and its
/// bytes) on every worker thread fits a quarter of the budget; `None` when even 8 does not.
fn brick_side(host_budget: u64, precision: Precision) -> Option<u32> {
    let threads = rayon::current_num_threads() as u64;
    let bpv = precision.bytes() as u64;
    [64u32, 32, 16, 8].into_iter().find(|&s| {
        let out = u64::from(s).pow(3) * bpv;
        threads * (8 * out * 2 + out * 3) <= host_budget / 4
    })
}

impl BrickSource for Pyramid {
    fn name(&self) -> &str {
        self.source.name()
    }

    fn spacing(&self) -> [f64; 3] {
        self.source.spacing()
    }

    fn precision(&self) -> Precision {
        self.desc.precision
    }

    fn levels(&self) -> &[[u32; 3]] {
        &self.dims
    }

    fn info(&self) -> &SourceInfo {
        self.source.info()
    }

    fn cache_bytes(&self) -> u64 {
        self.source.cache_bytes()
    }

    fn read_region(&self, region: &Region, out: &mut Voxels) -> Result<()> {
        let l = region.level as usize;
        if l < self.held {
            return self.source.read_region(region, out);
        }
        let Some(built) = self.built.get(l - self.held).filter(|_| region.count() > 0) else {
            return Err(Error::volume(
                self.name(),
                format!("no level {l} (or an empty region) in this pyramid"),
            ));
        };
        let grid = Grid {
            file: &built.file,
            name: &built.name,
            offset: HEADER,
            dims: self.dims[l],
            sample: self.desc.precision.bytes(),
        };
        match self.desc.precision {
            Precision::U8 => grid.read(region, Precision::U8, |c| u16::from(c[0]), out),
            Precision::U16 => grid.read(
                region,
                Precision::U16,
                |c| u16::from_le_bytes([c[0], c[1]]),
                out,
            ),
        }
    }
}
