//! vkvol: a volume renderer on raw Vulkan.
//!
//! The core is a compute shader that ray-marches a 3D texture into a storage image. The math it
//! follows is fixed by the render contract (`SPEC.md`): [`scene`] holds the scene file and the
//! camera and model math, [`volume`] the data, [`transfer`] the transfer function, [`reference`] a
//! CPU renderer in f64 that is the oracle for every GPU pass, [`vk`] the only code that calls
//! Vulkan, and [`render`] the passes and the headless renderer.
#![deny(unsafe_op_in_unsafe_fn)]
#![warn(missing_docs)]

pub mod error;
pub mod volume;

pub use error::{Error, Result};
