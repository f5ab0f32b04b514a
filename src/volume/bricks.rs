//! Brick sources: where a paged volume's voxels come from, one box at a time (SPEC §8).
//!
//! A [`BrickSource`] knows a volume's levels (their dimensions, level 0 first) and reads any box
//! of voxels of any level it holds, clamped to the level's edge as the sampler clamps, in the
//! data's own precision. It never holds a whole level it was not given whole: a file source
//! reads by positioned reads, a synthetic source evaluates the field at the box's voxel
//! centres, an OME-Zarr source decodes the chunks the box touches. The pyramid above it builds
//! the coarse levels a source lacks; the GPU pager above that copies boxes into its pool. This
//! module knows bricks and levels, not Vulkan, and not the scene file.

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::volume::{SourceInfo, Volume, Voxels};

/// Levels stop at the first one whose longest side is at most this many voxels (SPEC §8).
pub const COARSEST_SIDE: u32 = 32;

/// The precision a source's voxels have, and so the pool's texture format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Precision {
    /// 8-bit, R8_UNORM: density = v / 255.
    U8,
    /// 16-bit, R16_UNORM: density = v / 65535.
    U16,
}

impl Precision {
    /// Bytes per voxel (1 or 2).
    pub fn bytes(self) -> usize {
        match self {
            Precision::U8 => 1,
            Precision::U16 => 2,
        }
    }

    /// The precision `voxels` are held in.
    pub fn of(voxels: &Voxels) -> Precision {
        match voxels {
            Voxels::U8(_) => Precision::U8,
            Voxels::U16(_) => Precision::U16,
        }
    }

    /// An empty buffer of this precision with room for `count` voxels.
    pub fn buffer(self, count: usize) -> Voxels {
        match self {
            Precision::U8 => Voxels::U8(Vec::with_capacity(count)),
            Precision::U16 => Voxels::U16(Vec::with_capacity(count)),
        }
    }
}

/// SPEC §8's level dimensions from level 0's: `n_{l+1} = ceil(n_l / 2)` per axis, stopping at
/// the first level whose longest side is at most [`COARSEST_SIDE`] (level 0 alone when it
/// already is).
pub fn level_dims(dims: [u32; 3]) -> Vec<[u32; 3]> {
    let mut levels = vec![dims];
    while levels
        .last()
        .is_some_and(|d| d.iter().max().copied().unwrap_or(0) > COARSEST_SIDE)
    {
        let last = levels[levels.len() - 1];
        levels.push(last.map(|n| n.div_ceil(2)));
    }
    levels
}

/// A box of voxels in one level: `origin` may lie outside the level (reads clamp to its edge, as
/// the sampler does), `size` is the box's voxel count per axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Region {
    /// The level, 0 the finest.
    pub level: u32,
    /// The box's first voxel, in the level's voxel coordinates (negative or past the end:
    /// clamped per voxel to the edge).
    pub origin: [i64; 3],
    /// Voxels per axis, each > 0.
    pub size: [u32; 3],
}

impl Region {
    /// Voxels in the box.
    pub fn count(&self) -> usize {
        self.size.iter().map(|&s| s as usize).product()
    }
}

/// Where a paged volume's voxels come from (SPEC §8). Implementations are cheap to share
/// between the render thread and loader threads (`Send + Sync`, reads take `&self`).
pub trait BrickSource: Send + Sync {
    /// The name errors and `vkvol info` use (a path, a URL, `synthetic marschner_lobb`).
    fn name(&self) -> &str;

    /// Level 0's physical voxel spacing.
    fn spacing(&self) -> [f64; 3];

    /// The voxels' precision (every level has the same).
    fn precision(&self) -> Precision;

    /// The dimensions of the levels this source reads itself, level 0 first (at least one).
    /// A file holds one; a synthetic field or an OME-Zarr pyramid holds more. Levels past these
    /// (to SPEC §8's coarsest) are built by the pyramid from the last one held.
    fn levels(&self) -> &[[u32; 3]];

    /// Facts about the origin, as a loaded [`Volume`] carries them.
    fn info(&self) -> &SourceInfo;

    /// Reads `region` (of a level this source holds) into `out`, x fastest, replacing what `out`
    /// held; `out` takes the source's precision. Voxels outside the level read the nearest edge
    /// voxel.
    ///
    /// # Errors
    /// [`Error::Volume`] naming the source when the level is not one it holds, the region is
    /// empty, or the read fails (a file truncated while open, a server that stops answering).
    fn read_region(&self, region: &Region, out: &mut Voxels) -> Result<()>;

