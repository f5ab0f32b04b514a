//! Rendering a frame: parameters ([`Renderer::prepare`]), then the frame's commands
//! ([`Renderer::cmd_render`]: poisoning the output, the dispatch between two timestamps, what
//! comes after), recorded into a command buffer the caller owns. The headless renderer records
//! one frame into its own buffer and submits it once ([`Renderer::run`]).

use super::params::{self, Params};
use super::skipping::AdaptivePolicy;
use super::stride;
use super::target::Target;
use super::{OutputFormat, Pass, Rendered, Renderer, Timing};
use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::scene::Scene;
use crate::vk::{Cmd, access, raw as vk};

/// A frame [`Renderer::prepare`] made ready: which pipeline [`Renderer::cmd_render`] binds and
/// how many workgroups it dispatches. Valid until the next `prepare` (which may replace the
/// target).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Prepared {
    /// Index into the renderer's pipelines (which only grow).
    pub(super) pipeline: usize,
    /// Whether the frame writes its sample counts (`FLAG_COUNT`).
    counts: bool,
    groups: [u32; 3],
    /// The format of the target the frame writes.
    pub format: OutputFormat,
}

/// The steps a users' decision (`Renderer::stride_choice`) stands for.
fn steps_of(choice: Option<f64>) -> stride::Steps {
    match choice {
        None => stride::Steps::Bricks,
        Some(k) if k > 1.0 => stride::Steps::Stride(k),
        Some(_) => stride::Steps::Lattice,
    }
}

/// Whether `a` and `b` differ in their camera at most.
pub fn same_but_camera(a: &Scene, b: &Scene) -> bool {
    let mut a = a.clone();
    a.camera = b.camera.clone();
    a == *b
}

/// MIP walks its runs (judging each brick against the running maximum) only where more than
/// this fraction of the bricks are empty cavities, which skipping at a ray's ends cannot remove
/// (docs/perf.md §12: the teapot's 3.5% walks 4% faster; Lobster, Engine, brain, Daisy and
/// aneurism, none or 0.15%, run 2-14% faster skipping at the ends only).
const MIN_ENCLOSED_MIP: f64 = 0.01;

/// Whether `pass` walks every run through the brick grid (`FLAG_SKIP`) rather than skipping
/// the empty bricks at a ray's two ends only (`FLAG_SKIP_ENTRY`, `occupied_span` in
/// `glsl/common.glsl`). DVR never walks on the lattice: since its lanes read on together
/// through samples that add nothing (the vote, docs/perf.md §9), a walk costs more than the
/// samples it leaves out, on every scene measured (docs/perf.md §12: Engine, Daisy, Lobster,
/// aneurism, brain, dti-b0 and the teapot 4-13% faster at the ends only, the rest even).
/// Pre-integration neither (it has no vote, but walking was no faster on Engine, Lobster and
/// aneurism at 512²: docs/studies/README.md, issue 28's fourth round). MIP
/// walks where cavities make it pay; iso walks wherever a brick is empty (it stops at its first
/// hit).
fn walks(pass: Pass, mask: &super::upload::MaskStats) -> bool {
    match pass {
        Pass::Dvr | Pass::DvrPreint => false,
        Pass::Mip => mask.enclosed_fraction > MIN_ENCLOSED_MIP,
        _ => true,
    }
}

/// DVR's lanes vote to read on together through samples that add nothing only where more than
/// this fraction of the non-empty bricks holds such a density (docs/perf.md §9): elsewhere the
/// vote would cost each sample more than it saves.
const MIN_CLEAR: f64 = 0.5;

impl Renderer {
    /// Renders `scene` with the pass its mode selects.
    ///
    /// # Errors
    /// [`Error::Scene`] without an uploaded volume; Vulkan and
    /// allocation errors.
    pub fn render(&mut self, scene: &Scene, format: OutputFormat) -> Result<Rendered> {
        let pass = Pass::for_scene(scene);
        self.render_pass(scene, pass, format)
    }

