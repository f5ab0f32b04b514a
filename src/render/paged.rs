//! Paged volumes on the GPU (SPEC §8): the brick pool (one 3D texture atlas in the data's own
//! precision, [`pool::SLOT`]³ texels a slot: a brick and its two-voxel apron), the page tables
//! (one storage buffer, every level's bricks one after another, [`pool::PageLayout`]), the
//! per-ray request words and slot-use stamps the shaders write (`glsl/paging.glsl`), and the
//! loads: requested bricks read through the [`BrickSource`] on worker threads and copied into
//! their slots. The frame loop that runs passes until an image is complete is `paged_frame.rs`.
//!
//! The coarsest level is loaded when the volume is, and pinned: a sample whose brick is missing
//! reads the finest coarser resident level, so there is always one.

use std::collections::HashMap;
use std::sync::Arc;

use super::pool::{
    self, PAGE_CELL_SHIFT, PAGE_EMPTY, PAGE_FIRST_SLOT, PAGE_MISSING, PAGE_SKIP, PageLayout,
    SlotPool,
};
use super::{Pass, Renderer, VolumeLayout};
use crate::error::{Error, Result};
use crate::scene::Scene;
use crate::transfer::Lut;
use crate::vk::{
    Buffer, BufferDesc, DescriptorSet, Device, DeviceInfo, Image, ImageDesc, ImageKind,
    MemoryLocation, raw as vk,
};
use crate::volume::bricks::{BrickSource, Precision};

/// Free slots a pool needs beside the coarsest level: a sample's eight taps and a few more, so
/// that any frame completes (`paged_frame.rs`: rays stop at a missing brick and resume).
pub const MIN_FREE_SLOTS: u32 = 16;

/// Slots a pool holds at most: `paged_slot_origin` (`glsl/paging.glsl`) divides slot numbers in
/// f32, exact below 2^23, and an entry holds the slot + [`PAGE_FIRST_SLOT`] below
/// [`PAGE_CELL_SHIFT`].
const MAX_SLOTS: u32 = (1 << PAGE_CELL_SHIFT) - PAGE_FIRST_SLOT;

/// What the machine lends a paged volume on the device.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PoolBudget {
    /// Bytes for the pool and its tables.
    pub gpu_bytes: u64,
}

/// The paging parameters (binding 14), field for field `Paging` in `glsl/paging.glsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub(super) struct PagingParams {
    pub slots: [u32; 4],
    pub atlas_size: [f32; 4],
    pub lod: [f32; 4],
    pub mode: [u32; 4],
    pub level_dims: [[u32; 4]; pool::MAX_LEVELS],
    pub level_grid: [[u32; 4]; pool::MAX_LEVELS],
}

/// `Paging.mode.x`: rays stop at a missing brick (the exact image, in passes).
pub(super) const PAGED_EXACT: u32 = 1;
/// Words a ray writes a pass (`PAGED_WORDS`).
pub(super) const REQUESTS_PER_RAY: usize = 12;
/// A word's bit for a brick the ray read (`PAGED_RESIDENT`).
pub(super) const WORD_RESIDENT: u32 = 0x8000_0000;
/// Bytes of one ray's state (`RayState`).
pub(super) const RAY_STATE_BYTES: u64 = 32;
/// A ray's request words, in bytes.
pub(super) const REQUEST_BYTES_PER_RAY: u64 = 4 * REQUESTS_PER_RAY as u64;
/// Bytes a paged frame takes per pixel beside the pool: the ray's request words and state.
pub const PAGED_BYTES_PER_PIXEL: u64 = REQUEST_BYTES_PER_RAY + RAY_STATE_BYTES;

/// What bindings 14 to 18 name while no paged volume is uploaded (a set's every binding must
/// name a live resource).
pub(super) struct PagingPlaceholders {
    paging: Buffer,
    storage: Buffer,
}

impl PagingPlaceholders {
    pub(super) fn new(device: &Arc<Device>) -> Result<PagingPlaceholders> {
        Ok(PagingPlaceholders {
            paging: Buffer::new(
                device,
                &BufferDesc {
                    name: "paging placeholder",
                    size: std::mem::size_of::<PagingParams>() as u64,
                    usage: vk::BufferUsageFlags::UNIFORM_BUFFER,
                    location: MemoryLocation::CpuToGpu,
                },
            )?,
            storage: storage(
                device,
                "paging storage placeholder",
                64,
                MemoryLocation::GpuOnly,
            )?,
        })
    }

