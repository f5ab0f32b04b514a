//! The renderer's interactive side: a frame recorded into the caller's command buffer that
//! leaves the output target ready for a blit (a window shows it), and readbacks of the target
//! or the sample counts only when asked.
//!
//! The target is single-buffered: whoever blits it must have finished reading it (waited for
//! its frames in flight) before the next [`Renderer::prepare_for_target`], which may replace
//! it, and before the next frame writes it.

use super::dispatch::{Finish, Prepared, no_target};
use super::params;
use super::target::not_counted;
use super::{OutputFormat, Pass, Renderer};
use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::scene::Scene;
use crate::vk::{Cmd, Image, access};

impl Renderer {
    /// Makes a frame of `scene` with the pass its mode selects ready to be recorded into the
    /// RGBA8 target ([`Renderer::cmd_render_to_target`]): uploads its parameters, LUT and
    /// masks (submitting and waiting) and resizes the target. Nothing in flight may still
    /// read the target or those resources.
    ///
    /// With `count_samples` the frame also writes its per-pixel sample counts (for
    /// [`Renderer::cmd_copy_samples`] or [`Renderer::read_samples`]); without, it stores none
    /// and runs faster.
    ///
    /// # Errors
    /// As [`Renderer::render`]; the target keeps its last image on a scene error.
    pub fn prepare_for_target(&mut self, scene: &Scene, count_samples: bool) -> Result<Prepared> {
        self.prepare_for_target_as(scene, count_samples, OutputFormat::Rgba8)
    }

    /// [`Renderer::prepare_for_target`] into a target of `format`: RGBA32F for a frame that a
    /// later pass reads, as the viewer's progressive refinement accumulates them.
    ///
    /// # Errors
    /// As [`Renderer::prepare_for_target`].
    pub fn prepare_for_target_as(
        &mut self,
        scene: &Scene,
        count_samples: bool,
        format: OutputFormat,
    ) -> Result<Prepared> {
        let pass = Pass::for_scene(scene);
        let flags = if count_samples { params::FLAG_COUNT } else { 0 };
        // A frame while the view moves keeps the adaptive stride probed for the scene it moves
        // from; the settled frame (which counts) probes its own camera.
        self.view_moving = !count_samples;
        let prepared = self.prepare(scene, pass, format, flags);
        self.view_moving = false;
        let prepared = prepared?;
        // A viewer draws a scene both ways, without counts while it moves and with them once it
        // settles: the other pipeline is built now too, so the first move never waits for a
        // compile (and which pipelines exist does not depend on when frames were drawn).
        let (name, flags, _) = self.pipelines[prepared.pipeline].0.clone();
        self.pipeline_named(name, flags ^ params::FLAG_COUNT)?;
        Ok(prepared)
    }

    /// Whether the frame last prepared for the target counts its samples.
    pub fn counts_samples(&self) -> bool {
        self.target.as_ref().is_some_and(|t| t.counted)
    }

    /// Records the frame `prepared` into `cmd` (the caller submits it) and leaves the image in
    /// TRANSFER_SRC_OPTIMAL, visible to transfers later in the same command buffer and in later
    /// submissions on the device's queue. `stamp(cmd, 0)` and `stamp(cmd, 1)` are called just
    /// before and after the dispatch, for the caller's timestamps. Returns the target image.
    ///
    /// # Errors
    /// [`Error::Scene`] when nothing was prepared.
    pub fn cmd_render_to_target(
        &self,
        cmd: Cmd<'_>,
        prepared: &Prepared,
        stamp: impl FnMut(Cmd<'_>, u32),
    ) -> Result<&Image> {
        self.cmd_render(cmd, prepared, Finish::ForTransfer, stamp)?;
        let target = self.target.as_ref().ok_or_else(no_target)?;
        Ok(&target.image)
    }

    /// Runs the frame `prepared` (for the target) in one submission of the renderer's own and
    /// waits, leaving the image as [`Renderer::cmd_render_to_target`] does. Returns the image
    /// and the pass's GPU milliseconds.
    ///
    /// # Errors
    /// As [`Renderer::cmd_render_to_target`]; Vulkan errors.
    pub fn render_prepared(&mut self, prepared: &Prepared) -> Result<(&Image, f64)> {
        if prepared.format != OutputFormat::Rgba8 {
            return Err(Error::scene(
                "camera",
                "a frame for the target must be RGBA8",
            ));
        }
        let gpu_ms = self.run(prepared, Finish::ForTransfer)?;
        let target = self.target.as_ref().ok_or_else(no_target)?;
        Ok((&target.image, gpu_ms))
    }

    /// The target image as last rendered (by a frame of [`Renderer::cmd_render_to_target`] that
    /// finished, [`Renderer::render_prepared`], or [`Renderer::render`] in RGBA8), read back to
    /// the host. Submits and waits.
    ///
    /// # Errors
    /// [`Error::Scene`] before any render; Vulkan errors.
    pub fn read_target(&mut self) -> Result<Frame> {
        let target = self.target.as_ref().ok_or_else(no_target)?;
        if target.format != OutputFormat::Rgba8 {
            return Err(Error::scene(
                "camera",
                "the last render was not RGBA8: render into the target first",
            ));
        }
        self.commands.submit_and_wait(|cmd| {
            cmd.copy_image_to_buffer(
                target.image.raw,
                target.image.extent(),
                target.image_readback.raw,
            );
            // The copy must finish before the host maps and reads the buffer.
            cmd.memory_barrier(access::TRANSFER_WRITE, access::HOST_READ);
            Ok(())
        })?;
        target.frame()
    }

    /// Records a copy of the per-pixel sample counts to their host buffer into `cmd`, after a
    /// frame recorded by [`Renderer::cmd_render_to_target`] (whose barrier makes the counts
    /// visible to it). Once that submission finished, [`Renderer::samples_read_back`] sums them.
    ///
    /// # Errors
    /// [`Error::Scene`] before any render, or when that frame did not count its samples.
    pub fn cmd_copy_samples(&self, cmd: Cmd<'_>) -> Result<()> {
        let target = self.target.as_ref().ok_or_else(no_target)?;
        if !target.counted {
            return Err(not_counted());
        }
        cmd.copy_buffer(&target.counts, &target.counts_readback);
        // The copy must finish before the host maps and reads the buffer.
        cmd.memory_barrier(access::TRANSFER_WRITE, access::HOST_READ);
        Ok(())
    }

    /// The samples counted by the copy [`Renderer::cmd_copy_samples`] recorded, over all pixels;
    /// the caller waited for its submission.
    ///
    /// # Errors
    /// [`Error::Scene`] before any render, or when that frame did not count its samples.
    pub fn samples_read_back(&self) -> Result<u64> {
        self.target.as_ref().ok_or_else(no_target)?.samples()
    }

    /// The samples the last render took, over all pixels: copies the per-pixel counts to the
    /// host and sums them. Submits and waits, so an interactive caller does it rarely.
    ///
    /// # Errors
    /// [`Error::Scene`] before any render, or when it did not count its samples; Vulkan errors.
    pub fn read_samples(&mut self) -> Result<u64> {
        self.commands
            .submit_and_wait(|cmd| self.cmd_copy_samples(cmd))?;
        self.samples_read_back()
    }
}
