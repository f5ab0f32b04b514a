//! Rendering a frame: parameters, poisoning the output, the dispatch between two timestamps,
//! and copying results to the host.

use ash::vk;

use super::params::{self, Params};
use super::target::Target;
use super::{OutputFormat, Pass, Rendered, Renderer, Timing, Variant, interactive};
use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::scene::Scene;
use crate::vk::{access, cmd_bind_compute, cmd_dispatch, cmd_image_barrier, cmd_memory_barrier};

/// Skipping starts to pay once more than this fraction of the bricks is empty (measured: docs/perf.md).
const MIN_EMPTY: f64 = 0.0;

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
        let variant = self.prepare(scene, pass, format, 0)?;
        let gpu_ms = self.run(pass, variant, format, Finish::ReadBack)?;
        let target = self.target.as_ref().ok_or_else(no_target)?;
        let samples = target.counts()?.iter().map(|&c| u64::from(c)).sum();
        Ok(Rendered {
            frame: target.frame()?,
            samples,
            gpu_ms,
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
        let variant = self.prepare(scene, Pass::Iso, format, params::FLAG_ISO_DEPTH)?;
        self.run(Pass::Iso, variant, format, Finish::ReadBack)?;
        self.target.as_ref().ok_or_else(no_target)?.frame()
    }

    /// Runs `pass` `warmup + repeats` times and returns the GPU time of the last `repeats`.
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
        let variant = self.prepare(scene, pass, format, 0)?;
        for _ in 0..warmup {
            self.run(pass, variant, format, Finish::Nothing)?;
        }
        let mut ms = Vec::with_capacity(repeats);
        for i in 0..repeats {
            let finish = if i + 1 == repeats {
                Finish::ReadBack
            } else {
                Finish::Nothing
            };
            ms.push(self.run(pass, variant, format, finish)?);
        }
        let target = self.target.as_ref().ok_or_else(no_target)?;
        let samples = target.counts()?.iter().map(|&c| u64::from(c)).sum();
        Ok(Timing { ms, samples })
    }

    /// Uploads the LUT, the empty-brick mask and the parameters (with `extra_flags` set) for
    /// `pass`, and makes sure a target of the right size exists.
    pub(super) fn prepare(
        &mut self,
        scene: &Scene,
        pass: Pass,
        format: OutputFormat,
        extra_flags: u32,
    ) -> Result<Variant> {
        let variant = Variant::for_scene(scene, pass);
        if variant.shade == Some(super::ShadePath::Volume) {
            // Before the parameters: the builder writes its own into the same buffer.
            self.ensure_gradients()?;
        }
        let volume = self
            .volume
            .as_ref()
            .ok_or_else(|| Error::scene("volume", "no volume was uploaded to the renderer"))?;
        let mut params = Params::new(scene, volume.dims, volume.extent);
        params.flags |= extra_flags;
        self.update_lut(scene)?;
        let empty_fraction = self.update_mask(scene, pass)?;
        // With few empty bricks the brick tests cost more than they save (docs/perf.md).
        // MIP also skips bricks that cannot beat a ray's running maximum, but that alone did
        // not pay for the brick walk on VisMale (docs/perf.md §5): it walks only where some
        // bricks are empty, as the other passes do.
        if scene.render.empty_space_skipping && pass.skips() && empty_fraction > MIN_EMPTY {
            params.flags |= params::FLAG_SKIP;
        }
        // Adaptive steps walk the bricks too: the walk is what reads their variation.
        if pass == Pass::Dvr && scene.render.adaptive_error > 0.0 {
            params.flags |= params::FLAG_SKIP | params::FLAG_ADAPTIVE;
        }
        self.params.write(bytemuck::bytes_of(&params))?;
        if pass == Pass::DvrPreint {
            self.update_preint(scene)?;
        }
        let (w, h) = (scene.camera.width, scene.camera.height);
        let fits = self
            .target
            .as_ref()
            .is_some_and(|t| (t.width, t.height, t.format) == (w, h, format));
        if !fits {
            // The old target goes first: no frame is in flight (every run is waited on).
            self.target = None;
            let target = Target::new(&self.device, w, h, format)?;
            self.set.write_image(
                3,
                vk::DescriptorType::STORAGE_IMAGE,
                target.image.view,
                vk::ImageLayout::GENERAL,
            );
            self.set
                .write_buffer(4, vk::DescriptorType::STORAGE_BUFFER, target.counts.raw);
            self.target = Some(target);
        }
        Ok(variant)
    }

    /// Records and runs one frame of `pass`: poison the output, dispatch between two
    /// timestamps, then what `finish` asks. Returns the GPU milliseconds.
    pub(super) fn run(
        &mut self,
        pass: Pass,
        variant: Variant,
        format: OutputFormat,
        finish: Finish,
    ) -> Result<f64> {
        let pipeline = self.pipeline(pass, variant, format)?;
        let (pipeline, layout) = (pipeline.raw, pipeline.layout);
        let target = self.target.as_ref().ok_or_else(no_target)?;
        let set = self.set.raw;
        let timestamps = &self.timestamps;
        let [wx, wy, _] = params::WORKGROUP_SIZE;
        let groups = (target.width.div_ceil(wx), target.height.div_ceil(wy));
        self.commands.submit_and_wait(|dev, cmd| {
            timestamps.cmd_reset(dev, cmd);
            cmd_poison(dev, cmd, target);
            cmd_bind_compute(dev, cmd, pipeline, layout, set);
            // BOTTOM_OF_PIPE: written once everything before (the poisoning) has finished.
            timestamps.cmd_write(dev, cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, 0);
            cmd_dispatch(dev, cmd, [groups.0, groups.1, 1]);
            timestamps.cmd_write(dev, cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, 1);
            match finish {
                Finish::Nothing => {}
                Finish::ReadBack => cmd_read_back(dev, cmd, target),
                Finish::ForTransfer => interactive::cmd_ready_for_transfer(dev, cmd, target),
            }
            Ok(())
        })?;
        Ok(self.timestamps.read_intervals_ms(2)?[0])
    }
}