    /// Points bindings 14 to 18 at the placeholders.
    pub(super) fn bind(&self, set: &DescriptorSet) {
        set.write_buffer(14, vk::DescriptorType::UNIFORM_BUFFER, self.paging.raw);
        for b in 15..=18 {
            set.write_buffer(b, vk::DescriptorType::STORAGE_BUFFER, self.storage.raw);
        }
    }
}

fn storage(
    device: &Arc<Device>,
    name: &str,
    size: u64,
    location: MemoryLocation,
) -> Result<Buffer> {
    Buffer::new(
        device,
        &BufferDesc {
            name,
            size,
            usage: vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_DST,
            location,
        },
    )
}

/// Counts a paged volume keeps for the render summary and the viewer's overlay.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PagedStats {
    /// Bricks read from the source and judged (loaded into a slot or found empty).
    pub bricks_loaded: u64,
    /// Of those, the ones found empty (no slot taken).
    pub bricks_empty: u64,
    /// Slots in the pool.
    pub slots: u32,
    /// Slots holding a brick now.
    pub resident: usize,
    /// Slots pinned (the coarsest level).
    pub pinned: usize,
    /// Bytes the pool and its tables take on the device (the largest so far).
    pub gpu_bytes: u64,
    /// The levels the last frame's samples read (bit l: level l).
    pub levels_used: u32,
    /// Seconds spent reading bricks from the source.
    pub load_seconds: f64,
    /// Slots the last pass read (pinned ones included).
    pub slots_read: usize,
}

/// A paged volume on the device: the pool, the page tables, the request and state buffers.
///
/// Field order is drop order; all hold the device root.
pub(super) struct PagedVolume {
    pub(super) source: Arc<dyn BrickSource>,
    pub(super) pages: PageLayout,
    pub(super) slots: SlotPool,
    /// Binding 0 of the paged passes (11 in slice pairs).
    pub(super) atlas: Image,
    /// [`VolumeLayout::Paged`] or [`VolumeLayout::PagedPairs`]: the passes' modules.
    pub(super) layout: VolumeLayout,
    /// Slots per axis of the atlas.
    pub(super) atlas_slots: [u32; 3],
    /// Whether the atlas was written once (its layout is then SHADER_READ_ONLY_OPTIMAL).
    pub(super) atlas_written: bool,
    /// Binding 15, host-visible; `entries` mirrors it.
    pub(super) page_table: Buffer,
    pub(super) entries: Vec<u32>,
    /// Binding 14.
    pub(super) paging: Buffer,
    /// Binding 17: per slot, the last pass that read it.
    pub(super) slot_use: Buffer,
    /// Bindings 16 and 18, sized for the frame (`ensure_frame_buffers`).
    pub(super) requests: Option<Buffer>,
    pub(super) states: Option<Buffer>,
    /// What bindings 6 and 7 name for a paged volume: the whole-volume brick tables of the
    /// unpaged passes do not exist (the paged passes run without their flags).
    ranges_placeholder: Buffer,
    info_placeholder: Image,
    /// Per brick read, its (min, max) normalized value with a one-voxel apron.
    pub(super) ranges: HashMap<u32, [f32; 2]>,
    /// Per brick read and not empty, its cells' ranges (`paged_load::cell_ranges`).
    pub(super) cells: HashMap<u32, [[f32; 2]; 8]>,
    /// What decides which bricks are empty now (`None`: none are, as for passes whose gradient
    /// taps read any brick).
    empty_key: Option<super::skipping::MaskKey>,
    /// For passes with gradient taps, what decides which resident bricks the march skips
    /// ([`PAGE_SKIP`]: their voxels stay for the taps of the bricks beside them).
    skip_key: Option<super::skipping::MaskKey>,
    /// Whether the march skips a resident brick's 16^3 cells that add nothing (else only whole
    /// bricks): [`Renderer::set_paged_cell_skipping`].
    cell_skipping: bool,
    /// Bricks one load reads and stages at a time (`Renderer::set_paged_host_bytes`).
    pub(super) load_batch: usize,
    /// The pass counter the slot-use stamps compare against.
    pub(super) pass: u32,
    /// The last scene `render.integral_error` chose a step for on this volume, and the choice
    /// ([`Renderer::paged_integral_choice`]).
    pub(super) integral: Option<(Scene, crate::policy::integral::Choice)>,
    pub(super) dims: [u32; 3],
    pub(super) extent: [f64; 3],
    pub(super) voxel_bits: u32,
    pub(super) stats: PagedStats,
}

