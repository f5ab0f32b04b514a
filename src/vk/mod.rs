//! The only code that calls `ash`: one file per Vulkan concept.
//!
//! Commands are recorded through [`Cmd`] (bind and dispatch, barriers, clears, buffer and image
//! copies, blits, timestamps), whoever owns the command buffer: a [`CommandPool`] for work
//! that is submitted and waited on, or a frame in flight ([`Frames`]). Vulkan result codes
//! become [`crate::Error::Vulkan`] here (`error.rs`), so no other module imports `ash`;
//! the few raw enums and flags callers pass (formats, layouts, usage) come through [`raw`].
//!
//! Every handle is wrapped the moment it is created and its `Drop` destroys exactly what it
//! owns. Everything holds an `Arc<Device>` (the shared root), so nothing outlives the device; the
//! root's `Drop` waits for idle, then frees the allocator, the device, the messenger and the
//! instance. Dropping a wrapper means the GPU is done with it: this crate's headless work always
//! waits on a fence before a resource can be dropped; the window's frames in flight
//! ([`Frames`]) wait on their frame's fence, or the viewer waits for idle (see `viewer::present`).

mod buffer;
pub mod census;
mod command;
mod device;
mod error;
mod frames;
mod image;
mod physical;
mod pipeline;
mod query;
mod swapchain;

pub use buffer::{Buffer, BufferDesc};
pub use command::{Access, Cmd, CommandPool, access};
pub use device::{Device, DeviceDesc, DeviceInfo, ValidationLog, list_devices};
pub use frames::{
    FRAME_TIMESTAMPS, FrameCmd, FrameTimes, Frames, Stamp, cmd_begin_rendering, cmd_end_rendering,
};
pub use image::{Image, ImageDesc, ImageKind, Sampler, color_range};
pub use pipeline::{ComputePipeline, DescriptorSet, SPEC_FLAGS, SetLayout};
pub use query::TimestampPool;
pub use swapchain::{Acquired, Presented, Surface, Swapchain, surface_extensions};

pub use ash::vk as raw;
pub use gpu_allocator::MemoryLocation;
