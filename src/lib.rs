//! vkvol: a volume renderer on raw Vulkan.
//!
//! The core is a compute shader that ray-marches a 3D texture into a storage image. The math it
//! follows is fixed by the render contract (`SPEC.md`): [`scene`] holds the scene file and the
//! camera and model math, [`volume`] the data, [`transfer`] the transfer function, [`reference`] a
//! CPU renderer in f64 that is the oracle for every GPU pass, [`vk`] the only code that calls
//! Vulkan, [`render`] the passes and the headless renderer, and [`viewer`] the interactive
//! window (the only code that touches winit and egui).
#![deny(unsafe_op_in_unsafe_fn)]
#![warn(missing_docs)]

pub mod error;
pub mod frame;
pub mod open;
pub mod output;
pub mod reference;
pub mod render;
pub mod scene;
pub mod study;
pub mod transfer;
pub mod viewer;
pub mod vk;
pub mod volume;

pub use error::{Error, Result};

/// Loads (or generates) the volume a scene names, with the scene's `volume.load` options.
/// To share loads between scenes, use [`volume::cache::Cache::load_scene`] instead.
///
/// # Errors
/// [`Error::Volume`] when the file cannot be read or is malformed (or is a plain PNG image, not
/// an atlas), [`Error::Scene`] for bad load options.
pub fn load_scene_volume(scene: &scene::Scene) -> Result<volume::Volume> {
    if let Some(syn) = &scene.volume.synthetic {
        return volume::synthetic::generate(syn.kind, syn.n.get(), syn.spacing.get());
    }
    match scene.volume_path() {
        Some(path) => {
            let volume = volume::formats::load(&path, &scene.load_options()?)?;
            open::check_not_plain_image(&volume, &path)?;
            Ok(volume)
        }
        None => Err(Error::scene("volume", "no volume given")),
    }
}

/// Takes a volume's own defaults into `scene`: a volume placed in the patient (DICOM) stands as
/// the patient in the world (`model.rotation_deg`, see [`volume::PatientFrame`]) and opens in
/// the file's WindowCenter/WindowWidth (`volume.window`). Other volumes leave the scene as it
/// is. For scenes built around a bare volume file (the viewer); a scene file states its own.
pub fn apply_volume_defaults(scene: &mut scene::Scene, volume: &volume::Volume) {
    let Some(p) = &volume.patient else {
        return;
    };
    scene.model.rotation_deg = p.rotation_deg();
    let max = match volume.voxels {
        volume::Voxels::U8(_) => 255.0,
        volume::Voxels::U16(_) => 65535.0,
    };
    if let Some(window) = p.density_window(max).filter(|[lo, hi]| hi > lo) {
        scene.volume.window = window;
    }
}
