//! What `vkvol render VOLUME` and `vkvol view VOLUME` show for a volume file given without a
//! scene: the matching preset from `scenes/` when one is known for the file, else a transfer
//! function made from the volume's histogram ([`crate::transfer::auto`]). Also tells a scene
//! file from a volume file. No Vulkan.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::scene::{LoadDesc, OpacityCorrection, Scene};
use crate::transfer::auto;
use crate::volume::Volume;

/// A scene made for a volume file, and how it was made.
#[derive(Debug)]
pub struct Opened {
    /// The scene to render.
    pub scene: Scene,
    /// One line for the user: which preset, or what the histogram gave.
    pub how: String,
    /// The volume, when it had to be loaded to choose the transfer function.
    pub volume: Option<Volume>,
}

/// The folder of preset scenes: `VKVOL_SCENES`, else `scenes/` in the source tree.
pub fn scenes_dir() -> PathBuf {
    match std::env::var_os("VKVOL_SCENES") {
        Some(dir) => PathBuf::from(dir),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenes"),
    }
}

/// True when `path` is a scene file: a `.json` name, or text that starts with `{`.
pub fn is_scene_file(path: &Path) -> bool {
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("json"))
    {
        return true;
    }
    let mut head = [0u8; 64];
    let n = std::fs::File::open(path)
        .and_then(|mut f| std::io::Read::read(&mut f, &mut head))
        .unwrap_or(0);
    head[..n]
        .iter()
        .find(|b| !b.is_ascii_whitespace())
        .is_some_and(|&b| b == b'{')
}

/// The name a file is matched on: lowercase, up to the first dot (`aneurism.raw.gz` and
/// `aneurism.json`'s volume `aneurism.raw.gz` both give `aneurism`).
fn stem(path: &Path) -> String {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    name.split('.').next().unwrap_or_default().to_string()
}

/// The dataset preset in `scenes_dir` whose volume is `volume`'s file: the same file name
/// (case-insensitive), else the same name up to the first dot. Isosurface and study scenes
/// (`iso_*`, `study_*`) are not dataset presets.
pub fn find_preset(volume: &Path, scenes_dir: &Path) -> Option<(PathBuf, Scene)> {
    let name = volume.file_name()?.to_string_lossy().to_lowercase();
    let mut files: Vec<PathBuf> = std::fs::read_dir(scenes_dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .filter(|p| {
            let n = p.file_name().map(|n| n.to_string_lossy().into_owned());
            n.is_some_and(|n| !n.starts_with("iso_") && !n.starts_with("study_"))
        })
        .collect();
    files.sort();
    let scenes: Vec<(PathBuf, Scene, PathBuf)> = files
        .into_iter()
        .filter_map(|p| {
            let scene = Scene::load(&p).ok()?;
            let v = scene.volume.path.clone()?;
            Some((p, scene, v))
        })
        .collect();
    let exact = scenes.iter().position(|(_, _, v)| {
        v.file_name()
            .is_some_and(|n| n.to_string_lossy().to_lowercase() == name)
    });
    let loose = || scenes.iter().position(|(_, _, v)| stem(v) == stem(volume));
    let i = exact.or_else(loose)?;
    let (p, s, _) = scenes.into_iter().nth(i)?;
    Some((p, s))
}

/// Fails for a PNG read as one plain 2D image (no atlas grid in its name or options): a render
/// or a photo passed as a volume.
///
/// # Errors
/// [`Error::Volume`] saying how to mark a real atlas.
pub fn check_not_plain_image(volume: &Volume, path: &Path) -> Result<()> {
    if volume
        .info
        .format
        .starts_with(crate::volume::formats::PLAIN_PNG)
    {
        return Err(Error::volume(
            path,
            "is a plain 2D PNG image, not a slice atlas: an atlas's name ends in _C_R \
             (tile columns and rows, e.g. teapot_16_16.png), or a scene gives \
             volume.load.atlas_grid",
        ));
    }
    Ok(())
}

/// The scene for a volume file without a scene: its preset when one is known, else the
/// histogram's transfer function, with `load` as the `volume.load` block. Relative paths in
/// the result resolve against the file's folder.
///
/// # Errors
/// [`Error::Io`] / [`Error::Volume`] when the file cannot be read (only loaded without a
/// preset), [`Error::Volume`] for a plain PNG image.
pub fn scene_for_volume(path: &Path, load: Option<LoadDesc>, scenes_dir: &Path) -> Result<Opened> {
    let absolute = std::path::absolute(path).map_err(|e| Error::io(path, e))?;
    if !absolute.exists() {
        return Err(Error::io(
            path,
            std::io::Error::from(std::io::ErrorKind::NotFound),
        ));
    }
    let base_dir = absolute
        .parent()
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    if let Some((preset, mut scene)) = find_preset(&absolute, scenes_dir) {
        scene.volume.path = Some(absolute);
        scene.base_dir = base_dir;
        if load.is_some() {
            scene.volume.load = load;
        }
        return Ok(Opened {
            scene,
            how: format!("the preset {}", preset.display()),
            volume: None,
        });
    }
    let mut scene = Scene {
        base_dir,
        ..Scene::default()
    };
    scene.volume.path = Some(absolute);
    scene.volume.load = load;
    scene.camera.eye = [2.2, 1.9, 2.2];
    scene.background = [0.05, 0.05, 0.08];
    scene.render.opacity_correction = Some(OpacityCorrection {
        reference_step: 0.01,
    });
    let volume = crate::load_scene_volume(&scene)?;
    let chosen = auto::from_voxels(&volume.voxels);
    scene.volume.window = chosen.window;
    scene.transfer_function = chosen.tf.clone();
    let mut how = format!(
        "no preset for this file; transfer function from its histogram: {}",
        chosen.describe()
    );
    if volume.patient.is_some() {
        // A DICOM series: upright in the world, and its own WindowCenter/Width when it has one.
        let before = scene.volume.window;
        crate::apply_volume_defaults(&mut scene, &volume);
        if scene.volume.window != before {
            how = format!(
                "no preset for this file; the series' window {:.4}..{:.4} and a ramp over it",
                scene.volume.window[0], scene.volume.window[1]
            );
        }
    }
    scene.validate()?;
    Ok(Opened {
        scene,
        how,
        volume: Some(volume),
    })
}