/// Bricks a load may read and stage at once within `host_bytes`: each holds its voxels twice,
/// as read and in the staging buffer. At least one, so that every load moves on.
fn load_batch(host_bytes: u64, precision: Precision) -> usize {
    usize::try_from(host_bytes / (2 * slot_bytes(precision))).map_or(usize::MAX, |n| n.max(1))
}

/// The box half-extents of a volume of `dims` voxels of `spacing` (`Volume::extent`).
fn extent_of(dims: [u32; 3], spacing: [f64; 3]) -> [f64; 3] {
    let size = [0, 1, 2].map(|i| f64::from(dims[i]) * spacing[i]);
    let longest = size.iter().cloned().fold(0.0, f64::max);
    size.map(|s| s / longest)
}

/// Bytes one slot's voxels take on the host.
pub(super) fn slot_bytes(precision: Precision) -> u64 {
    u64::from(pool::SLOT).pow(3) * precision.bytes() as u64
}

/// Bytes one slot takes in a pool laid out as `layout`.
pub fn pool_slot_bytes(precision: Precision, layout: VolumeLayout) -> u64 {
    slot_bytes(precision) * layout.bytes_per_voxel_byte()
}

/// The pool's layout on a device of `info`: slice pairs on a CPU device (they halve a read's
/// texel fetches there, as the unpaged layout's do), a 3D texture on a GPU, unless `wanted`
/// (`VKVOL_VOLUME_LAYOUT`, [`Renderer::set_volume_layout`]) asks for a 3D texture (`3d`) or
/// for slice pairs (`pairs`, or `corners`, which no pool has: the nearest is pairs).
pub fn pool_layout(info: &DeviceInfo, wanted: Option<VolumeLayout>) -> VolumeLayout {
    match wanted {
        Some(VolumeLayout::Texture3D | VolumeLayout::Paged) => VolumeLayout::Paged,
        Some(VolumeLayout::SlicePairs | VolumeLayout::Corners | VolumeLayout::PagedPairs) => {
            VolumeLayout::PagedPairs
        }
        None if info.is_cpu => VolumeLayout::PagedPairs,
        None => VolumeLayout::Paged,
    }
}

/// The longest side, in texels, of a pool laid out as `layout` on a device of `info` (slice
/// pairs: a 2D array's side and its layers).
pub fn pool_max_dim(info: &DeviceInfo, layout: VolumeLayout) -> u32 {
    match layout {
        VolumeLayout::PagedPairs => info.max_image_dimension_2d.min(info.max_image_array_layers),
        _ => info.max_image_dimension_3d,
    }
}

