//! The output of a frame: the storage image, the per-pixel sample counts, and their host copies.

use std::sync::Arc;

use crate::vk::raw as vk;

use super::OutputFormat;
use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::vk::{
    Buffer, BufferDesc, Cmd, Device, Image, ImageDesc, ImageKind, MemoryLocation, access,
};

/// The output image and counts of one size and format.
pub(super) struct Target {
    pub image: Image,
    pub counts: Buffer,
    pub image_readback: Buffer,
    pub counts_readback: Buffer,
    pub width: u32,
    pub height: u32,
    pub format: OutputFormat,
    /// Whether the frame last prepared for this target writes its sample counts
    /// (`FLAG_COUNT`): only then do `counts` hold that frame's.
    pub counted: bool,
}

fn bytes_per_pixel(format: OutputFormat) -> u64 {
    match format {
        OutputFormat::Rgba8 => 4,
        OutputFormat::Rgba32f => 16,
    }
}

impl Target {
    pub fn new(
        device: &Arc<Device>,
        width: u32,
        height: u32,
        format: OutputFormat,
    ) -> Result<Target> {
        let pixels = u64::from(width) * u64::from(height);
        let image = Image::new(
            device,
            &ImageDesc {
                name: "output image",
                kind: ImageKind::D2(width, height),
                format: format.vk(),
                usage: vk::ImageUsageFlags::STORAGE
                    | vk::ImageUsageFlags::TRANSFER_SRC
                    | vk::ImageUsageFlags::TRANSFER_DST,
            },
        )?;
        let counts = Buffer::new(
            device,
            &BufferDesc {
                name: "sample counts",
                size: 4 * pixels,
                usage: vk::BufferUsageFlags::STORAGE_BUFFER
                    | vk::BufferUsageFlags::TRANSFER_SRC
                    | vk::BufferUsageFlags::TRANSFER_DST,
                location: MemoryLocation::GpuOnly,
            },
        )?;
        let image_readback = Buffer::new(
            device,
            &BufferDesc {
                name: "output readback",
                size: bytes_per_pixel(format) * pixels,
                usage: vk::BufferUsageFlags::TRANSFER_DST,
                location: MemoryLocation::GpuToCpu,
            },
        )?;
        let counts_readback = Buffer::new(
            device,
            &BufferDesc {
                name: "sample counts readback",
                size: 4 * pixels,
                usage: vk::BufferUsageFlags::TRANSFER_DST,
                location: MemoryLocation::GpuToCpu,
            },
        )?;
        Ok(Target {
            image,
            counts,
            image_readback,
            counts_readback,
            width,
            height,
            format,
            counted: false,
        })
    }

    /// The read-back image as a frame (after the copy was waited on).
    pub fn frame(&self) -> Result<Frame> {
        let bytes = self.image_readback.mapped().ok_or_else(not_mapped)?;
        Ok(match self.format {
            OutputFormat::Rgba8 => Frame::from_rgba8(self.width, self.height, bytes),
            OutputFormat::Rgba32f => Frame {
                width: self.width,
                height: self.height,
                pixels: bytes
                    .chunks_exact(16)
                    .map(|p| {
                        std::array::from_fn(|c| {
                            f32::from_le_bytes([p[4 * c], p[4 * c + 1], p[4 * c + 2], p[4 * c + 3]])
                        })
                    })
                    .collect(),
            },
        })
    }

    /// The per-pixel sample counts (after the copy was waited on).
    ///
    /// # Errors
    /// [`Error::Scene`] when the last frame prepared did not count its samples.
    pub fn counts(&self) -> Result<Vec<u32>> {
        if !self.counted {
            return Err(not_counted());
        }
        let bytes = self.counts_readback.mapped().ok_or_else(not_mapped)?;
        Ok(bytes
            .chunks_exact(4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect())
    }

    /// The read-back sample counts summed over all pixels.
    ///
    /// # Errors
    /// As [`Target::counts`].
    pub fn samples(&self) -> Result<u64> {
        Ok(self.counts()?.iter().map(|&c| u64::from(c)).sum())
    }
}

/// The error for reading counts a frame did not write.
pub(super) fn not_counted() -> Error {
    Error::scene(
        "render",
        "the last frame did not count its samples (prepare it with counting)",
    )
}

fn not_mapped() -> Error {
    Error::Allocation {
        what: "readback buffer".into(),
        reason: "not host visible".into(),
    }
}

impl Target {
    /// Ends a render for a later transfer: the image to TRANSFER_SRC_OPTIMAL, the counts
    /// visible to transfers.
    pub(super) fn cmd_ready_for_transfer(&self, cmd: Cmd<'_>) {
        // The pass's image writes must finish before a later blit, copy or readback reads them.
        cmd.image_barrier(
            self.image.raw,
            (
                vk::ImageLayout::GENERAL,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
            ),
            access::COMPUTE_WRITE,
            access::TRANSFER_READ,
        );
        // The pass's count writes must finish before a later copy reads them.
        cmd.memory_barrier(access::COMPUTE_WRITE, access::TRANSFER_READ);
    }
}
