//! A frame of a paged volume: the paged pass (`-paged` modules) run in passes. Each pass's rays
//! write the bricks they asked for (`glsl/paging.glsl`); the host reads them after the pass,
//! loads them (`paged.rs`) and runs the next. [`PagedMode::Exact`] (`vkvol render`) stops rays
//! at a missing brick and resumes them, until no ray asks for anything: the complete image,
//! equal to the unpaged one (SPEC §8). [`PagedMode::Streaming`] (the viewer) runs one pass that
//! reads coarser resident levels where bricks are missing, then loads some of what it asked.

use std::collections::{BTreeSet, HashSet};

use super::dispatch::{cmd_poison, cmd_read_back, no_target};
use super::paged::{
    PAGED_EXACT, PagingParams, RAY_STATE_BYTES, REQUEST_BYTES_PER_RAY, REQUESTS_PER_RAY,
    WORD_RESIDENT,
};
use super::params::{self, Params, VolumeShape};
use super::timing::Timing;
use super::{OutputFormat, Pass, Rendered, Renderer, ShadePath, Variant, VolumeLayout, pool};
use crate::error::{Error, Result};
use crate::policy::lod::{Lod, LodFrame};
use crate::scene::{Scene, steps};
use crate::vk::{access, raw as vk};

/// Passes a timed frame may take ([`Renderer::time_paged`]): a pool smaller than the view's
/// bricks loads in every frame, and each frame still completes.
const TIMED_PASSES: u32 = 1_000_000;

/// How a paged frame runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PagedMode {
    /// Passes until every ray is complete, at most `max_passes`: the exact image.
    Exact {
        /// A bound on the passes (an error past it).
        max_passes: u32,
    },
    /// One pass reading coarser levels where bricks are missing; then at most `upload_bricks`
    /// of the bricks it asked for are loaded for the next frame.
    Streaming {
        /// Bricks loaded after the pass at most.
        upload_bricks: u32,
    },
}

/// What a paged frame gives back.
#[derive(Clone, Debug)]
pub struct PagedRendered {
    /// The image, its samples (over the passes) and GPU time (summed over the passes).
    pub rendered: Rendered,
    /// Passes run.
    pub passes: u32,
    /// Distinct bricks the last pass asked for (0: the image is complete).
    pub requested: usize,
    /// Bricks read during the frame.
    pub loaded: u64,
    /// The distinct bricks the last pass asked for (page-table indices, ascending).
    pub asked: Vec<u32>,
}

