//! Loading bricks into the pool (`paged.rs`): requested bricks read through the source on
//! worker threads, judged empty or not by their range, copied into slots in one submission.

use std::collections::HashMap;
use std::sync::Arc;

use super::VolumeLayout;
use super::paged::{PagedVolume, pool_slot_bytes};
use super::pool::{self, PAGE_EMPTY, PageLayout};
use super::upload::write_slice_pairs;
use crate::error::{Error, Result};
use crate::vk::{
    Buffer, BufferDesc, Cmd, CommandPool, Device, Image, MemoryLocation, access, raw as vk,
};
use crate::volume::Voxels;
use crate::volume::bricks::{BrickSource, Precision};

impl PagedVolume {
    /// Reads `bricks` (page-table indices, not resident) from the source on worker threads,
    /// notes their ranges, and copies those not empty into slots (pinned with `pin`), evicting
    /// the least recently used but never a brick of `keep`; bricks past what the pool can take
    /// now are left for later. Returns how many were placed or found empty.
    pub(super) fn load(
        &mut self,
        device: &Arc<Device>,
        commands: &mut CommandPool,
        bricks: &[u32],
        pin: bool,
        keep: &std::collections::HashSet<u32>,
    ) -> Result<usize> {
        // Bricks whose range is known and empty need no read; the rest are read at once, at
        // most what the pool can place.
        let room = self.slots.slots() as usize - self.slots.pinned();
        let to_read: Vec<u32> = bricks
            .iter()
            .copied()
            .filter(|&b| !self.ranges.contains_key(&b) || !self.is_empty(b))
            .take(room)
            .collect();
        // In batches that the host budget holds (read, then staged: `load_batch`), so a GPU
        // budget larger than the host's never brings a pool's worth of bricks into host memory.
        let mut changed = 0;
        for batch in to_read.chunks(self.load_batch.max(1)) {
            let started = std::time::Instant::now();
            let read = read_bricks(self.source.as_ref(), &self.pages, batch)?;
            self.stats.load_seconds += started.elapsed().as_secs_f64();
            changed += self.place_read(device, commands, read, pin, keep)?;
        }
        Ok(changed)
    }

    /// Takes bricks read already (per brick its index, voxels and range, as [`read_brick`]
    /// gives them): notes their ranges and copies those not empty into slots (pinned with
    /// `pin`), evicting the least recently used but never a brick of `keep`. Returns how many
    /// were placed or found empty.
    pub(super) fn place_read(
        &mut self,
        device: &Arc<Device>,
        commands: &mut CommandPool,
        read: Vec<(u32, Voxels, [f32; 2])>,
        pin: bool,
        keep: &std::collections::HashSet<u32>,
    ) -> Result<usize> {
        let mut wanted = Vec::new();
        let mut data = HashMap::new();
        let mut changed = Vec::new();
        for (index, voxels, range) in read {
            self.ranges.insert(index, range);
            self.stats.bricks_loaded += 1;
            if self.is_empty(index) {
                self.stats.bricks_empty += 1;
                self.entries[index as usize] = PAGE_EMPTY;
                changed.push(index);
            } else {
                self.cells
                    .insert(index, cell_ranges(&voxels, self.source.precision()));
                wanted.push(index);
                data.insert(index, voxels);
            }
        }
        let placed = self.slots.place(&wanted, self.pass, pin, keep);
        let bpp = self.source.precision().bytes() as u64;
        let per_slot = pool_slot_bytes(self.source.precision(), self.layout);
        let pairs = self.layout == VolumeLayout::PagedPairs;
        let slice = (pool::SLOT * pool::SLOT) as usize;
        let mut staging = Buffer::new(
            device,
            &BufferDesc {
                name: "brick staging",
                size: per_slot * placed.len().max(1) as u64,
                usage: vk::BufferUsageFlags::TRANSFER_SRC,
                location: MemoryLocation::CpuToGpu,
            },
        )?;
        let mut boxes = Vec::with_capacity(placed.len());
        {
            let mapped = staging.mapped_mut().ok_or_else(|| Error::Allocation {
                what: "brick staging".into(),
                reason: "not host visible".into(),
            })?;
            for (n, p) in placed.iter().enumerate() {
                let at = n * per_slot as usize;
                let to = &mut mapped[at..at + per_slot as usize];
                match (&data[&p.brick], pairs) {
                    (Voxels::U8(v), false) => to.copy_from_slice(v),
                    (Voxels::U16(v), false) => to.copy_from_slice(bytemuck::cast_slice(v)),
                    (Voxels::U8(v), true) => write_slice_pairs(v, slice, to),
                    // The staging buffer's slots start at even offsets of aligned memory.
                    (Voxels::U16(v), true) => {
                        write_slice_pairs(v, slice, bytemuck::cast_slice_mut(to));
                    }
                }
                let [nx, ny, _] = self.atlas_slots;
                let s = p.slot;
                let origin = [s % nx, (s / nx) % ny, s / (nx * ny)].map(|c| c * pool::SLOT);
                boxes.push((at as u64, origin, [pool::SLOT; 3]));
                if let Some(e) = p.evicted {
                    self.entries[e as usize] = self.entry(e);
                    changed.push(e);
                }
                self.entries[p.brick as usize] = self.entry(p.brick);
                changed.push(p.brick);
            }
        }
        debug_assert!(bpp > 0);
        if !placed.is_empty() {
            let from = if self.atlas_written {
                vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL
            } else {
                vk::ImageLayout::UNDEFINED
            };
            let atlas = &self.atlas;
            commands.submit_and_wait(|cmd| {
                cmd_upload_boxes(cmd, &staging, atlas, &boxes, from);
                Ok(())
            })?;
            self.atlas_written = true;
        }
        self.write_indices(&changed)?;
        self.stats.resident = self.slots.occupied();
        self.stats.pinned = self.slots.pinned();
        Ok(changed.len())
    }
}