    /// The most host bytes the source's own cache (decoded chunks kept between reads) holds: a
    /// share of the host budget it was opened under, which the bricks in flight and the level
    /// builds leave to it. 0 for a source that keeps nothing between reads.
    fn cache_bytes(&self) -> u64 {
        0
    }
}

/// A volume already in memory, as every unpaged render has it: one level, reads copied out of
/// it.
pub struct MemorySource {
    volume: Arc<Volume>,
    levels: [[u32; 3]; 1],
    name: String,
}

impl MemorySource {
    /// A source over `volume`; `name` is what errors call it.
    pub fn new(name: impl Into<String>, volume: Arc<Volume>) -> Self {
        MemorySource {
            levels: [volume.dims],
            volume,
            name: name.into(),
        }
    }
}

impl BrickSource for MemorySource {
    fn name(&self) -> &str {
        &self.name
    }

    fn spacing(&self) -> [f64; 3] {
        self.volume.spacing
    }

    fn precision(&self) -> Precision {
        Precision::of(&self.volume.voxels)
    }

    fn levels(&self) -> &[[u32; 3]] {
        &self.levels
    }

    fn info(&self) -> &SourceInfo {
        &self.volume.info
    }

    fn read_region(&self, region: &Region, out: &mut Voxels) -> Result<()> {
        if region.level != 0 || region.count() == 0 {
            return Err(Error::volume(
                &self.name,
                format!(
                    "region {:?} at level {} is not one this in-memory volume holds",
                    region.size, region.level
                ),
            ));
        }
        let dims = self.volume.dims;
        copy_clamped(
            dims,
            region,
            out,
            |i| match &self.volume.voxels {
                Voxels::U8(v) => u16::from(v[i]),
                Voxels::U16(v) => v[i],
            },
            self.precision(),
        );
        Ok(())
    }
}

/// Fills `out` with `region` of a level of `dims` voxels whose voxel at linear index `i` is
/// `voxel(i)` (a u8 level returns its byte widened), clamping each coordinate to the edge.
pub fn copy_clamped(
    dims: [u32; 3],
    region: &Region,
    out: &mut Voxels,
    voxel: impl Fn(usize) -> u16,
    precision: Precision,
) {
    let clamp = |v: i64, n: u32| v.clamp(0, i64::from(n) - 1) as usize;
    let [sx, sy, sz] = region.size;
    let [nx, ny, _] = dims.map(|n| n as usize);
    let mut buf = precision.buffer(region.count());
    for z in 0..i64::from(sz) {
        let vz = clamp(region.origin[2] + z, dims[2]);
        for y in 0..i64::from(sy) {
            let vy = clamp(region.origin[1] + y, dims[1]);
            let row = nx * (vy + ny * vz);
            for x in 0..i64::from(sx) {
                let i = row + clamp(region.origin[0] + x, dims[0]);
                let v = voxel(i);
                match &mut buf {
                    Voxels::U8(b) => b.push(v as u8),
                    Voxels::U16(b) => b.push(v),
                }
            }
        }
    }
    *out = buf;
}

/// The mean of the up to 2 x 2 x 2 voxels `2i, 2i + 1` of a level of `dims` that exist (SPEC
/// §8), rounded to the nearest stored value (halves up): the next level, `ceil(n / 2)` a side.
pub fn halve(dims: [u32; 3], voxels: &Voxels) -> ([u32; 3], Voxels) {
    let next = dims.map(|n| n.div_ceil(2));
    let [nx, ny, nz] = dims.map(|n| n as usize);
    let value = |i: usize| match voxels {
        Voxels::U8(v) => u32::from(v[i]),
        Voxels::U16(v) => u32::from(v[i]),
    };
    let mut out = Precision::of(voxels).buffer(next.iter().map(|&n| n as usize).product());
    for z in 0..next[2] as usize {
        for y in 0..next[1] as usize {
            for x in 0..next[0] as usize {
                let (mut sum, mut count) = (0u32, 0u32);
                for vz in (2 * z)..(2 * z + 2).min(nz) {
                    for vy in (2 * y)..(2 * y + 2).min(ny) {
                        for vx in (2 * x)..(2 * x + 2).min(nx) {
                            sum += value(vx + nx * (vy + ny * vz));
                            count += 1;
                        }
                    }
                }
                let mean = (sum + count / 2) / count;
                match &mut out {
                    Voxels::U8(b) => b.push(mean as u8),
                    Voxels::U16(b) => b.push(mean as u16),
                }
            }
        }
    }
    (next, out)
}

