//! A census of live Vulkan objects: process-wide counters, one per kind, raised where `vk/`
//! creates an object and lowered where its wrapper's `Drop` (or a failed constructor) destroys
//! it, plus the memory this crate's wrappers hold from the allocator.
//!
//! What it counts: the objects `vk/` creates (so everything the renderer, the headless paths
//! and the viewer's swapchain and frames own). What it does not: objects other libraries create
//! on our device through their own `ash::Device` (the overlay's `egui-ash-renderer` pipeline,
//! buffers, textures and their memory), and the instance, messenger and logical device, which
//! the [`Census::devices`] count stands for. The validation layer reports every object still
//! alive at `vkDestroyDevice` (`VUID-vkDestroyDevice-device-00378`), egui's included, and the
//! viewer reads its log after the device root has dropped (the other `--validate` commands
//! through [`super::Device::finish`]), so `--validate` covers those.
//!
//! The soak test ([`crate::viewer::script`]'s `stats` command, `tests/soak.rs`) reads
//! [`snapshot`] during a long scripted session and after the device is gone: every count must
//! stay flat once warm and be zero at exit. A snapshot reads the counters one by one, so it is
//! exact only while no other thread creates or destroys objects (the viewer does all its Vulkan
//! work on the event-loop thread).

use std::sync::atomic::{AtomicI64, Ordering};

use serde::{Deserialize, Serialize};

use super::Device;

/// The kinds of object the census counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Kind {
    /// Device roots ([`Device`]: instance, messenger, logical device, allocator).
    Device,
    /// `VkBuffer`.
    Buffer,
    /// `VkImage` (not swapchain images, which the swapchain owns).
    Image,
    /// `VkImageView` (of images and of swapchain images).
    ImageView,
    /// `VkSampler`.
    Sampler,
    /// `VkPipeline`.
    Pipeline,
    /// `VkPipelineLayout`.
    PipelineLayout,
    /// `VkDescriptorSetLayout`.
    SetLayout,
    /// `VkDescriptorPool`.
    DescriptorPool,
    /// `VkDescriptorSet` (freed with its pool).
    DescriptorSet,
    /// `VkCommandPool`.
    CommandPool,
    /// `VkCommandBuffer` (freed with its pool).
    CommandBuffer,
    /// `VkFence`.
    Fence,
    /// `VkSemaphore`.
    Semaphore,
    /// `VkQueryPool`.
    QueryPool,
    /// `VkSwapchainKHR`.
    Swapchain,
    /// `VkSurfaceKHR`.
    Surface,
    /// Memory allocations bound to buffers and images (allocator sub-allocations).
    Allocation,
}

const KINDS: usize = Kind::Allocation as usize + 1;

#[allow(clippy::declare_interior_mutable_const)] // only used to initialise the array below
const ZERO: AtomicI64 = AtomicI64::new(0);
static LIVE: [AtomicI64; KINDS] = [ZERO; KINDS];
static ALLOCATED_BYTES: AtomicI64 = ZERO;
/// Objects and allocation bytes made since the process started, whatever was destroyed since.
static MADE: [AtomicI64; KINDS] = [ZERO; KINDS];
static MADE_BYTES: AtomicI64 = ZERO;

// Relaxed is enough: each counter is only ever added to, and a snapshot makes no claim about
// the order of changes on other threads (module docs).

/// Counts one `kind` created.
pub(crate) fn created(kind: Kind) {
    LIVE[kind as usize].fetch_add(1, Ordering::Relaxed);
    MADE[kind as usize].fetch_add(1, Ordering::Relaxed);
}

/// Counts one `kind` destroyed.
pub(crate) fn destroyed(kind: Kind) {
    LIVE[kind as usize].fetch_sub(1, Ordering::Relaxed);
}

/// Counts an allocation of `bytes` bound to a buffer or image.
pub(crate) fn allocated(bytes: u64) {
    created(Kind::Allocation);
    ALLOCATED_BYTES.fetch_add(bytes as i64, Ordering::Relaxed);
    MADE_BYTES.fetch_add(bytes as i64, Ordering::Relaxed);
}

/// Counts an allocation of `bytes` freed.
pub(crate) fn freed(bytes: u64) {
    destroyed(Kind::Allocation);
    ALLOCATED_BYTES.fetch_sub(bytes as i64, Ordering::Relaxed);
}