/// The slots a pool laid out as `layout` ([`pool_layout`]) within `budget` bytes holds beside
/// page tables of `entries` entries, each side within `max_dim` texels ([`pool_max_dim`]), and
/// the slots the coarsest level needs: a clear error when they do not fit (before any GPU
/// work).
pub fn pool_slots(
    budget: PoolBudget,
    pages: &PageLayout,
    precision: Precision,
    layout: VolumeLayout,
    max_dim: u32,
) -> Result<u32> {
    let last = pages.levels.len() as u32 - 1;
    let coarsest = pages.level_indices(last).len() as u32;
    let tables = 4 * u64::from(pages.entries);
    let per_slot = pool_slot_bytes(precision, layout);
    // A slot costs its texels and its use stamp (4 bytes).
    let fit = budget.gpu_bytes.saturating_sub(tables) / (per_slot + 4);
    let side = u64::from(max_dim / pool::SLOT);
    // No more slots than the pyramid has bricks: a volume that fits whole in the budget takes
    // the atlas it fills, not the budget's (Engine's 585 bricks: 27 MiB of 8-bit 3D slots, not
    // 1 GiB). The smaller atlas also keeps its texel coordinates short, which keeps a resident
    // paged image nearer the unpaged one (docs/perf.md §13, fifth and sixth rounds).
    let mut slots = fit
        .min(side.pow(3))
        .min(u64::from(MAX_SLOTS))
        .min(u64::from(pages.entries)) as u32;
    // The atlas ([`atlas_shape`]) may hold more slots than asked: what it allocates must fit
    // the budget too.
    let allocated = |n: u32| {
        let [x, y, z] = atlas_shape(n, max_dim);
        u64::from(x) * u64::from(y) * u64::from(z) * per_slot + 4 * u64::from(n) + tables
    };
    while slots > 0 && allocated(slots) > budget.gpu_bytes {
        slots -= 1;
    }
    // A pool holding every brick needs no free slots.
    let needed = (coarsest + MIN_FREE_SLOTS).min(pages.entries);
    if slots < needed {
        let mib = allocated(needed).div_ceil(1 << 20);
        return Err(Error::Allocation {
            what: format!(
                "the brick pool (GPU budget {} MiB)",
                budget.gpu_bytes as f64 / f64::from(1 << 20)
            ),
            reason: format!(
                "it holds {slots} bricks of {}^3; the coarsest level needs {coarsest} and a frame \
                 {MIN_FREE_SLOTS} more: give at least {mib} MiB",
                pool::SLOT
            ),
        });
    }
    Ok(slots)
}

/// Slots per axis of an atlas of at least `slots` slots, each side within `max_dim` texels: of
/// the shapes whose longest side is at most twice the cube's, the one with the fewest slots
/// (then the shortest longest side). The plain near-cube wasted up to 31% of a budget (13-17
/// slots all took 3 x 3 x 2); a side past twice the cube's would round the atlas coordinates
/// more (docs/perf.md §13, fifth round).
fn atlas_shape(slots: u32, max_dim: u32) -> [u32; 3] {
    let side = (max_dim / pool::SLOT).max(1);
    let n = slots.max(1);
    let cube = (f64::from(n).cbrt().ceil() as u32).clamp(1, side);
    let longest = (2 * cube).min(side);
    // The near-cube first (ties keep it), then every shape within twice its side: the search
    // finds one wherever the device's sides hold n; where they do not, the largest cube they do.
    std::iter::once([cube, cube, n.div_ceil(cube * cube)])
        .chain((cube..=longest).flat_map(|x| (1..=x).map(move |y| [x, y, n.div_ceil(x * y)])))
        .filter(|&[_, _, z]| z <= longest)
        .min_by_key(|&[x, y, z]| (u64::from(x) * u64::from(y) * u64::from(z), x.max(z)))
        .unwrap_or([cube; 3])
}

impl Renderer {
    /// Bytes one slot of a pool takes on this renderer (its device and layout setting,
    /// [`pool_layout`]).
    pub fn pool_slot_bytes(&self, precision: Precision) -> u64 {
        pool_slot_bytes(precision, pool_layout(&self.device.info, self.layout))
    }

    /// The unpaged layout whose filter a pool on this renderer reads as: a 3D texture
    /// ([`VolumeLayout::Paged`]) or slice pairs ([`VolumeLayout::PagedPairs`]).
    pub fn pool_filter_layout(&self) -> VolumeLayout {
        match pool_layout(&self.device.info, self.layout) {
            VolumeLayout::PagedPairs => VolumeLayout::SlicePairs,
            _ => VolumeLayout::Texture3D,
        }
    }