/// Reads the slots' boxes of `bricks` through `source` on worker threads: per brick its index,
/// its voxels and the (min, max) normalized value of the brick with a one-voxel apron.
fn read_bricks(
    source: &dyn BrickSource,
    pages: &PageLayout,
    bricks: &[u32],
) -> Result<Vec<(u32, Voxels, [f32; 2])>> {
    let workers = std::thread::available_parallelism()
        .map_or(2, |n| n.get())
        .clamp(1, 8)
        .min(bricks.len().max(1));
    let chunk = bricks.len().div_ceil(workers).max(1);
    std::thread::scope(|scope| {
        let handles: Vec<_> = bricks
            .chunks(chunk)
            .map(|part| {
                scope.spawn(move || -> Result<Vec<(u32, Voxels, [f32; 2])>> {
                    part.iter()
                        .map(|&index| read_brick(source, pages, index))
                        .collect()
                })
            })
            .collect();
        let mut all = Vec::with_capacity(bricks.len());
        for h in handles {
            let part = h.join().map_err(|_| {
                Error::volume(source.name(), "a brick reader thread panicked".to_string())
            })??;
            all.extend(part);
        }
        Ok(all)
    })
}

/// Reads the slot's box of brick `index` (a page-table index) through `source`: its voxels and
/// the (min, max) normalized value of the brick with a one-voxel apron (the voxels the samples
/// given to it read; the outer apron is for gradient taps).
pub(super) fn read_brick(
    source: &dyn BrickSource,
    pages: &PageLayout,
    index: u32,
) -> Result<(u32, Voxels, [f32; 2])> {
    let scale = scale_of(source.precision());
    let region = pages
        .region(index)
        .ok_or_else(|| Error::volume(source.name(), format!("no brick {index} to page")))?;
    let mut voxels = source.precision().buffer(0);
    source.read_region(&region, &mut voxels)?;
    // The brick with a one-voxel apron: the voxels a sample given to it reads (its taps).
    let inner = [pool::APRON as usize - 1; 3];
    let side = (pool::BRICK + 2) as usize;
    let range = box_range(&voxels, inner, [side; 3], scale);
    Ok((index, voxels, range))
}

/// The scale from a voxel of `precision` to its normalized value.
fn scale_of(precision: Precision) -> f32 {
    match precision {
        Precision::U8 => 1.0 / 255.0,
        Precision::U16 => 1.0 / 65535.0,
    }
}

/// The (min, max) normalized value over the box from `origin`, `size` texels a side, of a slot's
/// voxels (`pool::SLOT`^3, x fastest), `scale` the normalized value of 1.
fn box_range(voxels: &Voxels, origin: [usize; 3], size: [usize; 3], scale: f32) -> [f32; 2] {
    let slot = pool::SLOT as usize;
    let mut lo = u32::MAX;
    let mut hi = 0u32;
    for z in origin[2]..origin[2] + size[2] {
        for y in origin[1]..origin[1] + size[1] {
            let at = origin[0] + slot * (y + slot * z);
            let row = at..at + size[0];
            let (l, h) = match voxels {
                Voxels::U8(v) => min_max(v[row].iter().map(|&x| u32::from(x))),
                Voxels::U16(v) => min_max(v[row].iter().map(|&x| u32::from(x))),
            };
            lo = lo.min(l);
            hi = hi.max(h);
        }
    }
    [lo as f32 * scale, hi as f32 * scale]
}

/// Per cell of a brick (bit `x + 2 y + 4 z`, [`pool::CELL`]^3 voxels), the (min, max)
/// normalized value of its voxels with a one-voxel apron, from the slot's voxels: what the
/// march's samples given to the cell read.
pub(super) fn cell_ranges(voxels: &Voxels, precision: Precision) -> [[f32; 2]; 8] {
    let scale = scale_of(precision);
    let (cell, apron) = (pool::CELL as usize, pool::APRON as usize);
    std::array::from_fn(|i| {
        let c = [i & 1, (i >> 1) & 1, i >> 2];
        box_range(
            voxels,
            c.map(|c| c * cell + apron - 1),
            [cell + 2; 3],
            scale,
        )
    })
}

fn min_max(values: impl Iterator<Item = u32>) -> (u32, u32) {
    values.fold((u32::MAX, 0), |(lo, hi), v| (lo.min(v), hi.max(v)))
}

/// Records the copies of `boxes` of `staging` into the atlas (from layout `from`) and leaves it
/// ready for the passes to sample.
fn cmd_upload_boxes(
    cmd: Cmd<'_>,
    staging: &Buffer,
    atlas: &Image,
    boxes: &[(u64, [u32; 3], [u32; 3])],
    from: vk::ImageLayout,
) {
    // The passes that read the atlas finished before the fence this submission follows; the
    // slots not copied keep their texels (the old layout is kept, not UNDEFINED, once written).
    cmd.image_barrier(
        atlas.raw,
        (from, vk::ImageLayout::TRANSFER_DST_OPTIMAL),
        access::COMPUTE_READ,
        access::TRANSFER_WRITE,
    );
    cmd.copy_buffer_to_image_boxes(staging, atlas, boxes);
    cmd.image_barrier(
        atlas.raw,
        (
            vk::ImageLayout::TRANSFER_DST_OPTIMAL,
            vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
        ),
        access::TRANSFER_WRITE,
        access::COMPUTE_READ,
    );
}
