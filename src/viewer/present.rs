//! The window's GPU side. A frame is one command buffer, submitted once: (when the scene
//! changed) the ray march into the renderer's target, a blit of the target onto the acquired
//! swapchain image, the overlay on top; then present. The CPU goes on to the next frame (egui,
//! input) while the GPU works and the image is presented.
//!
//! Lifetimes, in one place:
//! - Two frames in flight ([`Frames`]); each waits for its own fence before reuse.
//! - The renderer's target is single-buffered: [`Gpu::render`] waits for the frames in flight
//!   (which blit the old image) before it uploads the new frame's parameters, LUT and masks
//!   and maybe replaces the target; the ray march is then recorded at the head of the next
//!   frame. One target per frame in flight would not buy overlap: the queue runs one frame after
//!   the other, so the next march cannot start before the previous frame's blit anyway, and the
//!   parameters, LUT and masks it reads would need a copy per frame too. What the wait costs is
//!   that the CPU's uploads for a march do not overlap the previous frame's GPU work.
//! - The swapchain is recreated (resize, out of date, suboptimal) after a device wait-idle, so
//!   the old one and its views drop with nothing in flight. A zero-sized (minimized) window has
//!   no swapchain and draws nothing.
//! - egui texture changes wait for the frames in flight first (see [`Overlay`]).
//! - Progressive refinement ([`super::refine`]): a refinement frame marches into the renderer's
//!   target (RGBA32F then) and the [`Accumulator`] adds it to its mean in the same command
//!   buffer; the window blits the mean. [`Gpu::render_accumulated`] waits for the frames in
//!   flight before it rewrites the accumulator's descriptors or resizes its images, as
//!   [`Gpu::render`] does for the renderer's.
//! - Field order is drop order, and `Drop` waits for idle before any field goes.

use std::sync::Arc;

use egui::{ClippedPrimitive, TexturesDelta};
use raw_window_handle::{HasDisplayHandle, HasWindowHandle};

use super::overlay::Overlay;
use super::refine::Accumulator;
use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::render::stride::Steps;
use crate::render::{OutputFormat, Prepared, Renderer};
use crate::scene::Scene;
use crate::scene::jitter::FrameOffset;
use crate::vk::{
    Acquired, Buffer, BufferDesc, Device, DeviceDesc, FrameTimes, Frames, MemoryLocation,
    Presented, Stamp, Surface, Swapchain, access, cmd_begin_rendering, cmd_end_rendering,
    raw as vk,
};
use crate::volume::Volume;

/// Frames the CPU may record ahead of the GPU.
pub const FRAMES_IN_FLIGHT: usize = 2;

/// How the target reaches the swapchain image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TransferPath {
    /// `vkCmdBlitImage` (scales and converts RGBA to BGRA) with this filter.
    Blit(vk::Filter),
    /// `vkCmdCopyImage`: same format, no scaling (the fallback without blit support).
    Copy,
}

/// Whether the target can be blitted (or at least copied) onto swapchain images of `dst`.
///
/// # Errors
/// [`Error::MissingFeature`] when neither works.
pub fn transfer_path(device: &Device, src: vk::Format, dst: vk::Format) -> Result<TransferPath> {
    let (have_src, have_dst) = (device.format_features(src), device.format_features(dst));
    if have_src.contains(vk::FormatFeatureFlags::BLIT_SRC)
        && have_dst.contains(vk::FormatFeatureFlags::BLIT_DST)
    {
        let linear = have_src.contains(vk::FormatFeatureFlags::SAMPLED_IMAGE_FILTER_LINEAR);
        Ok(TransferPath::Blit(if linear {
            vk::Filter::LINEAR
        } else {
            vk::Filter::NEAREST
        }))
    } else if src == dst {
        Ok(TransferPath::Copy)
    } else {
        Err(Error::MissingFeature {
            device: device.info.name.clone(),
            feature: format!("blits from {src:?} to the swapchain's {dst:?}, or equal formats"),
        })
    }
}

/// What a draw call did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Drawn {
    /// A frame was presented.
    Presented,
    /// The window has no area: nothing drawn.
    Skipped,
    /// The swapchain went out of date before drawing: draw again (it is recreated then).
    Retry,
}

/// What the overlay draws this frame.
pub struct OverlayFrame<'a> {
    /// egui's tessellated output.
    pub primitives: &'a [ClippedPrimitive],
    /// Physical pixels per egui point.
    pub pixels_per_point: f32,
    /// Texture changes, applied (and emptied) before drawing.
    pub textures: &'a mut TexturesDelta,
}