    /// Holds the volume of `source` as bricks in a pool within `budget`, replacing any other
    /// volume, and loads and pins its coarsest level. Every level the source holds is paged (a
    /// source holding one level pins it whole).
    ///
    /// # Errors
    /// [`Error::Allocation`] when the budget cannot hold the coarsest level and a frame's few
    /// bricks (before any GPU work), [`Error::Volume`] when the source has too many levels or a
    /// read fails, Vulkan errors.
    pub fn upload_paged(&mut self, source: Arc<dyn BrickSource>, budget: PoolBudget) -> Result<()> {
        let pages = PageLayout::new(source.levels()).ok_or_else(|| {
            Error::volume(
                source.name(),
                format!(
                    "{} levels (at most {}) or too many bricks to page",
                    source.levels().len(),
                    pool::MAX_LEVELS
                ),
            )
        })?;
        let precision = source.precision();
        let layout = pool_layout(&self.device.info, self.layout);
        let max_dim = pool_max_dim(&self.device.info, layout);
        let slots = pool_slots(budget, &pages, precision, layout, max_dim)?;
        let format = match (layout, precision) {
            (VolumeLayout::PagedPairs, Precision::U8) => vk::Format::R8G8_UNORM,
            (VolumeLayout::PagedPairs, Precision::U16) => vk::Format::R16G16_UNORM,
            (_, Precision::U8) => vk::Format::R8_UNORM,
            (_, Precision::U16) => vk::Format::R16_UNORM,
        };
        self.device.require_format(
            format,
            vk::FormatFeatureFlags::SAMPLED_IMAGE
                | vk::FormatFeatureFlags::SAMPLED_IMAGE_FILTER_LINEAR
                | vk::FormatFeatureFlags::TRANSFER_DST,
            "the brick pool with linear filtering",
        )?;
        // The old volume goes first: peak GPU memory is one.
        self.volume = None;
        self.paged = None;
        self.stride_choice = None;
        self.point_gradients_at_placeholder();
        let atlas_slots = atlas_shape(slots, max_dim);
        let [sx, sy, sz] = atlas_slots.map(|s| s * pool::SLOT);
        let atlas = Image::new(
            &self.device,
            &ImageDesc {
                name: "brick pool",
                kind: if layout == VolumeLayout::PagedPairs {
                    ImageKind::D2Array(sx, sy, sz)
                } else {
                    ImageKind::D3(sx, sy, sz)
                },
                format,
                usage: vk::ImageUsageFlags::SAMPLED | vk::ImageUsageFlags::TRANSFER_DST,
            },
        )?;
        let entries = pages.entries as u64;
        let page_table = Buffer::new(
            &self.device,
            &BufferDesc {
                name: "page tables",
                size: 4 * entries,
                usage: vk::BufferUsageFlags::STORAGE_BUFFER,
                location: MemoryLocation::CpuToGpu,
            },
        )?;
        let paging = Buffer::new(
            &self.device,
            &BufferDesc {
                name: "paging parameters",
                size: std::mem::size_of::<PagingParams>() as u64,
                usage: vk::BufferUsageFlags::UNIFORM_BUFFER,
                location: MemoryLocation::CpuToGpu,
            },
        )?;
        let slot_use = storage(
            &self.device,
            "slot use",
            4 * u64::from(slots),
            MemoryLocation::GpuToCpu,
        )?;
        let ranges_placeholder = storage(
            &self.device,
            "brick ranges (paged)",
            16,
            MemoryLocation::GpuOnly,
        )?;
        let info_placeholder = Image::new(
            &self.device,
            &ImageDesc {
                name: "brick info (paged)",
                kind: ImageKind::D3(1, 1, 1),
                format: vk::Format::R32G32B32A32_SFLOAT,
                usage: vk::ImageUsageFlags::SAMPLED | vk::ImageUsageFlags::TRANSFER_DST,
            },
        )?;
        super::upload::upload_image(
            &self.device,
            &mut self.commands,
            &info_placeholder,
            &[0u8; 16],
        )?;
        let dims = source.levels()[0];
        let atlas_bytes = u64::from(sx)
            * u64::from(sy)
            * u64::from(sz)
            * precision.bytes() as u64
            * layout.bytes_per_voxel_byte();
        let mut paged = PagedVolume {
            extent: extent_of(dims, source.spacing()),
            dims,
            voxel_bits: 8 * precision.bytes() as u32,
            source,
            slots: SlotPool::new(slots),
            atlas,
            layout,
            atlas_slots,
            atlas_written: false,
            page_table,
            entries: vec![PAGE_MISSING; entries as usize],
            paging,
            slot_use,
            requests: None,
            states: None,
            ranges_placeholder,
            info_placeholder,
            ranges: HashMap::new(),
            cells: HashMap::new(),
            empty_key: None,
            skip_key: None,
            cell_skipping: true,
            load_batch: load_batch(self.paged_host_bytes, precision),
            pass: 0,
            integral: None,
            stats: PagedStats {
                slots,
                gpu_bytes: atlas_bytes + 4 * entries + 4 * u64::from(slots),
                ..PagedStats::default()
            },
            pages,
        };
        paged.write_entries(0..paged.pages.entries)?;
        let last = paged.pages.levels.len() as u32 - 1;
        let coarsest: Vec<u32> = paged.pages.level_indices(last).collect();
        paged.load(
            &self.device,
            &mut self.commands,
            &coarsest,
            true,
            &Default::default(),
        )?;
        self.bind_paged(&paged);
        self.paged = Some(paged);
        Ok(())
    }