    /// Renders `scene` with `pass` and reads the image and sample counts back.
    ///
    /// # Errors
    /// As [`Renderer::render`].
    pub fn render_pass(
        &mut self,
        scene: &Scene,
        pass: Pass,
        format: OutputFormat,
    ) -> Result<Rendered> {
        let prepared = self.prepare(scene, pass, format, params::FLAG_COUNT)?;
        let gpu_ms = self.run(&prepared, Finish::ReadBack)?;
        let target = self.target.as_ref().ok_or_else(no_target)?;
        let samples = target.samples()?;
        Ok(Rendered {
            frame: target.frame()?,
            samples,
            gpu_ms,
            flags: self.pipelines[prepared.pipeline].0.1,
        })
    }

    /// The isosurface pass's hits instead of its colours, for tests: each pixel is
    /// `(t_hit, d_hit, 0, 1)` (world distance and density at the refined hit), or the background
    /// with alpha 0 where the ray hits nothing. RGBA32F, so `t` is not clamped.
    ///
    /// # Errors
    /// As [`Renderer::render`].
    pub fn render_iso_hits(&mut self, scene: &Scene) -> Result<Frame> {
        let format = OutputFormat::Rgba32f;
        let prepared = self.prepare(scene, Pass::Iso, format, params::FLAG_ISO_DEPTH)?;
        self.run(&prepared, Finish::ReadBack)?;
        self.target.as_ref().ok_or_else(no_target)?.frame()
    }

    /// Runs `pass` `warmup + repeats` times and returns the GPU time of the last `repeats`,
    /// frames as the viewer draws them (no sample counts), and the samples of one more frame
    /// that counts them, not timed.
    ///
    /// # Errors
    /// As [`Renderer::render`].
    pub fn time_pass(
        &mut self,
        scene: &Scene,
        pass: Pass,
        warmup: usize,
        repeats: usize,
    ) -> Result<Timing> {
        let format = OutputFormat::Rgba8;
        let prepared = self.prepare(scene, pass, format, 0)?;
        for _ in 0..warmup {
            self.run(&prepared, Finish::Nothing)?;
        }
        let ms = (0..repeats)
            .map(|_| self.run(&prepared, Finish::Nothing))
            .collect::<Result<Vec<_>>>()?;
        let counted = self.prepare(scene, pass, format, params::FLAG_COUNT)?;
        self.run(&counted, Finish::ReadBack)?;
        let samples = self.target.as_ref().ok_or_else(no_target)?.samples()?;
        Ok(Timing { ms, samples })
    }

    /// Whether adaptive steps can pay for `scene` over the uploaded volume
    /// ([`super::skipping::adaptive_pays`]), as the users' policy judges when it renders DVR.
    ///
    /// # Errors
    /// Upload errors of the LUT.
    pub fn adaptive_pays(&mut self, scene: &Scene) -> Result<bool> {
        self.update_lut(scene)?;
        Ok(self.update_mask(scene, Pass::Dvr)?.adaptive_pays)
    }

    /// The stride users' adaptive steps take on `scene` ([`stride::choose`], on probes this
    /// renderer draws): 1 where the lattice is kept, or where the per-brick scheme runs
    /// ([`Renderer::adaptive_pays`]) or the policy forces it.
    ///
    /// # Errors
    /// As [`Renderer::render`].
    pub fn adaptive_stride(&mut self, scene: &Scene) -> Result<f64> {
        Ok(match self.adaptive_steps(scene)? {
            stride::Steps::Stride(k) => k,
            _ => 1.0,
        })
    }

    /// Which adaptive steps users get on `scene` under users' policy (probing it if no frame
    /// did): the lattice where it asks for none.
    ///
    /// # Errors
    /// As [`Renderer::render`].
    pub fn adaptive_steps(&mut self, scene: &Scene) -> Result<stride::Steps> {
        if !stride::applies(scene) || self.adaptive_policy != AdaptivePolicy::WherePays {
            return Ok(stride::Steps::Lattice);
        }
        Ok(steps_of(self.users_stride(scene)?))
    }

    /// The adaptive steps decided last, for the scene they were probed on (a viewer's moving
    /// frames take them for any camera on it), without probing: `None` before any.
    pub fn last_adaptive_steps(&self) -> Option<(&Scene, stride::Steps)> {
        self.stride_choice
            .as_ref()
            .map(|(scene, choice)| (scene, steps_of(*choice)))
    }