impl Renderer {
    /// Renders `scene` over the paged volume ([`Renderer::upload_paged`]) as `mode` says.
    ///
    /// # Errors
    /// [`Error::Scene`] without a paged volume or for what the paged passes do not support
    /// (pre-integration, adaptive steps, precomputed gradients), or when an exact frame does not
    /// complete within its passes; load and Vulkan errors.
    pub fn render_paged(
        &mut self,
        scene: &Scene,
        format: OutputFormat,
        mode: PagedMode,
    ) -> Result<PagedRendered> {
        let pass = Pass::for_scene(scene);
        if pass == Pass::DvrPreint {
            return Err(Error::scene(
                "render.preintegrated",
                "is not supported on a paged volume yet",
            ));
        }
        if scene.render.adaptive_error > 0.0 {
            return Err(Error::scene(
                "render.adaptive_error",
                "is not supported on a paged volume yet: set it to 0",
            ));
        }
        if scene.render.integral_error > 0.0 {
            // The choice draws exact probes, which would wait on reads: not in a streamed
            // frame, which never does.
            if !matches!(mode, PagedMode::Exact { .. }) {
                return Err(Error::scene(
                    "render.integral_error",
                    "is supported on a paged volume by `vkvol render` only (an exact image), not \
                     while it streams: set it to 0",
                ));
            }
            if let Some(choice) = self.paged_integral_choice(scene)? {
                return self.render_paged(&steps::stepped(scene, choice.step), format, mode);
            }
        }
        let layout = self
            .paged
            .as_ref()
            .map_or(VolumeLayout::Paged, |p| p.layout);
        let variant = Variant::for_scene(scene, pass, layout);
        if variant.shade == Some(ShadePath::Volume) {
            return Err(Error::scene(
                "render.shading.gradients",
                "`precomputed` is not supported on a paged volume yet (use `on_the_fly`)",
            ));
        }
        self.update_lut(scene)?;
        let lut = self
            .lut_baked
            .clone()
            .ok_or_else(|| Error::scene("transfer_function", "the LUT was not uploaded"))?;
        let paged = self.paged.as_mut().ok_or_else(no_paged)?;
        paged.set_empty_rule(scene, pass, &lut)?;
        let shape = VolumeShape {
            dims: paged.dims,
            extent: paged.extent,
            voxel_bits: paged.voxel_bits,
        };
        let mut params = Params::new(scene, shape, &lut);
        // Progressive refinement's frames read the noise at their own offset.
        params.set_frame_offset(self.frame_offset);
        params.flags |= params::FLAG_COUNT;
        // DVR's lanes read on together through samples that add nothing (the vote): without the
        // whole volume's bricks to judge where it pays, wherever the policy allows it.
        if pass == Pass::Dvr && self.vote_policy.votes(true) {
            params.flags |= params::FLAG_CLEAR;
        }
        self.params.write(bytemuck::bytes_of(&params))?;
        let (w, h) = (scene.camera.width, scene.camera.height);
        self.ensure_target(w, h, format)?;
        if let Some(t) = self.target.as_mut() {
            t.counted = true;
        }
        self.ensure_frame_buffers(u64::from(w) * u64::from(h))?;
        let pipeline = self.pipeline_index(pass, variant, format, params.flags)?;
        let [wx, wy, _] = params::WORKGROUP_SIZE;
        let groups = [w.div_ceil(wx), h.div_ceil(wy), 1];
        let exact = matches!(mode, PagedMode::Exact { .. });
        let max_passes = match mode {
            PagedMode::Exact { max_passes } => max_passes.max(1),
            PagedMode::Streaming { .. } => 1,
        };
        let mut paging = self.paging_params(scene)?;
        paging.mode[0] = if exact { PAGED_EXACT } else { 0 };
        let loaded_before = self.paged.as_ref().map_or(0, |p| p.stats.bricks_loaded);
        let mut gpu_ms = 0.0;
        let mut requested = BTreeSet::new();
        let mut passes = 0;
        let mut levels_used = 0u32;
        while passes < max_passes {
            passes += 1;
            let paged = self.paged.as_mut().ok_or_else(no_paged)?;
            paged.pass += 1;
            paging.mode[1] = paged.pass;
            paged.paging.write(bytemuck::bytes_of(&paging))?;
            self.run_paged_pass(pipeline, groups, passes == 1)?;
            gpu_ms += self.timestamps.read_intervals_ms(2)?[0];
            let paged = self.paged.as_mut().ok_or_else(no_paged)?;
            let rays = self.target.as_ref().map_or(0, frame_rays);
            let asked = read_requests(paged, rays)?;
            levels_used |= mark_slot_use(paged)?;
            requested = asked.missing.clone();
            if requested.is_empty() {
                break;
            }
            let bricks: Vec<u32> = requested.iter().copied().collect();
            let bricks = match mode {
                PagedMode::Exact { .. } => bricks,
                PagedMode::Streaming { upload_bricks } => {
                    bricks.into_iter().take(upload_bricks as usize).collect()
                }
            };
            // A streaming frame that loads nothing itself (`paged_stream.rs` loads off-thread).
            if bricks.is_empty() {
                break;
            }
            let (device, commands) = (&self.device, &mut self.commands);
            let changed = if exact {
                let room = (paged.stats.slots as usize).saturating_sub(paged.slots.pinned());
                let (load, keep) = asked.choose(room);
                paged.load(device, commands, &load, false, &keep)?
            } else {
                paged.load(device, commands, &bricks, false, &Default::default())?
            };
            if exact && changed == 0 {
                return Err(Error::Allocation {
                    what: format!("the brick pool ({} slots)", paged.stats.slots),
                    reason: "it cannot take the bricks one pass asks for; raise --gpu-budget"
                        .into(),
                });
            }
        }
        if exact && !requested.is_empty() {
            return Err(Error::scene(
                "render",
                format!("the paged image did not complete in {max_passes} passes"),
            ));
        }
        let paged = self.paged.as_mut().ok_or_else(no_paged)?;
        paged.stats.levels_used = levels_used;
        let loaded = paged.stats.bricks_loaded - loaded_before;
        let target = self.target.as_ref().ok_or_else(no_target)?;
        Ok(PagedRendered {
            rendered: Rendered {
                frame: target.frame()?,
                samples: target.samples()?,
                gpu_ms,
                flags: self.pipelines[pipeline].0.1,
            },
            passes,
            requested: requested.len(),
            loaded,
            asked: requested.into_iter().collect(),
        })
    }