/// What the most recently finished frame measured, per pass.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ViewTimes {
    /// GPU ms of the ray march, when that frame had one (timestamps).
    pub march_ms: Option<f64>,
    /// CPU ms from that frame's submission until a fence wait saw it finished, when it had a
    /// ray march: an upper bound of the frame's GPU time.
    pub march_frame_fence_ms: Option<f64>,
    /// GPU ms of the blit (including the wait for the swapchain image).
    pub blit_ms: Option<f64>,
    /// GPU ms of the overlay.
    pub overlay_ms: Option<f64>,
}

impl ViewTimes {
    fn from_frame(t: &FrameTimes) -> ViewTimes {
        let march_ms = t.between_ms(Stamp::Start, Stamp::AfterPass);
        let before_blit = if march_ms.is_some() {
            Stamp::AfterPass
        } else {
            Stamp::Start
        };
        ViewTimes {
            march_ms,
            march_frame_fence_ms: march_ms.and(t.submit_to_fence_ms),
            blit_ms: t.between_ms(before_blit, Stamp::AfterTransfer),
            overlay_ms: t.between_ms(Stamp::AfterTransfer, Stamp::AfterOverlay),
        }
    }
}

/// The device, renderer, swapchain, frames and overlay of one window.
///
/// Field order is drop order: the overlay (egui's renderer, which holds a cloned device
/// handle) first, the surface after its swapchain, the device root last.
pub struct Gpu {
    overlay: Overlay,
    /// Progressive refinement's pass and images ([`super::refine`]), made on first use.
    accumulator: Option<Accumulator>,
    capture: Option<Buffer>,
    frames: Frames,
    swapchain: Option<Swapchain>,
    surface: Surface,
    renderer: Renderer,
    device: Arc<Device>,
    transfer: TransferPath,
    needs_recreate: bool,
    requested: (u32, u32),
    /// The last rendered target image (owned by the renderer) and its size.
    target: Option<(vk::Image, vk::Extent2D)>,
    /// A ray march prepared by [`Gpu::render`], recorded at the head of the next frame, and
    /// whether that frame also copies its sample counts to the host.
    pending: Option<(Prepared, bool)>,
    /// The refinement frame the pending march is (its index in the mean), if it is one.
    pending_index: Option<u32>,
    /// The refinement frame last submitted, whose change is read once it finished.
    accumulated: Option<u32>,
    /// Whether the target shown is the accumulator's mean (not the renderer's target).
    showing_mean: bool,
    /// Frames submitted since the one that copied sample counts (`None`: no copy in flight).
    counts_age: Option<usize>,
    /// The samples of the last march that copied its counts, once its frame finished.
    pub samples: Option<u64>,
    /// What the most recently finished frame measured.
    pub times: ViewTimes,
}

impl Gpu {
    /// Opens a device that can present to `window`, with the renderer, a swapchain of the
    /// window's size, frames in flight and the overlay renderer.
    ///
    /// # Safety
    /// `window` must outlive the returned `Gpu` (the viewer declares it after the `Gpu`).
    ///
    /// # Errors
    /// [`Error::Viewer`] without window handles; device, renderer and swapchain errors.
    pub unsafe fn new(
        window: &(impl HasDisplayHandle + HasWindowHandle),
        size: (u32, u32),
        desc: &DeviceDesc,
    ) -> Result<Gpu> {
        let handle_error = |e: raw_window_handle::HandleError| {
            Error::Viewer(format!("the window has no usable handle: {e}"))
        };
        let display = window.display_handle().map_err(handle_error)?.as_raw();
        let window_handle = window.window_handle().map_err(handle_error)?.as_raw();
        // SAFETY: the caller keeps the window alive longer than the Gpu, which owns the surface.
        let (device, surface) = unsafe { Surface::open_device(desc, display, window_handle) }?;
        let renderer = Renderer::new(&device)?;
        let frames = Frames::new(&device, FRAMES_IN_FLIGHT)?;
        let swapchain = Swapchain::new(&device, &surface, size, None)?;
        let format = swapchain
            .as_ref()
            .map_or(vk::Format::B8G8R8A8_UNORM, |s| s.format);
        let transfer = transfer_path(&device, OutputFormat::Rgba8.vk(), format)?;
        let overlay = Overlay::new(&device, format, FRAMES_IN_FLIGHT)?;
        Ok(Gpu {
            overlay,
            accumulator: None,
            capture: None,
            frames,
            swapchain,
            surface,
            renderer,
            device,
            transfer,
            needs_recreate: false,
            requested: size,
            target: None,
            pending: None,
            pending_index: None,
            accumulated: None,
            showing_mean: false,
            counts_age: None,
            samples: None,
            times: ViewTimes::default(),
        })
    }