    /// The lattice scene a frame of `scene` draws where users' adaptive steps are not the
    /// per-brick scheme: at the stride the probes accept, or the lattice itself. `None`: the
    /// scene as it is (it asks for no adaptive steps, or the per-brick scheme runs).
    fn users_lattice(&mut self, scene: &Scene, pass: Pass) -> Result<Option<Scene>> {
        if scene.render.adaptive_error <= 0.0 {
            return Ok(None);
        }
        if pass != Pass::Dvr {
            return Ok(Some(stride::strided(scene, 1.0)));
        }
        if self.adaptive_policy == AdaptivePolicy::Always {
            return Ok(None);
        }
        Ok(self
            .users_stride(scene)?
            .map(|stride| stride::strided(scene, stride)))
    }

    /// Users' adaptive steps on the DVR scene `scene`: `None` where the per-brick scheme pays,
    /// else the stride (1: the lattice). Remembered for the last scene asked, so its frames
    /// probe once; while the view moves, for every camera on that scene.
    fn users_stride(&mut self, scene: &Scene) -> Result<Option<f64>> {
        if let Some((last, choice)) = &self.stride_choice
            && (last == scene || (self.view_moving && same_but_camera(last, scene)))
        {
            return Ok(*choice);
        }
        // Whether the per-brick scheme pays does not depend on the camera (its bricks' bounds
        // do not): a new view of the last scene skips rebuilding them to ask.
        let pays = match &self.stride_choice {
            Some((last, choice)) if same_but_camera(last, scene) => choice.is_none(),
            _ => {
                self.update_lut(scene)?;
                self.update_mask(scene, Pass::Dvr)?.adaptive_pays
            }
        };
        let choice = if pays {
            None
        } else {
            self.swap_probe_target();
            let stride = stride::choose(scene, |probe| {
                let prepared = self.prepare(probe, Pass::Dvr, OutputFormat::Rgba8, 0)?;
                self.run(&prepared, Finish::ReadBack)?;
                self.target.as_ref().ok_or_else(no_target)?.frame()
            });
            self.swap_probe_target();
            Some(stride?)
        };
        self.stride_choice = Some((scene.clone(), choice));
        Ok(choice)
    }

    /// Swaps the frame's target and the probes', and points the output bindings at the one
    /// now in `target` (`prepare` points them only at a target it makes).
    pub(super) fn swap_probe_target(&mut self) {
        std::mem::swap(&mut self.target, &mut self.probe_target);
        if let Some(target) = &self.target {
            self.bind_target(target);
        }
    }

    /// Points the output bindings (3, 4) at `target`.
    /// Makes the output target `w` x `h` of `format`, replacing (and rebinding) one that is
    /// not; the old one goes first: no frame is in flight (every run is waited on).
    pub(super) fn ensure_target(&mut self, w: u32, h: u32, format: OutputFormat) -> Result<()> {
        let fits = self
            .target
            .as_ref()
            .is_some_and(|t| (t.width, t.height, t.format) == (w, h, format));
        if !fits {
            self.target = None;
            let target = Target::new(&self.device, w, h, format)?;
            self.bind_target(&target);
            self.target = Some(target);
        }
        Ok(())
    }

    pub(super) fn bind_target(&self, target: &Target) {
        self.set.write_image(
            3,
            vk::DescriptorType::STORAGE_IMAGE,
            target.image.view,
            vk::ImageLayout::GENERAL,
        );
        self.set
            .write_buffer(4, vk::DescriptorType::STORAGE_BUFFER, target.counts.raw);
    }