    /// Times exact paged frames of `scene` as [`Renderer::time_pass`] times unpaged ones:
    /// `repeats` frames after `warmup`, each frame's GPU time summed over its passes (one pass
    /// where the pool holds what the view reads). Returns the timing, with one frame's samples,
    /// and the most passes a timed frame took.
    ///
    /// # Errors
    /// As [`Renderer::render_paged`].
    pub fn time_paged(
        &mut self,
        scene: &Scene,
        format: OutputFormat,
        warmup: usize,
        repeats: usize,
    ) -> Result<(Timing, u32)> {
        let exact = PagedMode::Exact {
            max_passes: TIMED_PASSES,
        };
        let mut timing = Timing {
            ms: Vec::with_capacity(repeats),
            samples: 0,
        };
        let mut passes = 0;
        for i in 0..warmup + repeats {
            let out = self.render_paged(scene, format, exact)?;
            if i >= warmup {
                timing.ms.push(out.rendered.gpu_ms);
                timing.samples = out.rendered.samples;
                passes = passes.max(out.passes);
            }
        }
        Ok((timing, passes))
    }

    /// The paging parameters of `scene` over the paged volume (the mode left to the caller).
    fn paging_params(&self, scene: &Scene) -> Result<PagingParams> {
        let paged = self.paged.as_ref().ok_or_else(no_paged)?;
        let levels = paged.pages.levels.len() as u32;
        let half_world = paged.extent.map(|e| scene.model.scale * e);
        let frame = LodFrame::new(
            scene.camera.fov_y_deg,
            self.probe_lod_height.unwrap_or(scene.camera.height),
            paged.dims,
            half_world,
            levels,
        );
        let (fixed, bias) = match scene.render.lod_policy() {
            Lod::Fixed(l) => (l.min(levels - 1) as f32, 0.0),
            Lod::Auto { bias } => (-1.0, bias as f32),
        };
        let mut p = <PagingParams as bytemuck::Zeroable>::zeroed();
        let [sx, sy, sz] = paged.atlas_slots;
        p.slots = [sx, sy, sz, levels];
        p.atlas_size = [sx, sy, sz, 0].map(|s| (s * pool::SLOT) as f32);
        p.lod = [
            frame.pixel_per_distance as f32,
            frame.voxel_world as f32,
            bias,
            fixed,
        ];
        for (i, l) in paged.pages.levels.iter().enumerate() {
            p.level_dims[i] = [l.dims[0], l.dims[1], l.dims[2], l.first];
            p.level_grid[i] = [l.grid[0], l.grid[1], l.grid[2], 0];
        }
        Ok(p)
    }