    /// Whether a rendered image is shown (else frames clear the render area).
    pub fn has_image(&self) -> bool {
        self.target.is_some() || self.pending.is_some()
    }

    /// The device root (for its validation log).
    pub fn device(&self) -> &Arc<Device> {
        &self.device
    }

    /// Whether the target can be shown at another size than the window (blit) or must match
    /// it (copy): reduced-resolution interaction needs the former.
    pub fn can_scale(&self) -> bool {
        matches!(self.transfer, TransferPath::Blit(_))
    }

    /// Uploads a volume, once the frames in flight (whose marches sample the old one) finished.
    ///
    /// # Errors
    /// As [`Renderer::upload_volume`].
    pub fn upload_volume(&mut self, volume: &Volume) -> Result<()> {
        // The frames in flight sample the old volume: it goes once they have finished.
        self.wait_all()?;
        self.pending = None;
        self.pending_index = None;
        self.renderer.upload_volume(volume)
    }

    /// Holds `source` paged in a pool within `budget` (after the frames in flight).
    ///
    /// # Errors
    /// As [`Renderer::upload_paged`].
    pub fn upload_paged(
        &mut self,
        source: Arc<dyn crate::volume::bricks::BrickSource>,
        budget: crate::render::PoolBudget,
    ) -> Result<()> {
        self.wait_all()?;
        self.pending = None;
        self.renderer.upload_paged(source, budget)
    }

    /// Allocates the paged volume's ray buffers for frames of up to `pixels` (as
    /// [`Renderer::reserve_frame_buffers`]): every scale of the streamed view reuses them.
    ///
    /// # Errors
    /// As [`Renderer::reserve_frame_buffers`].
    pub fn reserve_frame_buffers(&mut self, pixels: u64) -> Result<()> {
        self.wait_all()?;
        self.renderer.reserve_frame_buffers(pixels)
    }

    /// Renders a streamed frame of `scene` into the target in its own submission, after the
    /// frames in flight (which blit the old image); the next [`Gpu::draw`] shows it.
    ///
    /// # Errors
    /// As [`Renderer::render_stream`].
    pub fn render_stream(
        &mut self,
        scene: &Scene,
        streamer: &mut crate::render::Streamer,
    ) -> Result<crate::render::StreamFrame> {
        self.wait_all()?;
        self.pending = None;
        let frame = self
            .renderer
            .render_stream(scene, OutputFormat::Rgba8, streamer)?;
        self.target = self
            .renderer
            .target_image()
            .map(|i| (i.raw, extent_2d(i.extent())));
        self.showing_mean = false;
        Ok(frame)
    }

    /// One streamed frame of a probe (of `integral_error`'s choice or of the error estimate)
    /// of a view `frame_height` pixels high, in the renderer's probe target ([`crate::render::Renderer::stream_probe`]): the image
    /// shown is left as it is.
    ///
    /// # Errors
    /// As [`Gpu::render_stream`].
    pub fn stream_probe(
        &mut self,
        scene: &Scene,
        frame_height: u32,
        streamer: &mut crate::render::Streamer,
    ) -> Result<Option<crate::policy::integral::Probe>> {
        // The probe rebinds the renderer's output: no frame in flight may use the old binding.
        self.wait_all()?;
        self.renderer.stream_probe(scene, frame_height, streamer)
    }