    /// Uploads the LUT, the empty-brick mask and the parameters (with `extra_flags` set) for
    /// `pass`, builds its pipeline on first use, and makes sure a target of the right size
    /// exists. Submits and waits for its uploads, and replaces the target: nothing in flight may
    /// read the target, LUT, parameters or masks (the viewer waits for its frames first).
    pub(super) fn prepare(
        &mut self,
        scene: &Scene,
        pass: Pass,
        format: OutputFormat,
        extra_flags: u32,
    ) -> Result<Prepared> {
        let layout = self.volume.as_ref().ok_or_else(no_volume)?.layout;
        if scene.render.lod_policy() != crate::policy::lod::Lod::Fixed(0) {
            return Err(Error::scene(
                "render.lod",
                "levels other than 0 are read from a paged volume (`--paged`); this volume is                  held whole",
            ));
        }
        self.update_lut(scene)?;
        // Steps against the integral (SPEC §3c): the steps its probes chose, drawn as chosen
        // (a per-brick budget there runs the per-brick walk). Elsewhere, where the per-brick
        // scheme does not run, the stride its probes accept (SPEC §3b; `stride.rs`), else the
        // lattice: the `adaptive_error = 0` image.
        let chosen = self.integral_scene(scene)?;
        let lattice = match chosen {
            Some(_) => None,
            None => self.users_lattice(scene, pass)?,
        };
        let scene = chosen.as_ref().or(lattice.as_ref()).unwrap_or(scene);
        let mask = self.update_mask(scene, pass)?;
        let variant = super::Variant::for_scene(scene, pass, layout);
        if variant.shade == Some(super::ShadePath::Volume) {
            // Before the parameters: the builder writes its own into the same buffer.
            self.ensure_gradients()?;
        }
        let volume = self.volume.as_ref().ok_or_else(no_volume)?;
        // update_lut above baked it.
        let lut = self.lut_baked.as_ref().ok_or_else(|| {
            Error::scene(
                "transfer_function",
                "the LUT was not uploaded to the renderer",
            )
        })?;
        let mut params = Params::new(scene, volume.shape(), lut);
        params.set_frame_offset(self.frame_offset);
        params.flags |= extra_flags;
        let empty_fraction = mask.empty_fraction;
        if pass == Pass::Dvr && scene.render.adaptive_error > 0.0 {
            // Adaptive steps walk every brick, skipping or not: the walk reads their variation.
            params.flags |= params::FLAG_SKIP | params::FLAG_ADAPTIVE;
            if crate::scene::steps::regions(scene) {
                params.flags |= params::FLAG_REGIONS;
            }
        } else if scene.render.empty_space_skipping && pass.skips() && empty_fraction > 0.0 {
            // Walking every run pays only where `walks` says; elsewhere DVR and MIP skip the
            // empty bricks at a ray's two ends only (one walk each, no runs).
            if walks(pass, &mask) {
                params.flags |= params::FLAG_SKIP;
            } else if matches!(pass, Pass::Dvr | Pass::Mip | Pass::DvrPreint) {
                params.flags |= params::FLAG_SKIP_ENTRY;
            }
        }
        let cells_fit = |sh: &crate::scene::Shading| {
            sh.gradients == crate::scene::GradientSource::OnTheFly
                && params::cell_gradient_fits(
                    sh.gradient_h.unwrap_or(scene.iso.gradient_h),
                    volume.dims,
                )
        };
        if pass == Pass::Dvr
            && layout == super::VolumeLayout::Corners
            && scene.render.shading.as_ref().is_some_and(cells_fit)
        {
            params.flags |= params::FLAG_CELL_GRADIENT;
        }
        if variant.shade == Some(super::ShadePath::Volume)
            && params::density_in_gradients(volume.voxel_bits)
        {
            params.flags |= params::FLAG_GRADIENT_DENSITY;
        }
        if pass == Pass::Dvr && self.vote_policy.votes(mask.clear_fraction > MIN_CLEAR) {
            params.flags |= params::FLAG_CLEAR;
        }
        self.params.write(bytemuck::bytes_of(&params))?;
        if pass == Pass::DvrPreint {
            self.update_preint(scene)?;
        }
        let (w, h) = (scene.camera.width, scene.camera.height);
        self.ensure_target(w, h, format)?;
        let counts = params.flags & params::FLAG_COUNT != 0;
        if let Some(target) = self.target.as_mut() {
            target.counted = counts;
        }
        let pipeline = self.pipeline_index(pass, variant, format, params.flags)?;
        let [wx, wy, _] = params::WORKGROUP_SIZE;
        Ok(Prepared {
            pipeline,
            counts,
            groups: [w.div_ceil(wx), h.div_ceil(wy), 1],
            format,
        })
    }