    /// Records and runs one paged pass and waits: the first of a frame poisons the output and
    /// resets the rays' states; every pass clears the requests, dispatches between the two
    /// timestamps and reads the image back (the last one's copy is the frame).
    fn run_paged_pass(&self, pipeline: usize, groups: [u32; 3], first: bool) -> Result<()> {
        let target = self.target.as_ref().ok_or_else(no_target)?;
        let paged = self.paged.as_ref().ok_or_else(no_paged)?;
        let (Some(requests), Some(states)) = (&paged.requests, &paged.states) else {
            return Err(no_paged());
        };
        let timestamps = &self.timestamps;
        let pipeline = &self.pipelines[pipeline].1;
        let rays = frame_rays(target);
        self.commands.submit_and_wait(|cmd| {
            cmd.reset_timestamps(timestamps);
            // The buffers are held for the largest frame (reserve_frame_buffers); a smaller one
            // uses only its own rays' words (the ray index is y * width + x).
            if first {
                cmd_poison(cmd, target, true);
                cmd.fill_buffer_start(states, rays * RAY_STATE_BYTES, 0);
            } else {
                // The last pass left the image for its read-back; the next writes more pixels.
                cmd.image_barrier(
                    target.image.raw,
                    (
                        vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                        vk::ImageLayout::GENERAL,
                    ),
                    access::TRANSFER_READ,
                    access::COMPUTE_WRITE,
                );
            }
            cmd.fill_buffer_start(requests, rays * REQUEST_BYTES_PER_RAY, 0);
            // The fills (and the last pass's writes of states and counts) before this pass's
            // reads and writes.
            cmd.memory_barrier(access::TRANSFER_WRITE, access::COMPUTE_WRITE);
            cmd.memory_barrier(access::TRANSFER_WRITE, access::COMPUTE_READ);
            cmd.memory_barrier(access::COMPUTE_WRITE, access::COMPUTE_READ);
            cmd.memory_barrier(access::COMPUTE_WRITE, access::COMPUTE_WRITE);
            cmd.bind_compute(pipeline, &self.set);
            cmd.write_timestamp(timestamps, vk::PipelineStageFlags::BOTTOM_OF_PIPE, 0);
            cmd.dispatch(groups);
            cmd.write_timestamp(timestamps, vk::PipelineStageFlags::BOTTOM_OF_PIPE, 1);
            // The requests and slot stamps to the host, the image and counts to theirs.
            cmd.memory_barrier(access::COMPUTE_WRITE, access::HOST_READ);
            cmd_read_back(cmd, target);
            Ok(())
        })
    }
}

/// What the last pass's rays wrote (page-table indices).
struct Asked {
    /// The distinct bricks they asked for.
    missing: BTreeSet<u32>,
    /// Per brick a stopped ray needs (asked for or read), how many rays need it.
    demand: std::collections::HashMap<u32, u32>,
    /// What the first stopped ray needs.
    first_ray: Vec<u32>,
}

impl Asked {
    /// The bricks the next pass holds, at most `room`: everything the first stopped ray needs
    /// (so that it moves on: every frame completes), then the bricks most rays need. Returns
    /// those to load (most needed first) and those to keep.
    fn choose(&self, room: usize) -> (Vec<u32>, HashSet<u32>) {
        let mut by_demand: Vec<(u32, u32)> = self.demand.iter().map(|(&b, &n)| (b, n)).collect();
        by_demand.sort_by_key(|&(b, n)| (std::cmp::Reverse(n), b));
        let mut keep: HashSet<u32> = self.first_ray.iter().copied().collect();
        for (b, _) in by_demand {
            if keep.len() >= room {
                break;
            }
            keep.insert(b);
        }
        let mut load: Vec<u32> = self
            .missing
            .iter()
            .copied()
            .filter(|b| keep.contains(b))
            .collect();
        load.sort_by_key(|b| (std::cmp::Reverse(self.demand.get(b).copied()), *b));
        (load, keep)
    }
}

/// The rays of the frame `target` holds: the words of the ray buffers it uses.
fn frame_rays(target: &super::target::Target) -> u64 {
    u64::from(target.width) * u64::from(target.height)
}

