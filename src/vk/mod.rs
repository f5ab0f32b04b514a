//! The only code that calls `ash`: one file per Vulkan concept.
//!
//! Every handle is wrapped the moment it is created and its `Drop` destroys exactly what it
//! owns. Everything holds an `Arc<Device>` (the shared root), so nothing outlives the device; the
//! root's `Drop` waits for idle, then frees the allocator, the device, the messenger and the
//! instance. Dropping a wrapper means the GPU is done with it: this crate's headless work always
//! waits on a fence before a resource can be dropped.

mod buffer;
mod command;
mod device;
mod image;
mod pipeline;
mod query;

pub use buffer::{Buffer, BufferDesc};
pub use command::{CommandPool, cmd_image_barrier};
pub use device::{Device, DeviceDesc, DeviceInfo, ValidationLog, list_devices};
pub use image::{Image, ImageDesc, ImageKind, Sampler, color_range};
pub use pipeline::{ComputePipeline, DescriptorSet, SetLayout};
pub use query::TimestampPool;

pub use ash::vk as raw;
pub use gpu_allocator::MemoryLocation;