    /// [`Gpu::render_stream`] as frame `index` of progressive refinement (`scene` with jitter:
    /// [`super::refine::frame_scene`]): marched into an RGBA32F target with the noise of
    /// [`FrameOffset::frame`]`(index)` and added to the accumulator's mean, which is shown. A
    /// streamed frame is waited for, so its mean is taken at once, not in the next draw.
    ///
    /// # Errors
    /// As [`Gpu::render_stream`]; the accumulator's errors.
    pub fn render_stream_accumulated(
        &mut self,
        scene: &Scene,
        streamer: &mut crate::render::Streamer,
        index: u32,
    ) -> Result<crate::render::StreamFrame> {
        self.pending = None;
        self.ready_accumulator(scene)?;
        let frame = self
            .renderer
            .at_frame_offset(FrameOffset::frame(index), |r| {
                r.render_stream(scene, OutputFormat::Rgba32f, streamer)
            })?;
        let (Some(a), Some(image)) = (&self.accumulator, self.renderer.target_image()) else {
            return Err(Error::Viewer("refinement: no streamed frame to add".into()));
        };
        let mut shown = None;
        a.submit_and_wait(|cmd| {
            shown = Some(a.cmd_accumulate(cmd, image, index)?);
            Ok(())
        })?;
        self.target = shown;
        self.showing_mean = true;
        self.accumulated = Some(index);
        Ok(frame)
    }

    /// The step `render.integral_error` last chose (SPEC 3c), and the scene it probed.
    pub fn integral_choice(&self) -> Option<(&Scene, crate::policy::integral::Choice)> {
        self.renderer.last_integral_choice()
    }

    /// The adaptive steps the renderer last decided (SPEC 3b), for the scene it probed.
    pub fn adaptive_steps(&self) -> Option<(&Scene, Steps)> {
        self.renderer.last_adaptive_steps()
    }

    /// Prepares a render of `scene` into the target, after the frames in flight (which blit
    /// the old image) have finished: the ray march is recorded at the head of the next
    /// [`Gpu::draw`]. On a scene error (a mode without a pass, no volume yet) the old image
    /// stays.
    ///
    /// # Errors
    /// As [`Renderer::prepare_for_target`].
    /// With `count_samples`, that frame also copies the sample counts, and [`Gpu::samples`]
    /// holds their sum once it has finished.
    pub fn render(&mut self, scene: &Scene, count_samples: bool) -> Result<()> {
        self.wait_all()?;
        self.pending_index = None;
        let prepared = self.renderer.prepare_for_target(scene, count_samples);
        self.hold_prepared(prepared, count_samples, None)
    }

    /// Keeps a prepared march for the next frame to record (frame `index` of the refinement,
    /// if it is one); after an error that is not the scene's, there is no target to show.
    fn hold_prepared(
        &mut self,
        prepared: Result<Prepared>,
        count_samples: bool,
        index: Option<u32>,
    ) -> Result<()> {
        match prepared {
            Ok(prepared) => {
                self.pending = Some((prepared, count_samples));
                self.pending_index = index;
                Ok(())
            }
            Err(e @ Error::Scene { .. }) => Err(e),
            Err(e) => {
                self.target = None;
                self.pending = None;
                Err(e)
            }
        }
    }

    /// Prepares frame `index` of the refinement of `scene` (a scene with jitter: see
    /// [`super::refine::frame_scene`]): marched into an RGBA32F target with the noise of
    /// [`FrameOffset::frame`]`(index)`, then accumulated into the mean, which the next
    /// [`Gpu::draw`] records and shows. Waits for the frames in flight first, as
    /// [`Gpu::render`] does.
    ///
    /// # Errors
    /// As [`Gpu::render`]; the accumulator's errors.
    pub fn render_accumulated(&mut self, scene: &Scene, index: u32, count: bool) -> Result<()> {
        self.ready_accumulator(scene)?;
        let prepared = self
            .renderer
            .at_frame_offset(FrameOffset::frame(index), |r| {
                r.prepare_for_target_as(scene, count, OutputFormat::Rgba32f)
            });
        self.hold_prepared(prepared, count, Some(index))
    }

    /// Waits for the frames in flight (which may blit the mean) and sizes the accumulator for
    /// `scene`'s frames; no refinement frame is pending after.
    fn ready_accumulator(&mut self, scene: &Scene) -> Result<()> {
        self.wait_all()?;
        self.pending_index = None;
        let size = (scene.camera.width, scene.camera.height);
        match self.accumulator.as_mut() {
            Some(a) => a.fit(size)?,
            None => self.accumulator = Some(Accumulator::new(&self.device, size)?),
        }
        Ok(())
    }

    /// The refinement frame last submitted and the largest change it made to the mean, once
    /// it finished (waits for the frames in flight); `None` when none is outstanding.
    ///
    /// # Errors
    /// Vulkan errors.
    pub fn accumulated_change(&mut self) -> Result<Option<(u32, f64)>> {
        let Some(index) = self.accumulated.filter(|_| self.pending_index.is_none()) else {
            return Ok(None);
        };
        self.wait_all()?;
        self.accumulated = None;
        match &self.accumulator {
            Some(a) => Ok(Some((index, a.change()?))),
            None => Ok(None),
        }
    }