/// The requests of the frame's `rays` (the buffer may be held for a larger frame: the words
/// past them are not this frame's).
fn read_requests(paged: &super::paged::PagedVolume, rays: u64) -> Result<Asked> {
    let requests = paged.requests.as_ref().ok_or_else(no_paged)?;
    let bytes = requests.mapped().ok_or_else(not_mapped)?;
    let used = usize::try_from(rays * REQUEST_BYTES_PER_RAY).unwrap_or(usize::MAX);
    let bytes = &bytes[..used.min(bytes.len())];
    let entries = paged.pages.entries;
    let mut asked = Asked {
        missing: BTreeSet::new(),
        demand: std::collections::HashMap::new(),
        first_ray: Vec::new(),
    };
    let words: Vec<u32> = bytes
        .chunks_exact(4)
        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    for ray in words.chunks_exact(REQUESTS_PER_RAY) {
        let index = |w: u32| {
            let i = (w & !WORD_RESIDENT).wrapping_sub(1);
            (w != 0 && i < entries).then_some(i)
        };
        let missing: Vec<u32> = ray
            .iter()
            .filter(|&&w| w & WORD_RESIDENT == 0)
            .filter_map(|&w| index(w))
            .collect();
        if missing.is_empty() {
            continue;
        }
        let needs: Vec<u32> = ray.iter().filter_map(|&w| index(w)).collect();
        for &b in &needs {
            *asked.demand.entry(b).or_insert(0) += 1;
        }
        asked.missing.extend(&missing);
        if asked.first_ray.is_empty() {
            asked.first_ray = needs;
        }
    }
    Ok(asked)
}

/// Notes the slots the last pass read (its stamp) for the LRU; returns the levels they hold as
/// bits.
fn mark_slot_use(paged: &mut super::paged::PagedVolume) -> Result<u32> {
    let pass = paged.pass;
    let used: Vec<u32> = {
        let bytes = paged.slot_use.mapped().ok_or_else(not_mapped)?;
        bytes
            .chunks_exact(4)
            .enumerate()
            .filter(|(_, b)| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) == pass)
            .map(|(s, _)| s as u32)
            .collect()
    };
    let mut levels = 0u32;
    paged.stats.slots_read = used.len();
    for s in used {
        paged.slots.mark_used(s, pass);
        if let Some((level, _)) = paged.slots.brick_in(s).and_then(|b| paged.pages.brick(b)) {
            levels |= 1 << level;
        }
    }
    Ok(levels)
}

/// The scene a paged volume draws for `scene`, and what that changed, each named for the user
/// (`vkvol render` prints them, the viewer's overlay shows them): what the paged passes do not
/// have is drawn the nearest way they do. SPEC 3b's adaptive steps as the lattice they bound
/// (the per-brick walk needs the whole volume's brick tables), pre-integration as the
/// post-classified sum of the same integral, precomputed gradients as gradients on the fly, and
/// in a streamed frame (`streamed`) `integral_error`'s choice as `render.step` (the viewer
/// draws a view at the chosen step once its streamed probes have chosen it).
pub fn paged_form(scene: &Scene, streamed: bool) -> (Scene, Vec<&'static str>) {
    let mut s = scene.clone();
    let mut changed = Vec::new();
    let r = &mut s.render;
    if r.adaptive_error > 0.0 {
        r.adaptive_error = 0.0;
        changed.push("the lattice (no adaptive steps)");
    }
    if r.preintegrated {
        r.preintegrated = false;
        changed.push("post-classified (no pre-integration)");
    }
    if streamed && r.integral_error > 0.0 {
        r.integral_error = 0.0;
        changed.push("render.step (until integral_error's probes choose a step)");
    }
    if let Some(sh) = r.shading.as_mut()
        && sh.gradients == crate::scene::GradientSource::Precomputed
    {
        sh.gradients = crate::scene::GradientSource::OnTheFly;
        changed.push("gradients on the fly (no precomputed gradients)");
    }
    (s, changed)
}

pub(super) fn no_paged() -> Error {
    Error::scene("volume", "no paged volume was uploaded to the renderer")
}

fn not_mapped() -> Error {
    Error::Allocation {
        what: "paging read-back".into(),
        reason: "not host visible".into(),
    }
}
