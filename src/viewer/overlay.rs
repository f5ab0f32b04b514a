//! The overlay's GPU side: `egui-ash-renderer` drawing egui's triangles on top of the blitted
//! image, with dynamic rendering, its own per-allocation memory (no shared allocator), and
//! non-sRGB output (the swapchain is UNORM, egui's colours are already sRGB-encoded).
//!
//! Texture contract: egui's texture changes are applied only after every frame in flight has
//! finished (the caller waits; font-atlas changes are rare), so neither a replaced nor a freed
//! texture can still be read by the GPU.

use std::sync::Arc;

use egui_ash_renderer::{DynamicRendering, Options, RenderMode, Renderer};

use crate::error::{Error, Result};
use crate::vk::{Cmd, CommandPool, Device, raw as vk};

/// egui's renderer and the pool its uploads use.
///
/// Field order is drop order: the egui renderer destroys its pipeline, buffers and textures
/// through a cloned device handle, so it drops before the upload pool and before the `Arc` that
/// keeps the device root alive.
pub struct Overlay {
    renderer: Renderer<egui_ash_renderer::allocator::DefaultAllocator>,
    uploads: CommandPool,
    format: vk::Format,
    device: Arc<Device>,
}

fn overlay_error(e: impl std::fmt::Display) -> Error {
    Error::Viewer(format!("overlay renderer: {e}"))
}

fn render_mode(format: vk::Format) -> RenderMode {
    RenderMode::DynamicRendering(DynamicRendering {
        color_attachment_format: format,
        depth_attachment_format: None,
        stencil_attachment_format: None,
    })
}

impl Overlay {
    /// The renderer for a swapchain of `format` with `frames_in_flight` frames.
    ///
    /// # Errors
    /// [`Error::Viewer`] when the renderer cannot build its pipeline; Vulkan errors.
    pub fn new(device: &Arc<Device>, format: vk::Format, frames_in_flight: usize) -> Result<Self> {
        let uploads = CommandPool::new(device, "overlay uploads")?;
        let renderer = Renderer::with_default_allocator(
            &device.instance,
            device.physical,
            device.raw.clone(),
            render_mode(format),
            Options {
                in_flight_frames: frames_in_flight,
                srgb_framebuffer: false,
                ..Options::default()
            },
        )
        .map_err(overlay_error)?;
        Ok(Overlay {
            renderer,
            uploads,
            format,
            device: device.clone(),
        })
    }

    /// Rebuilds the pipeline when a recreated swapchain changed format.
    ///
    /// # Errors
    /// [`Error::Viewer`].
    pub fn set_format(&mut self, format: vk::Format) -> Result<()> {
        if format != self.format {
            self.renderer
                .set_render_mode(render_mode(format))
                .map_err(overlay_error)?;
            self.format = format;
        }
        Ok(())
    }

    /// Applies (and empties) egui's texture changes: new and updated textures, then freed ones.
    /// The caller must have waited for every frame in flight (see the module docs).
    ///
    /// # Errors
    /// [`Error::Viewer`] when an upload fails.
    pub fn update_textures(&mut self, delta: &mut egui::TexturesDelta) -> Result<()> {
        if delta.is_empty() {
            return Ok(());
        }
        // The library submits its uploads on the raw queue and waits for it: hold the lock.
        let _queue = self.device.lock_queue();
        for (id, images) in delta.set.drain() {
            for image in &images {
                self.renderer
                    .set_texture(self.device.queue, self.uploads.raw_pool(), id, image)
                    .map_err(overlay_error)?;
            }
        }
        for id in delta.free.drain() {
            self.renderer.free_texture(id).map_err(overlay_error)?;
        }
        Ok(())
    }

    /// Records egui's triangles into `cmd` (the frame's one command buffer), inside a dynamic
    /// rendering of the swapchain image.
    ///
    /// # Errors
    /// [`Error::Viewer`].
    pub fn cmd_draw(
        &mut self,
        cmd: Cmd<'_>,
        extent: vk::Extent2D,
        pixels_per_point: f32,
        primitives: &[egui::ClippedPrimitive],
    ) -> Result<()> {
        self.renderer
            .cmd_draw(cmd.raw(), extent, pixels_per_point, primitives)
            .map_err(overlay_error)
    }
}