    /// Waits for every frame in flight; takes their timings and a finished count copy.
    fn wait_all(&mut self) -> Result<()> {
        self.frames.wait_all()?;
        self.times = ViewTimes::from_frame(self.frames.last_times());
        if self.counts_age.take().is_some() {
            self.samples = Some(self.renderer.samples_read_back()?);
        }
        Ok(())
    }

    /// Runs a prepared ray march that no frame has recorded yet on its own (before a readback).
    fn flush_pending(&mut self) -> Result<()> {
        if let Some((prepared, _)) = self.pending.take() {
            // Nothing was submitted since `render` waited, but the target must be free anyway.
            self.wait_all()?;
            if let (Some(index), Some(a)) = (self.pending_index.take(), &self.accumulator) {
                let renderer = &self.renderer;
                let mut shown = None;
                a.submit_and_wait(|cmd| {
                    let frame = renderer.cmd_render_to_target(cmd, &prepared, |_, _| {})?;
                    shown = Some(a.cmd_accumulate(cmd, frame, index)?);
                    Ok(())
                })?;
                self.target = shown;
                self.showing_mean = true;
                self.accumulated = Some(index);
                return Ok(());
            }
            let (image, _) = self.renderer.render_prepared(&prepared)?;
            self.target = Some((image.raw, extent_2d(image.extent())));
            self.showing_mean = false;
        }
        Ok(())
    }

    /// The target as last rendered, read back (what `vkvol render` writes for the same scene).
    ///
    /// # Errors
    /// As [`Renderer::read_target`].
    pub fn read_target(&mut self) -> Result<Frame> {
        self.flush_pending()?;
        match (&self.accumulator, self.showing_mean) {
            (Some(a), true) => a.read_mean(),
            _ => self.renderer.read_target(),
        }
    }

    /// Samples the last render took over all pixels (a readback: call rarely). Where that
    /// frame stored no counts, `scene` (the one it showed) is drawn once more with them.
    ///
    /// # Errors
    /// As [`Renderer::read_samples`] and [`Gpu::render`].
    pub fn read_samples(&mut self, scene: &Scene) -> Result<u64> {
        self.flush_pending()?;
        if !self.renderer.counts_samples() {
            self.render(scene, true)?;
            self.flush_pending()?;
        }
        self.renderer.read_samples()
    }

    fn recreate(&mut self, size: (u32, u32)) -> Result<()> {
        // Wait-idle rather than deferred drops: nothing in flight can use the old swapchain.
        self.device.wait_idle()?;
        let old = self.swapchain.take();
        let new = Swapchain::new(&self.device, &self.surface, size, old.as_ref())?;
        drop(old);
        if let Some(sc) = &new {
            self.overlay.set_format(sc.format)?;
            self.transfer = transfer_path(&self.device, OutputFormat::Rgba8.vk(), sc.format)?;
        }
        self.swapchain = new;
        self.needs_recreate = false;
        self.requested = size;
        Ok(())
    }

