//! Pure policies that both the GPU renderer ([`crate::render`]) and the CPU reference
//! ([`crate::reference`]) follow, so that the reference never imports the renderer it checks:
//! level choice (SPEC §8) and steps chosen against the integral (SPEC §3c). No Vulkan, no I/O.

pub mod integral;
pub mod lod;