    /// Records one frame of `prepared` into `cmd`, a command buffer the caller owns and submits:
    /// poison the output, bind, `stamp(cmd, 0)`, dispatch, `stamp(cmd, 1)`, then what `finish`
    /// asks, with the barriers each step needs. `stamp` writes the caller's timestamps (or
    /// nothing).
    ///
    /// # Errors
    /// [`Error::Scene`] when nothing was prepared.
    pub fn cmd_render(
        &self,
        cmd: Cmd<'_>,
        prepared: &Prepared,
        finish: Finish,
        mut stamp: impl FnMut(Cmd<'_>, u32),
    ) -> Result<()> {
        let target = self.target.as_ref().ok_or_else(no_target)?;
        let pipeline = &self.pipelines[prepared.pipeline].1;
        cmd_poison(cmd, target, prepared.counts);
        cmd.bind_compute(pipeline, &self.set);
        stamp(cmd, 0);
        cmd.dispatch(prepared.groups);
        stamp(cmd, 1);
        match finish {
            Finish::Nothing => {}
            Finish::ReadBack => cmd_read_back(cmd, target),
            Finish::ForTransfer => target.cmd_ready_for_transfer(cmd),
        }
        Ok(())
    }

    /// Records one frame of `prepared` into the renderer's own command buffer, submits it once
    /// and waits. Returns the pass's GPU milliseconds.
    pub(super) fn run(&self, prepared: &Prepared, finish: Finish) -> Result<f64> {
        let timestamps = &self.timestamps;
        self.commands.submit_and_wait(|cmd| {
            cmd.reset_timestamps(timestamps);
            // BOTTOM_OF_PIPE: written once everything before (the poisoning) has finished.
            self.cmd_render(cmd, prepared, finish, |cmd, i| {
                cmd.write_timestamp(timestamps, vk::PipelineStageFlags::BOTTOM_OF_PIPE, i)
            })
        })?;
        Ok(self.timestamps.read_intervals_ms(2)?[0])
    }
}

/// What a frame does after the dispatch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Finish {
    /// Nothing: the image stays in GENERAL (timing runs).
    Nothing,
    /// Copy the image and counts to their host buffers.
    ReadBack,
    /// Leave the image in TRANSFER_SRC_OPTIMAL for a later blit or copy, in another submission.
    ForTransfer,
}

fn no_volume() -> Error {
    Error::scene("volume", "no volume was uploaded to the renderer")
}

pub(super) fn no_target() -> Error {
    Error::scene("camera", "no output target (render was not prepared)")
}

/// Fills the output with a value no pass writes (NaN, or magenta with alpha 0.5 in RGBA8) and,
/// for a frame that counts, the counts with u32::MAX, so a pass that writes nothing fails every
/// comparison.
pub(super) fn cmd_poison(cmd: Cmd<'_>, target: &Target, counts: bool) {
    // The previous frame's contents are discarded; its reads finished before the fence (or,
    // in the viewer, before `prepare` waited for the frames in flight).
    cmd.image_barrier(
        target.image.raw,
        (
            vk::ImageLayout::UNDEFINED,
            vk::ImageLayout::TRANSFER_DST_OPTIMAL,
        ),
        access::NONE,
        access::TRANSFER_WRITE,
    );
    let poison = match target.format {
        OutputFormat::Rgba8 => [1.0, 0.0, 1.0, 0.5],
        OutputFormat::Rgba32f => [f32::NAN; 4],
    };
    cmd.clear_image(target.image.raw, poison);
    if counts {
        cmd.fill_buffer(&target.counts, u32::MAX);
    }
    // The poison must land before the pass writes the image (WAW) and the counts.
    cmd.image_barrier(
        target.image.raw,
        (
            vk::ImageLayout::TRANSFER_DST_OPTIMAL,
            vk::ImageLayout::GENERAL,
        ),
        access::TRANSFER_WRITE,
        access::COMPUTE_WRITE,
    );
    cmd.memory_barrier(access::TRANSFER_WRITE, access::COMPUTE_WRITE);
}

/// Copies the output image and counts to their host-visible buffers.
pub(super) fn cmd_read_back(cmd: Cmd<'_>, target: &Target) {
    // The pass's writes must finish before the copies read them.
    target.cmd_ready_for_transfer(cmd);
    cmd.copy_image_to_buffer(
        target.image.raw,
        target.image.extent(),
        target.image_readback.raw,
    );
    cmd.copy_buffer(&target.counts, &target.counts_readback);
    // The copies must finish before the host maps and reads the buffers.
    cmd.memory_barrier(access::TRANSFER_WRITE, access::HOST_READ);
}