    /// Points the set at `paged`'s resources: the atlas at binding 0 (slice pairs: 11), its
    /// tables at 14 to 18, its placeholders at 6 and 7, the other layouts' bindings at theirs.
    fn bind_paged(&self, paged: &PagedVolume) {
        let sampled = vk::DescriptorType::SAMPLED_IMAGE;
        let read = vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL;
        let pairs = paged.layout == VolumeLayout::PagedPairs;
        let (at_0, at_11) = if pairs {
            (self.volume_placeholders[0].view, paged.atlas.view)
        } else {
            (paged.atlas.view, self.volume_placeholders[1].view)
        };
        self.set.write_image(0, sampled, at_0, read);
        self.set.write_image(11, sampled, at_11, read);
        self.set
            .write_image(13, sampled, self.volume_placeholders[2].view, read);
        self.set.write_buffer(
            6,
            vk::DescriptorType::STORAGE_BUFFER,
            paged.ranges_placeholder.raw,
        );
        self.set
            .write_image(7, sampled, paged.info_placeholder.view, read);
        self.set
            .write_buffer(14, vk::DescriptorType::UNIFORM_BUFFER, paged.paging.raw);
        self.set
            .write_buffer(15, vk::DescriptorType::STORAGE_BUFFER, paged.page_table.raw);
        self.set
            .write_buffer(17, vk::DescriptorType::STORAGE_BUFFER, paged.slot_use.raw);
        if let (Some(r), Some(s)) = (&paged.requests, &paged.states) {
            self.set
                .write_buffer(16, vk::DescriptorType::STORAGE_BUFFER, r.raw);
            self.set
                .write_buffer(18, vk::DescriptorType::STORAGE_BUFFER, s.raw);
        } else {
            self.paging_placeholders.bind_requests(&self.set);
        }
    }

    /// Allocates the rays' request and state buffers for frames of up to `pixels` now (the
    /// full-scale frame of the render area): a view whose frames change size (the viewer's
    /// dynamic resolution, 1 to 1/8 of each side) then reuses them at every scale instead of
    /// reallocating at each step. Without a paged volume, nothing to do.
    ///
    /// # Errors
    /// As the allocation of the buffers.
    pub fn reserve_frame_buffers(&mut self, pixels: u64) -> Result<()> {
        self.ensure_frame_buffers(pixels)
    }

    /// Makes the request and state buffers hold at least `pixels` rays and binds them: buffers
    /// that hold as many already are reused (a smaller frame leaves the rest unread: every
    /// pass clears the requests whole), larger ones are allocated for `pixels`.
    pub(super) fn ensure_frame_buffers(&mut self, pixels: u64) -> Result<()> {
        let Some(paged) = self.paged.as_mut() else {
            return Ok(());
        };
        let want = pixels * REQUEST_BYTES_PER_RAY;
        let held =
            |b: &Option<Buffer>, per_pixel: u64| b.as_ref().map_or(0, |b| b.size / per_pixel);
        let rays =
            held(&paged.requests, REQUEST_BYTES_PER_RAY).min(held(&paged.states, RAY_STATE_BYTES));
        if rays < pixels {
            paged.requests = None;
            paged.states = None;
            paged.requests = Some(storage(
                &self.device,
                "ray requests",
                want,
                MemoryLocation::GpuToCpu,
            )?);
            paged.states = Some(storage(
                &self.device,
                "ray states",
                pixels * RAY_STATE_BYTES,
                MemoryLocation::GpuOnly,
            )?);
            let extra = want + pixels * RAY_STATE_BYTES;
            paged.stats.gpu_bytes = paged.stats.gpu_bytes.max(
                u64::from(paged.stats.slots)
                    * pool_slot_bytes(paged.source.precision(), paged.layout)
                    + 4 * u64::from(paged.pages.entries)
                    + extra,
            );
        }
        if let Some(paged) = self.paged.as_ref() {
            self.bind_paged(paged);
        }
        Ok(())
    }

