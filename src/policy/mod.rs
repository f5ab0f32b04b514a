//! Pure policies that both the GPU renderer ([`crate::render`]) and the CPU reference
//! ([`crate::reference`]) follow, so that the reference never imports the renderer it checks:
//! level choice (SPEC §8) today. No Vulkan, no I/O.

pub mod lod;