/// Live objects by kind at one moment. Signed, so a double destroy shows as a negative count
/// instead of wrapping.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Census {
    /// Device roots.
    pub devices: i64,
    /// Buffers.
    pub buffers: i64,
    /// Images (not swapchain images).
    pub images: i64,
    /// Image views (swapchain views included).
    pub image_views: i64,
    /// Samplers.
    pub samplers: i64,
    /// Pipelines.
    pub pipelines: i64,
    /// Pipeline layouts.
    pub pipeline_layouts: i64,
    /// Descriptor set layouts.
    pub set_layouts: i64,
    /// Descriptor pools.
    pub descriptor_pools: i64,
    /// Descriptor sets.
    pub descriptor_sets: i64,
    /// Command pools.
    pub command_pools: i64,
    /// Command buffers.
    pub command_buffers: i64,
    /// Fences.
    pub fences: i64,
    /// Semaphores.
    pub semaphores: i64,
    /// Timestamp query pools.
    pub query_pools: i64,
    /// Swapchains.
    pub swapchains: i64,
    /// Surfaces.
    pub surfaces: i64,
    /// Memory allocations bound to buffers and images.
    pub allocations: i64,
    /// Their bytes.
    pub allocated_bytes: i64,
}

impl Census {
    /// Every count by name, in declaration order (bytes last).
    pub fn counts(&self) -> [(&'static str, i64); KINDS + 1] {
        [
            ("devices", self.devices),
            ("buffers", self.buffers),
            ("images", self.images),
            ("image_views", self.image_views),
            ("samplers", self.samplers),
            ("pipelines", self.pipelines),
            ("pipeline_layouts", self.pipeline_layouts),
            ("set_layouts", self.set_layouts),
            ("descriptor_pools", self.descriptor_pools),
            ("descriptor_sets", self.descriptor_sets),
            ("command_pools", self.command_pools),
            ("command_buffers", self.command_buffers),
            ("fences", self.fences),
            ("semaphores", self.semaphores),
            ("query_pools", self.query_pools),
            ("swapchains", self.swapchains),
            ("surfaces", self.surfaces),
            ("allocations", self.allocations),
            ("allocated_bytes", self.allocated_bytes),
        ]
    }

    /// Live Vulkan objects of every kind (devices and allocations included, bytes not).
    pub fn objects(&self) -> i64 {
        self.counts()[..KINDS].iter().map(|(_, n)| n).sum()
    }

    /// True when nothing is alive and no byte is allocated.
    pub fn is_zero(&self) -> bool {
        self.counts().iter().all(|&(_, n)| n == 0)
    }
}

/// The counters now.
pub fn snapshot() -> Census {
    read(&LIVE, &ALLOCATED_BYTES)
}

/// Every object and allocation made since the process started, destroyed since or not (the
/// bytes: all those ever allocated): two readings bracket what a stretch of work created, where
/// [`snapshot`] shows only what it left alive (a buffer freed and made again each frame keeps
/// the live counts flat).
pub fn made() -> Census {
    read(&MADE, &MADE_BYTES)
}

/// `counters` and `bytes` as a census.
fn read(counters: &[AtomicI64; KINDS], bytes: &AtomicI64) -> Census {
    let n = |k: Kind| counters[k as usize].load(Ordering::Relaxed);
    Census {
        devices: n(Kind::Device),
        buffers: n(Kind::Buffer),
        images: n(Kind::Image),
        image_views: n(Kind::ImageView),
        samplers: n(Kind::Sampler),
        pipelines: n(Kind::Pipeline),
        pipeline_layouts: n(Kind::PipelineLayout),
        set_layouts: n(Kind::SetLayout),
        descriptor_pools: n(Kind::DescriptorPool),
        descriptor_sets: n(Kind::DescriptorSet),
        command_pools: n(Kind::CommandPool),
        command_buffers: n(Kind::CommandBuffer),
        fences: n(Kind::Fence),
        semaphores: n(Kind::Semaphore),
        query_pools: n(Kind::QueryPool),
        swapchains: n(Kind::Swapchain),
        surfaces: n(Kind::Surface),
        allocations: n(Kind::Allocation),
        allocated_bytes: bytes.load(Ordering::Relaxed),
    }
}

/// The device memory behind the allocations: what the allocator holds from the driver.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct DeviceMemory {
    /// `VkDeviceMemory` blocks the allocator holds (each one `vkAllocateMemory`).
    pub blocks: u64,
    /// Their total size, bytes.
    pub block_bytes: u64,
    /// Live sub-allocations in them.
    pub allocations: u64,
    /// Bytes those use.
    pub allocated_bytes: u64,
}

/// The allocator's view of `device`'s memory now (overlay memory, which egui's renderer
/// allocates itself, is not in it).
pub fn device_memory(device: &Device) -> DeviceMemory {
    let report = device.allocator().generate_report();
    DeviceMemory {
        blocks: report.blocks.len() as u64,
        block_bytes: report.total_capacity_bytes,
        allocations: report.allocations.len() as u64,
        allocated_bytes: report.total_allocated_bytes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_name_every_field_once() {
        let c = Census {
            devices: 1,
            allocated_bytes: 100,
            ..Census::default()
        };
        assert_eq!(c.objects(), 1, "bytes are not objects");
        assert!(!c.is_zero());
        assert!(Census::default().is_zero());
        let names: std::collections::HashSet<_> = c.counts().iter().map(|(n, _)| *n).collect();
        assert_eq!(names.len(), KINDS + 1);
    }
}