/// Every SPEC §8 level of a volume held in memory, built whole by [`halve`]: for volumes that
/// fit the host (tests, the reference's level images, small files paged on request). Large
/// sources build their levels brick by brick instead (the pyramid).
pub struct MemoryPyramid {
    levels: Vec<Arc<Volume>>,
    dims: Vec<[u32; 3]>,
    name: String,
}

impl MemoryPyramid {
    /// All levels of `volume` (level 0 is `volume` itself).
    pub fn new(name: impl Into<String>, volume: Arc<Volume>) -> Self {
        let mut levels = vec![volume];
        for _ in 1..level_dims(levels[0].dims).len() {
            let last = &levels[levels.len() - 1];
            let (dims, voxels) = halve(last.dims, &last.voxels);
            let spacing = last.spacing.map(|s| s * 2.0);
            levels.push(Arc::new(Volume {
                dims,
                spacing,
                voxels,
                info: last.info.clone(),
                patient: None,
                display: None,
            }));
        }
        let dims = levels.iter().map(|v| v.dims).collect();
        MemoryPyramid {
            levels,
            dims,
            name: name.into(),
        }
    }

    /// Level `l` as a volume (its spacing doubled per level, so its extent stays level 0's up
    /// to the rounding of odd sides; renderers place every level in the same box U).
    pub fn level(&self, l: usize) -> Option<&Arc<Volume>> {
        self.levels.get(l)
    }
}

impl BrickSource for MemoryPyramid {
    fn name(&self) -> &str {
        &self.name
    }

    fn spacing(&self) -> [f64; 3] {
        self.levels[0].spacing
    }

    fn precision(&self) -> Precision {
        Precision::of(&self.levels[0].voxels)
    }

    fn levels(&self) -> &[[u32; 3]] {
        &self.dims
    }

    fn info(&self) -> &SourceInfo {
        &self.levels[0].info
    }

    fn read_region(&self, region: &Region, out: &mut Voxels) -> Result<()> {
        let Some(level) = self
            .levels
            .get(region.level as usize)
            .filter(|_| region.count() > 0)
        else {
            return Err(Error::volume(
                &self.name,
                format!(
                    "no level {} (or an empty region) in this pyramid",
                    region.level
                ),
            ));
        };
        copy_clamped(
            level.dims,
            region,
            out,
            |i| match &level.voxels {
                Voxels::U8(v) => u16::from(v[i]),
                Voxels::U16(v) => v[i],
            },
            self.precision(),
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::SourceType;

    #[test]
    fn levels_halve_up_to_the_coarsest() {
        assert_eq!(level_dims([32, 8, 1]), vec![[32, 8, 1]]);
        assert_eq!(level_dims([33, 8, 1]), vec![[33, 8, 1], [17, 4, 1]]);
        let l = level_dims([4096, 4096, 100]);
        assert_eq!(l.len(), 8);
        assert_eq!(l[1], [2048, 2048, 50]);
        assert_eq!(l[7], [32, 32, 1]);
    }

    #[test]
    fn memory_source_reads_clamped_boxes() {
        let dims = [3, 2, 2];
        let voxels = Voxels::U8((0..12).collect());
        let info = SourceInfo {
            format: "test".into(),
            source_type: SourceType::U8,
            value_range: (0.0, 11.0),
            credits: vec![],
        };
        let volume = Volume::new("t", dims, [1.0; 3], voxels, info).unwrap();
        let source = MemorySource::new("t", Arc::new(volume));
        let mut out = Voxels::U8(vec![]);
        let region = Region {
            level: 0,
            origin: [-1, 1, 1],
            size: [5, 1, 1],
        };
        source.read_region(&region, &mut out).unwrap();
        // Row y = 1, z = 1 is 9, 10, 11; x = -1 and x = 3 clamp to its ends.
        assert_eq!(out, Voxels::U8(vec![9, 9, 10, 11, 11]));
        let bad = Region { level: 1, ..region };
        assert!(source.read_region(&bad, &mut out).is_err());
    }

    #[test]
    fn halving_takes_the_mean_of_the_voxels_that_exist() {
        // 3 x 1 x 1: (0, 10) -> 5, and the odd last voxel 7 alone -> 7.
        let (dims, out) = halve([3, 1, 1], &Voxels::U16(vec![0, 10, 7]));
        assert_eq!(dims, [2, 1, 1]);
        assert_eq!(out, Voxels::U16(vec![5, 7]));
        // 2 x 2 x 2 of u8: (1 + 2 + ... + 8) / 8 = 4.5 rounds up to 5.
        let (dims, out) = halve([2, 2, 2], &Voxels::U8((1..=8).collect()));
        assert_eq!(dims, [1, 1, 1]);
        assert_eq!(out, Voxels::U8(vec![5]));
    }
}