/// What a run does after the dispatch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Finish {
    /// Nothing: the image stays in GENERAL (timing runs).
    Nothing,
    /// Copy the image and counts to their host buffers.
    ReadBack,
    /// Leave the image in TRANSFER_SRC_OPTIMAL for a later blit or copy, in another submission.
    ForTransfer,
}

pub(super) fn no_target() -> Error {
    Error::scene("camera", "no output target (render was not prepared)")
}

/// Fills the output with a value no pass writes (NaN, or magenta with alpha 0.5 in RGBA8) and
/// the counts with u32::MAX, so a pass that writes nothing fails every comparison.
fn cmd_poison(dev: &ash::Device, cmd: vk::CommandBuffer, target: &Target) {
    // The previous frame's contents are discarded; its reads finished before the fence.
    cmd_image_barrier(
        dev,
        cmd,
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
    let clear = vk::ClearColorValue { float32: poison };
    // SAFETY: recording; the image is in TRANSFER_DST_OPTIMAL and the buffer is live.
    unsafe {
        dev.cmd_clear_color_image(
            cmd,
            target.image.raw,
            vk::ImageLayout::TRANSFER_DST_OPTIMAL,
            &clear,
            &[crate::vk::color_range()],
        );
        dev.cmd_fill_buffer(cmd, target.counts.raw, 0, vk::WHOLE_SIZE, u32::MAX);
    }
    // The poison must land before the pass writes the image (WAW) and the counts.
    cmd_image_barrier(
        dev,
        cmd,
        target.image.raw,
        (
            vk::ImageLayout::TRANSFER_DST_OPTIMAL,
            vk::ImageLayout::GENERAL,
        ),
        access::TRANSFER_WRITE,
        access::COMPUTE_WRITE,
    );
    cmd_memory_barrier(dev, cmd, access::TRANSFER_WRITE, access::COMPUTE_WRITE);
}

/// Copies the output image and counts to their host-visible buffers.
fn cmd_read_back(dev: &ash::Device, cmd: vk::CommandBuffer, target: &Target) {
    // The pass's writes must finish before the copies read them.
    interactive::cmd_ready_for_transfer(dev, cmd, target);
    let region = vk::BufferImageCopy::default()
        .image_subresource(vk::ImageSubresourceLayers {
            aspect_mask: vk::ImageAspectFlags::COLOR,
            mip_level: 0,
            base_array_layer: 0,
            layer_count: 1,
        })
        .image_extent(target.image.extent());
    let whole = vk::BufferCopy::default().size(target.counts.size);
    // SAFETY: recording; sizes match the image and counts exactly.
    unsafe {
        dev.cmd_copy_image_to_buffer(
            cmd,
            target.image.raw,
            vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
            target.image_readback.raw,
            &[region],
        );
        dev.cmd_copy_buffer(cmd, target.counts.raw, target.counts_readback.raw, &[whole]);
    }
    // The copies must finish before the host maps and reads the buffers.
    cmd_memory_barrier(dev, cmd, access::TRANSFER_WRITE, access::HOST_READ);
}
