//! Loading bricks into the pool (`paged.rs`): requested bricks read through the source on
//! worker threads, judged empty or not by their range, copied into slots in one submission.

use std::collections::HashMap;
use std::sync::Arc;

use super::paged::{PagedVolume, slot_bytes};
use super::pool::{self, PAGE_EMPTY, PageLayout};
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
        let started = std::time::Instant::now();
        // Bricks whose range is known and empty need no read; the rest are read at once, at
        // most what the pool can place.
        let room = self.slots.slots() as usize - self.slots.pinned();
        let to_read: Vec<u32> = bricks
            .iter()
            .copied()
            .filter(|&b| !self.ranges.contains_key(&b) || !self.is_empty(b))
            .take(room)
            .collect();
        let read = read_bricks(self.source.as_ref(), &self.pages, &to_read)?;
        self.stats.load_seconds += started.elapsed().as_secs_f64();
        self.place_read(device, commands, read, pin, keep)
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
                wanted.push(index);
                data.insert(index, voxels);
            }
        }
        let placed = self.slots.place(&wanted, self.pass, pin, keep);
        let bpp = self.source.precision().bytes() as u64;
        let per_slot = slot_bytes(self.source.precision());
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
                let bytes: &[u8] = match &data[&p.brick] {
                    Voxels::U8(v) => v,
                    Voxels::U16(v) => bytemuck::cast_slice(v),
                };
                mapped[at..at + bytes.len()].copy_from_slice(bytes);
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
/// its voxels and their (min, max) normalized value.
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
/// their (min, max) normalized value.
pub(super) fn read_brick(
    source: &dyn BrickSource,
    pages: &PageLayout,
    index: u32,
) -> Result<(u32, Voxels, [f32; 2])> {
    let scale = match source.precision() {
        Precision::U8 => 1.0 / 255.0,
        Precision::U16 => 1.0 / 65535.0,
    };
    let region = pages
        .region(index)
        .ok_or_else(|| Error::volume(source.name(), format!("no brick {index} to page")))?;
    let mut voxels = source.precision().buffer(0);
    source.read_region(&region, &mut voxels)?;
    let (lo, hi) = match &voxels {
        Voxels::U8(v) => min_max(v.iter().map(|&x| u32::from(x))),
        Voxels::U16(v) => min_max(v.iter().map(|&x| u32::from(x))),
    };
    Ok((index, voxels, [lo as f32 * scale, hi as f32 * scale]))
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
