//! Pure policies that both the GPU renderer ([`crate::render`]) and the CPU reference
//! ([`crate::reference`]) follow, so that the reference never imports the renderer it checks:
//! level choice (SPEC §8), steps chosen against the integral (SPEC §3c), the passes by name,
//! empty-space skipping's brick grid and masks, and adaptive strides. No Vulkan, no I/O.

pub mod integral;
pub mod lod;
pub mod pass;
pub mod skipping;
pub mod stride;