    /// Whether the paged march skips the 16³ cells of a resident brick that add nothing (the
    /// default), or only whole bricks: the image is the same (tests and measurements compare
    /// the two). Without a paged volume, nothing to do.
    ///
    /// # Errors
    /// When the page tables cannot be written.
    pub fn set_paged_cell_skipping(&mut self, on: bool) -> Result<()> {
        let Some(paged) = self.paged.as_mut() else {
            return Ok(());
        };
        if paged.cell_skipping != on {
            paged.cell_skipping = on;
            paged.rewrite_known()?;
        }
        Ok(())
    }

    /// Bounds the host memory the paged exact render's loads hold at once (the bricks read
    /// and their staging copy) by `bytes`, for the volumes uploaded after it: a load of more
    /// bricks reads and places them in batches. Without it a load holds up to the pool's free
    /// slots, which the GPU budget sizes.
    pub fn set_paged_host_bytes(&mut self, bytes: u64) {
        self.paged_host_bytes = bytes;
    }

    /// The paged volume's counts, if one is uploaded.
    pub fn paged_stats(&self) -> Option<&PagedStats> {
        self.paged.as_ref().map(|p| &p.stats)
    }

    /// Whether the uploaded volume is paged.
    pub fn is_paged(&self) -> bool {
        self.paged.is_some()
    }
}

impl PagingPlaceholders {
    /// Points bindings 16 and 18 at the placeholder.
    fn bind_requests(&self, set: &DescriptorSet) {
        set.write_buffer(16, vk::DescriptorType::STORAGE_BUFFER, self.storage.raw);
        set.write_buffer(18, vk::DescriptorType::STORAGE_BUFFER, self.storage.raw);
    }
}

impl PagedVolume {
    /// What the paged pass of `scene` may treat as empty: the unpaged skipping's rule, for
    /// passes that read no gradient taps (a tap may land in an empty brick and needs its data).
    /// With taps (iso, shaded DVR), the rule marks resident bricks to skip instead
    /// ([`PAGE_SKIP`]): a hit's refinement and taps may read any brick.
    pub(super) fn set_empty_rule(&mut self, scene: &Scene, pass: Pass, lut: &Lut) -> Result<()> {
        let taps = pass == Pass::Iso || scene.render.shading.is_some();
        let key = scene
            .render
            .empty_space_skipping
            .then(|| super::skipping::MaskKey::new(scene, pass, lut, self.dims, self.extent));
        let (empty, skip) = if taps { (None, key) } else { (key, None) };
        if empty == self.empty_key && skip == self.skip_key {
            return Ok(());
        }
        self.empty_key = empty;
        self.skip_key = skip;
        self.rewrite_known()
    }

    /// Writes the entries of every brick read again, under the current rule.
    fn rewrite_known(&mut self) -> Result<()> {
        let known: Vec<u32> = self.ranges.keys().copied().collect();
        for &i in &known {
            self.entries[i as usize] = self.entry(i);
        }
        self.write_indices(&known)
    }

    /// Whether brick `index` adds nothing under the current rule.
    pub(super) fn is_empty(&self, index: u32) -> bool {
        self.adds_nothing(self.empty_key.as_ref(), index)
    }

    /// Whether brick `index` adds nothing under `key` (none: it may add something).
    fn adds_nothing(&self, key: Option<&super::skipping::MaskKey>, index: u32) -> bool {
        let (Some(key), Some(&range)) = (key, self.ranges.get(&index)) else {
            return false;
        };
        empty_ranges(key, &[range]) & 1 != 0
    }

    /// The bits of brick `index`'s cells that may add something under the rule (skipping
    /// the brick's samples, [`PAGE_EMPTY`] or [`PAGE_SKIP`]): bit `x + 2 y + 4 z` for cell
    /// (x, y, z); all where nothing is skipped or its cells are not known.
    fn cell_bits(&self, index: u32) -> u32 {
        let key = self.empty_key.as_ref().or(self.skip_key.as_ref());
        let (Some(key), Some(cells), true) = (key, self.cells.get(&index), self.cell_skipping)
        else {
            return 0xff;
        };
        !empty_ranges(key, cells) & 0xff
    }