    /// Draws one frame into a window of `size`: the target (or `background` before the first
    /// image) in the render area right of `left` pixels (the docked panel), the overlay,
    /// present. With `capture`, also reads the presented image back and
    /// returns it (waits for the GPU).
    ///
    /// # Errors
    /// Vulkan and overlay errors.
    pub fn draw(
        &mut self,
        size: (u32, u32),
        left: u32,
        background: [f32; 4],
        overlay: Option<OverlayFrame<'_>>,
        capture: bool,
    ) -> Result<(Drawn, Option<Frame>)> {
        if size.0 == 0 || size.1 == 0 {
            return Ok((Drawn::Skipped, None));
        }
        if self.needs_recreate || self.swapchain.is_none() || self.requested != size {
            self.recreate(size)?;
        }
        let Some((extent, can_read_back)) = self
            .swapchain
            .as_ref()
            .map(|sc| (sc.extent, sc.can_read_back))
        else {
            return Ok((Drawn::Skipped, None));
        };
        let capture = capture && can_read_back;
        let mut overlay = overlay;
        if let Some(o) = overlay.as_mut()
            && !o.textures.is_empty()
        {
            self.wait_all()?;
            self.overlay.update_textures(o.textures)?;
        }
        if capture {
            let bytes = 4 * u64::from(extent.width) * u64::from(extent.height);
            if self.capture.as_ref().is_none_or(|b| b.size != bytes) {
                self.wait_all()?;
                self.capture = Some(Buffer::new(
                    &self.device,
                    &BufferDesc {
                        name: "window capture",
                        size: bytes,
                        usage: vk::BufferUsageFlags::TRANSFER_DST,
                        location: MemoryLocation::GpuToCpu,
                    },
                )?);
            }
        }
        let Some(sc) = self.swapchain.as_ref() else {
            return Ok((Drawn::Skipped, None));
        };
        let mut f = self.frames.begin()?;
        // `begin` waited for the frame FRAMES_IN_FLIGHT submissions back.
        if self.counts_age.is_some_and(|n| n >= FRAMES_IN_FLIGHT) {
            self.counts_age = None;
            self.samples = Some(self.renderer.samples_read_back()?);
        }
        let index = match sc.acquire(f.image_available)? {
            Acquired::NeedsRecreate => {
                self.frames.abandon();
                self.needs_recreate = true;
                return Ok((Drawn::Retry, None));
            }
            Acquired::Image { index, suboptimal } => {
                self.needs_recreate |= suboptimal;
                index
            }
        };
        let cmd = f.cmd;
        let (image, view) = (sc.images[index as usize], sc.views[index as usize]);
        if let Some((prepared, count)) = self.pending.take() {
            // The ray march first, between its own stamps (after the poisoning). Compute does
            // not wait for the acquire semaphore (it is waited at TRANSFER).
            let target = self.renderer.cmd_render_to_target(cmd, &prepared, |_, i| {
                let stamp = if i == 0 {
                    Stamp::Start
                } else {
                    Stamp::AfterPass
                };
                // BOTTOM_OF_PIPE: once everything before (the poisoning, the march) finished.
                f.cmd_timestamp(vk::PipelineStageFlags::BOTTOM_OF_PIPE, stamp);
            })?;
            self.target = Some((target.raw, extent_2d(target.extent())));
            self.showing_mean = false;
            if let (Some(index), Some(a)) = (self.pending_index.take(), &self.accumulator) {
                self.target = Some(a.cmd_accumulate(cmd, target, index)?);
                self.showing_mean = true;
                self.accumulated = Some(index);
            }
            if count {
                self.renderer.cmd_copy_samples(cmd)?;
                self.counts_age = Some(0);
            }
        } else {
            f.cmd_timestamp(vk::PipelineStageFlags::TOP_OF_PIPE, Stamp::Start);
        }
        // The acquire semaphore is waited at TRANSFER: the transition (old contents discarded)
        // and the blit's writes come after the presentation engine has let the image go.
        cmd.image_barrier(
            image,
            (
                vk::ImageLayout::UNDEFINED,
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
            ),
            access::TRANSFER,
            access::TRANSFER_WRITE,
        );
        // The render area: the window right of the docked panel (all of it when the panel
        // floats or is hidden).
        let left = left.min(extent.width.saturating_sub(1));
        let origin = vk::Offset2D {
            x: left as i32,
            y: 0,
        };
        let area = vk::Extent2D {
            width: extent.width - left,
            height: extent.height,
        };
        match (self.target, self.transfer) {
            (Some((src, src_extent)), TransferPath::Blit(filter)) => {
                if left > 0 {
                    // Under the docked panel: the background (the panel's frame is opaque).
                    cmd.clear_image(image, background);
                    // The clear must finish before the blit overwrites part of it (WAW).
                    cmd.memory_barrier(access::TRANSFER_WRITE, access::TRANSFER_WRITE);
                }
                cmd.blit_image((src, src_extent), (image, origin, extent), filter);
            }
            (Some((src, src_extent)), TransferPath::Copy) => {
                if src_extent != area || left > 0 {
                    cmd.clear_image(image, background);
                    // The clear must finish before the copy overwrites part of it (WAW).
                    cmd.memory_barrier(access::TRANSFER_WRITE, access::TRANSFER_WRITE);
                }
                let common = vk::Extent2D {
                    width: src_extent.width.min(area.width),
                    height: src_extent.height.min(area.height),
                };
                cmd.copy_image(src, (image, origin), common);
            }
            (None, _) => cmd.clear_image(image, background),
        }
        f.cmd_timestamp(vk::PipelineStageFlags::TRANSFER, Stamp::AfterTransfer);
        // The blit's writes must land before the overlay blends over them.
        cmd.image_barrier(
            image,
            (
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL,
            ),
            access::TRANSFER_WRITE,
            (
                vk::PipelineStageFlags::COLOR_ATTACHMENT_OUTPUT,
                vk::AccessFlags::COLOR_ATTACHMENT_READ | vk::AccessFlags::COLOR_ATTACHMENT_WRITE,
            ),
        );
        if let Some(o) = &overlay {
            cmd_begin_rendering(&self.device, cmd, view, extent)?;
            let drawn = self
                .overlay
                .cmd_draw(cmd, extent, o.pixels_per_point, o.primitives);
            cmd_end_rendering(&self.device, cmd)?;
            drawn?;
        }
        f.cmd_timestamp(
            vk::PipelineStageFlags::COLOR_ATTACHMENT_OUTPUT,
            Stamp::AfterOverlay,
        );
        let mut present_src = (
            vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL,
            vk::PipelineStageFlags::COLOR_ATTACHMENT_OUTPUT,
            vk::AccessFlags::COLOR_ATTACHMENT_WRITE,
        );
        if let (true, Some(buffer)) = (capture, &self.capture) {
            // The overlay's writes must finish before the copy reads the image.
            cmd.image_barrier(
                image,
                (
                    vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL,
                    vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                ),
                access::COLOR_WRITE,
                access::TRANSFER_READ,
            );
            cmd.copy_image_to_buffer(image, extent_3d(extent), buffer.raw);
            // The copy must finish before the host maps and reads the buffer.
            cmd.memory_barrier(access::TRANSFER_WRITE, access::HOST_READ);
            present_src = (
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                vk::PipelineStageFlags::TRANSFER,
                vk::AccessFlags::empty(),
            );
        }
        // The last writes (overlay) must be done before the layout change for presentation;
        // the semaphore signalled after this batch orders the presentation engine's reads.
        cmd.image_barrier(
            image,
            (present_src.0, vk::ImageLayout::PRESENT_SRC_KHR),
            (present_src.1, present_src.2),
            access::END,
        );
        let (image_available, format) = (f.image_available, sc.format);
        self.frames.submit(
            Some((image_available, vk::PipelineStageFlags::TRANSFER)),
            Some(sc.render_finished(index)),
        )?;
        if sc.present(index)? == Presented::NeedsRecreate {
            self.needs_recreate = true;
        }
        self.counts_age = self.counts_age.map(|n| n + 1);
        let captured = if capture && self.capture.is_some() {
            self.wait_all()?;
            match &self.capture {
                Some(buffer) => Some(read_capture(buffer, extent, format)?),
                None => None,
            }
        } else {
            None
        };
        self.times = ViewTimes::from_frame(self.frames.last_times());
        Ok((Drawn::Presented, captured))
    }
}

