//! Buffers with their memory.

use std::sync::Arc;

use ash::vk;
use gpu_allocator::MemoryLocation;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme};

use super::Device;
use super::census::{self, Kind};
use super::error::VkResultExt;
use crate::error::{Error, Result};

/// How to create a [`Buffer`].
#[derive(Clone, Debug)]
pub struct BufferDesc<'a> {
    /// Debug name.
    pub name: &'a str,
    /// Size in bytes (> 0).
    pub size: u64,
    /// Usage flags.
    pub usage: vk::BufferUsageFlags,
    /// Where the memory lives; host-visible locations are mapped.
    pub location: MemoryLocation,
}

/// A buffer and the memory it owns.
pub struct Buffer {
    /// The handle.
    pub raw: vk::Buffer,
    /// Size in bytes.
    pub size: u64,
    allocation: Option<Allocation>,
    device: Arc<Device>,
}

impl Buffer {
    /// Creates a buffer and binds fresh memory to it.
    ///
    /// # Errors
    /// [`Error::Vulkan`] or [`Error::Allocation`] (out of memory).
    pub fn new(device: &Arc<Device>, desc: &BufferDesc<'_>) -> Result<Buffer> {
        let buffer_info = vk::BufferCreateInfo::default()
            .size(desc.size.max(1))
            .usage(desc.usage)
            .sharing_mode(vk::SharingMode::EXCLUSIVE);
        // SAFETY: valid create info.
        let raw = unsafe { device.raw.create_buffer(&buffer_info, None) }.call("vkCreateBuffer")?;
        census::created(Kind::Buffer);
        // Wrapped at once: from here a failure destroys the buffer through Drop.
        let mut buffer = Buffer {
            raw,
            size: desc.size,
            allocation: None,
            device: device.clone(),
        };
        device.set_name(raw, desc.name);
        // SAFETY: `raw` is a live buffer of this device.
        let requirements = unsafe { device.raw.get_buffer_memory_requirements(raw) };
        let allocation = device
            .allocator()
            .allocate(&AllocationCreateDesc {
                name: desc.name,
                requirements,
                location: desc.location,
                linear: true,
                allocation_scheme: AllocationScheme::GpuAllocatorManaged,
            })
            .map_err(|e| Error::Allocation {
                what: format!("buffer `{}` ({} bytes)", desc.name, desc.size),
                reason: e.to_string(),
            })?;
        // SAFETY: the allocation satisfies the buffer's requirements and is not bound elsewhere.
        let bound = unsafe {
            device
                .raw
                .bind_buffer_memory(raw, allocation.memory(), allocation.offset())
        };
        census::allocated(allocation.size());
        buffer.allocation = Some(allocation);
        bound.call("vkBindBufferMemory")?;
        Ok(buffer)
    }

    /// The mapped bytes of a host-visible buffer.
    pub fn mapped(&self) -> Option<&[u8]> {
        let slice = self.allocation.as_ref()?.mapped_slice()?;
        Some(&slice[..self.size as usize])
    }

    /// The mapped bytes of a host-visible buffer, writable.
    pub fn mapped_mut(&mut self) -> Option<&mut [u8]> {
        let size = self.size as usize;
        let slice = self.allocation.as_mut()?.mapped_slice_mut()?;
        Some(&mut slice[..size])
    }

    /// Copies `bytes` to the start of a host-visible buffer.
    ///
    /// # Errors
    /// [`Error::Allocation`] when the buffer is not mapped or too small.
    pub fn write(&mut self, bytes: &[u8]) -> Result<()> {
        let size = self.size;
        let dst = self.mapped_mut().ok_or_else(|| Error::Allocation {
            what: "buffer write".into(),
            reason: "buffer is not host visible".into(),
        })?;
        if bytes.len() > dst.len() {
            return Err(Error::Allocation {
                what: "buffer write".into(),
                reason: format!("{} bytes into a {size}-byte buffer", bytes.len()),
            });
        }
        dst[..bytes.len()].copy_from_slice(bytes);
        Ok(())
    }
}

impl Drop for Buffer {
    fn drop(&mut self) {
        // SAFETY: the owner guarantees the GPU is done with this buffer (see the module docs of
        // `vk`); the allocation is freed after the buffer that used it.
        unsafe { self.device.raw.destroy_buffer(self.raw, None) };
        census::destroyed(Kind::Buffer);
        if let Some(allocation) = self.allocation.take() {
            census::freed(allocation.size());
            // A failed free only leaks; never panic in Drop.
            let _ = self.device.allocator().free(allocation);
        }
    }
}
