//! vkvol: a volume renderer on raw Vulkan.
//!
//! The core is a compute shader that ray-marches a 3D texture into a storage image. The math it
//! follows is fixed by the render contract (`SPEC.md`): [`scene`] holds the scene file and the
//! camera and model math, [`volume`] the data, [`transfer`] the transfer function, [`reference`](mod@reference) a
//! CPU renderer in f64 that is the oracle for every GPU pass, [`vk`] the only code that calls
//! Vulkan, [`render`] the passes and the headless renderer, and [`viewer`] the interactive
//! window (the only code that touches winit and egui). [`voxel`] holds the words a volume is
//! described in (sample types, byte orders, analytic fields), below both `scene` and `volume`;
//! [`open`] is the one bridge from a scene's description to a loaded volume, above both.
#![deny(unsafe_op_in_unsafe_fn)]
#![warn(missing_docs)]

pub mod error;
pub mod frame;
pub mod open;
pub mod output;
pub mod policy;
pub mod reference;
pub mod render;
pub mod scene;
pub mod study;
pub mod transfer;
pub mod viewer;
pub mod vk;
pub mod volume;
pub mod voxel;

pub use error::{Error, Result};

pub use open::{apply_volume_defaults, load_scene_volume};