    /// The page-table entry brick `index` takes now.
    pub(super) fn entry(&self, index: u32) -> u32 {
        if self.is_empty(index) {
            PAGE_EMPTY
        } else {
            let skip = if self.adds_nothing(self.skip_key.as_ref(), index) {
                PAGE_SKIP
            } else {
                0
            };
            let cells = self.cell_bits(index) << PAGE_CELL_SHIFT;
            self.slots
                .slot_of(index)
                .map_or(PAGE_MISSING, |s| (s + PAGE_FIRST_SLOT) | cells | skip)
        }
    }

    fn write_entries(&mut self, range: std::ops::Range<u32>) -> Result<()> {
        let indices: Vec<u32> = range.collect();
        self.write_indices(&indices)
    }

    /// Copies the mirror's entries at `indices` into the page-table buffer (no pass in flight).
    pub(super) fn write_indices(&mut self, indices: &[u32]) -> Result<()> {
        let mapped = self
            .page_table
            .mapped_mut()
            .ok_or_else(|| Error::Allocation {
                what: "page tables".into(),
                reason: "not host visible".into(),
            })?;
        for &i in indices {
            let at = 4 * i as usize;
            mapped[at..at + 4].copy_from_slice(&self.entries[i as usize].to_le_bytes());
        }
        Ok(())
    }
}

/// Bit i set where `ranges[i]` adds nothing under `key` (the unpaged skipping's rule).
fn empty_ranges(key: &super::skipping::MaskKey, ranges: &[[f32; 2]]) -> u32 {
    let grid = super::skipping::BrickGrid {
        dims: [ranges.len() as u32, 1, 1],
        ranges: ranges.to_vec(),
        slopes: vec![0.0; ranges.len()],
    };
    grid.brick_info(key)
        .iter()
        .enumerate()
        .filter(|(_, info)| **info == super::skipping::EMPTY)
        .fold(0, |bits, (i, _)| bits | 1 << i)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_budget_under_the_coarsest_level_is_refused_with_the_size_it_needs() {
        let pages = PageLayout::new(&[[256, 256, 256], [128; 3], [64; 3], [32; 3]]).unwrap();
        let small = PoolBudget {
            gpu_bytes: 512 << 10,
        };
        let paged = VolumeLayout::Paged;
        let err = pool_slots(small, &pages, Precision::U8, paged, 4096)
            .unwrap_err()
            .to_string();
        assert!(err.contains("coarsest level needs 1"), "{err}");
        assert!(err.contains("give at least"), "{err}");
        let fine = PoolBudget {
            gpu_bytes: 64 << 20,
        };
        assert!(pool_slots(fine, &pages, Precision::U16, paged, 4096).unwrap() > 17);
        let huge = PoolBudget {
            gpu_bytes: 16 << 30,
        };
        assert_eq!(
            pool_slots(huge, &pages, Precision::U8, paged, 4096).unwrap(),
            pages.entries,
            "a pool past the pyramid holds its bricks and no more"
        );
        let one = PageLayout::new(&[[20, 20, 20]]).unwrap();
        assert_eq!(
            pool_slots(fine, &one, Precision::U8, paged, 4096).unwrap(),
            1
        );
        let shape = atlas_shape(1000, 4096);
        assert!(shape.iter().product::<u32>() >= 1000, "{shape:?}");
        // Every count from 1 to 3000 gets an atlas that holds it, within twice the cube's side
        // and the device's; 16 takes 16 (the near-cube gave 18), 17 no more than 18.
        for n in 1..=3000u32 {
            let shape = atlas_shape(n, 4096);
            let cube = f64::from(n).cbrt().ceil() as u32;
            assert!(shape.iter().product::<u32>() >= n, "{n}: {shape:?}");
            assert!(
                shape
                    .iter()
                    .all(|&s| s <= 2 * cube && s * pool::SLOT <= 4096),
                "{n}: {shape:?}"
            );
        }
        assert_eq!(atlas_shape(16, 4096).iter().product::<u32>(), 16);
        assert!(atlas_shape(17, 4096).iter().product::<u32>() <= 18);
        let small = atlas_shape(500, 3 * pool::SLOT);
        assert!(small.iter().all(|&s| s <= 3), "{small:?}");
    }
}
