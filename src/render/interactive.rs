//! The renderer's interactive side: render into the output target without a host readback (a
//! window blits it), and read the target or the sample counts back only when asked.
//!
//! The target is single-buffered: whoever blits it must have finished reading it (waited for
//! its frames in flight) before the next [`Renderer::render_to_target`] overwrites it.

use ash::vk;

use super::dispatch::{Finish, no_target};
use super::target::Target;
use super::{OutputFormat, Pass, Renderer};
use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::scene::Scene;
use crate::vk::cmd_memory_barrier;
use crate::vk::{Image, access, cmd_copy_image_to_buffer, cmd_image_barrier};

impl Renderer {
    /// Renders `scene` with the pass its mode selects into the RGBA8 target and leaves the image
    /// in TRANSFER_SRC_OPTIMAL, visible to transfers in later submissions on the device's queue.
    /// Returns the image and the pass's GPU milliseconds. Submits and waits.
    ///
    /// # Errors
    /// As [`Renderer::render`]; the target keeps its last image on a scene error.
    pub fn render_to_target(&mut self, scene: &Scene) -> Result<(&Image, f64)> {
        let pass = Pass::for_scene(scene);
        let format = OutputFormat::Rgba8;
        let variant = self.prepare(scene, pass, format, 0)?;
        let gpu_ms = self.run(pass, variant, format, Finish::ForTransfer)?;
        let target = self.target.as_ref().ok_or_else(no_target)?;
        Ok((&target.image, gpu_ms))
    }

    /// The target image as last rendered by [`Renderer::render_to_target`] (or
    /// [`Renderer::render`] in RGBA8), read back to the host. Submits and waits.
    ///
    /// # Errors
    /// [`Error::Scene`] before any render; Vulkan errors.
    pub fn read_target(&mut self) -> Result<Frame> {
        let target = self.target.as_ref().ok_or_else(no_target)?;
        if target.format != OutputFormat::Rgba8 {
            return Err(Error::scene(
                "camera",
                "the last render was not RGBA8: render_to_target first",
            ));
        }
        let (image, buffer) = (target.image.raw, target.image_readback.raw);
        let extent = vk::Extent2D {
            width: target.width,
            height: target.height,
        };
        self.commands.submit_and_wait(|dev, cmd| {
            cmd_copy_image_to_buffer(dev, cmd, image, extent, buffer);
            // The copy must finish before the host maps and reads the buffer.
            cmd_memory_barrier(dev, cmd, access::TRANSFER_WRITE, access::HOST_READ);
            Ok(())
        })?;
        target.frame()
    }

    /// The samples the last render took, over all pixels: copies the per-pixel counts to the
    /// host and sums them. Submits and waits, so an interactive caller does it rarely.
    ///
    /// # Errors
    /// [`Error::Scene`] before any render; Vulkan errors.
    pub fn read_samples(&mut self) -> Result<u64> {
        let target = self.target.as_ref().ok_or_else(no_target)?;
        let (counts, readback, size) = (
            target.counts.raw,
            target.counts_readback.raw,
            target.counts.size,
        );
        self.commands.submit_and_wait(|dev, cmd| {
            let whole = vk::BufferCopy::default().size(size);
            // SAFETY: recording; both buffers are live and `size` bytes long.
            unsafe { dev.cmd_copy_buffer(cmd, counts, readback, &[whole]) };
            // The copy must finish before the host maps and reads the buffer.
            cmd_memory_barrier(dev, cmd, access::TRANSFER_WRITE, access::HOST_READ);
            Ok(())
        })?;
        Ok(target.counts()?.iter().map(|&c| u64::from(c)).sum())
    }
}

/// Ends a render for a later transfer: the image to TRANSFER_SRC_OPTIMAL, the counts visible
/// to transfers.
pub(super) fn cmd_ready_for_transfer(dev: &ash::Device, cmd: vk::CommandBuffer, target: &Target) {
    // The pass's image writes must finish before a later blit, copy or readback reads them.
    cmd_image_barrier(
        dev,
        cmd,
        target.image.raw,
        (
            vk::ImageLayout::GENERAL,
            vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
        ),
        access::COMPUTE_WRITE,
        access::TRANSFER_READ,
    );
    // The pass's count writes must finish before a later copy reads them.
    cmd_memory_barrier(dev, cmd, access::COMPUTE_WRITE, access::TRANSFER_READ);
}