fn extent_2d(e: vk::Extent3D) -> vk::Extent2D {
    vk::Extent2D {
        width: e.width,
        height: e.height,
    }
}

fn extent_3d(e: vk::Extent2D) -> vk::Extent3D {
    vk::Extent3D {
        width: e.width,
        height: e.height,
        depth: 1,
    }
}

/// The captured swapchain image as RGBA (BGRA formats are swizzled).
fn read_capture(buffer: &Buffer, extent: vk::Extent2D, format: vk::Format) -> Result<Frame> {
    let bytes = buffer.mapped().ok_or_else(|| Error::Allocation {
        what: "window capture".into(),
        reason: "not host visible".into(),
    })?;
    let bgra = matches!(
        format,
        vk::Format::B8G8R8A8_UNORM | vk::Format::B8G8R8A8_SRGB
    );
    let rgba: Vec<u8> = bytes
        .chunks_exact(4)
        .flat_map(|p| {
            if bgra {
                [p[2], p[1], p[0], p[3]]
            } else {
                [p[0], p[1], p[2], p[3]]
            }
        })
        .collect();
    Ok(Frame::from_rgba8(extent.width, extent.height, &rgba))
}

impl Drop for Gpu {
    fn drop(&mut self) {
        // Nothing may be in flight when the fields (swapchain, overlay buffers) drop; a failed
        // wait (device lost) is ignored: never panic in Drop.
        let _ = self.device.wait_idle();
    }
}
