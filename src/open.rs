//! The one bridge from a scene to a volume, and what `vkvol render VOLUME` and `vkvol view
//! VOLUME` show for a volume file given without a scene.
//!
//! [`crate::scene`] describes a volume (a path and its `volume.load` block, or an analytic
//! field) and [`crate::volume`] loads one; neither imports the other, so the mapping between
//! them needs a room above both, and this is it: [`volume_key`] turns a scene's volume section
//! into the volume module's own request, a [`VolumeKey`] (the canonical path with the
//! [`LoadOptions`], or the field), and [`VolumeKey::load`] is the only loading there is:
//! [`load_scene_volume`] calls it directly, [`Cache::load_scene`] and the viewer's loader
//! through the cache. It lives here rather than in `lib.rs` because `open` already stands above
//! both (it builds scenes for volume files), so the crate root stays a list of modules.
//!
//! For a bare volume file: the matching preset from `scenes/` when one is known for the file,
//! else a transfer function made from the volume's histogram ([`crate::transfer::auto`]). Also
//! tells a scene file from a volume file. No Vulkan.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::scene::{LoadDesc, OpacityCorrection, Scene};
use crate::transfer::{TransferFunction, auto};
use crate::volume::cache::{Cache, VolumeKey};
use crate::volume::formats::LoadOptions;
use crate::volume::pyramid::PyramidDesc;
use crate::volume::sources;
use crate::volume::{Volume, Voxels};

impl LoadDesc {
    /// The loader options this block asks for, checked; errors name `volume.load.<key>`.
    ///
    /// # Errors
    /// As [`LoadDesc::check`]: [`Error::Scene`] for an unknown type or byte order, a zero
    /// dimension, a bad spacing, an atlas channel past 3 or a downsample factor outside [1, 64].
    pub fn to_options(&self) -> Result<LoadOptions> {
        let checked = self.check()?;
        Ok(LoadOptions {
            dims: self.dims,
            source_type: checked.source_type,
            endian: checked.endian,
            spacing: self.spacing,
            header_skip: self.header_skip.unwrap_or(0),
            atlas_grid: self.atlas_grid,
            atlas_slices: self.atlas_slices,
            atlas_channel: self.atlas_channel,
            downsample: checked.downsample,
            series: self.series.clone(),
            t: self.t,
            c: self.c,
        })
    }
}

impl Scene {
    /// The loader options `volume.load` asks for (the defaults without it).
    ///
    /// # Errors
    /// [`Error::Scene`] naming the bad `volume.load` key.
    pub fn load_options(&self) -> Result<LoadOptions> {
        match &self.volume.load {
            Some(load) => load.to_options(),
            None => Ok(LoadOptions::default()),
        }
    }
}

/// The volume `scene` names, as the volume module's request: the analytic field, or the file
/// (resolved against the scene's folder, canonical when it exists so two spellings of one file
/// share a cache entry; a missing file keeps its spelling and fails in [`VolumeKey::load`] with
/// the loader's own message) with the `volume.load` options.
///
/// # Errors
/// [`Error::Scene`] when the scene names no volume or bad load options.
pub fn volume_key(scene: &Scene) -> Result<VolumeKey> {
    if let Some(syn) = &scene.volume.synthetic {
        return Ok(VolumeKey::Synthetic {
            kind: syn.kind,
            n: syn.n.get(),
            spacing: syn.spacing.get(),
        });
    }
    let path = scene
        .volume_path()
        .ok_or_else(|| Error::scene("volume", "no volume given"))?;
    let options = scene.load_options()?;
    Ok(VolumeKey::file(&path, options.clone()).unwrap_or(VolumeKey::File { path, options }))
}

/// Loads (or generates) the volume a scene names, with the scene's `volume.load` options: the
/// [`VolumeKey::load`] of [`volume_key`], without a cache. To share loads between scenes, use
/// [`Cache::load_scene`] instead.
///
/// # Errors
/// [`Error::Volume`] when the file cannot be read or is malformed (or is a plain PNG image, not
/// an atlas), [`Error::Scene`] for bad load options.
pub fn load_scene_volume(scene: &Scene) -> Result<Volume> {
    volume_key(scene)?.load()
}

impl Cache {
    /// The volume `scene` names, through the cache.
    ///
    /// # Errors
    /// As [`volume_key`] and [`Cache::get_or_load`].
    pub fn load_scene(&self, scene: &Scene) -> Result<Arc<Volume>> {
        self.get_or_load(&volume_key(scene)?)
    }
}

/// Opens the volume `scene` names as a paged brick source, reading headers only (and, for
/// signed or float files, one streamed min/max scan whose reads `host_budget` bounds): no voxel
/// is held whole, so this is where a paged scene's size checks happen.
///
/// # Errors
/// As [`volume_key`] and [`sources::open`].
pub fn open_paged_source(scene: &Scene, host_budget: u64) -> Result<sources::Opened> {
    sources::open(&volume_key(scene)?, host_budget)
}

/// Why `scene` is paged where the user asks for it whatever its size (`--paged`, given as
/// `paged_flag`, or `render.lod` other than 0), or `None`: the rule `vkvol render` and the
/// viewer both apply beside the size checks.
pub fn paging_asked(scene: &Scene, paged_flag: bool) -> Option<&'static str> {
    if paged_flag {
        Some("--paged")
    } else if scene.render.lod_policy() != crate::policy::lod::Lod::Fixed(0) {
        Some("render.lod reads coarser levels")
    } else {
        None
    }
}

/// The level pyramid of the volume `scene` names, from headers alone (no voxel generated or
/// read): what [`crate::volume::budget::would_page`] decides from, before anything loads.
///
/// # Errors
/// As [`volume_key`] and [`PyramidDesc::of_key`].
pub fn paged_desc(scene: &Scene) -> Result<PyramidDesc> {
    PyramidDesc::of_key(&volume_key(scene)?)
}

/// Boxes read across a volume too large to hold whole for its histogram (at most this many
/// boxes of [`SAMPLE_SIDE`]³ voxels: 16 Mi voxels).
const SAMPLE_BOXES: usize = 512;
/// The side of each box [`sampled_voxels`] reads.
const SAMPLE_SIDE: u32 = 32;

/// The paged source of `scene`'s volume when it is too large to hold whole on this machine
/// (its level 0 over half the RAM, or the unpaged loader's voxel limit: decided from the header
/// alone), else `None`.
fn paged_for_opening(scene: &Scene) -> Result<Option<sources::Opened>> {
    let Ok(desc) = paged_desc(scene) else {
        return Ok(None);
    };
    let budgets = crate::volume::budget::Budgets {
        gpu_bytes: u64::MAX,
        host_bytes: crate::volume::budget::default_host_bytes(),
    };
    if !crate::volume::budget::would_page(&desc, u32::MAX, &budgets)?.paged() {
        return Ok(None);
    }
    open_paged_source(scene, budgets.host_bytes).map(Some)
}

/// Up to [`SAMPLE_BOXES`] boxes spread evenly over level 0 of `source`, their voxels together:
/// a histogram's worth of a volume that is never read whole.
fn sampled_voxels(source: &dyn crate::volume::bricks::BrickSource) -> Result<Voxels> {
    use crate::volume::bricks::Region;
    let dims = source.levels()[0];
    // Boxes per axis: 8 where the axis holds 8 boxes, fewer on a short one.
    let per_axis = dims.map(|n| (n / SAMPLE_SIDE).clamp(1, 8));
    let mut all = source
        .precision()
        .buffer(SAMPLE_BOXES * (SAMPLE_SIDE as usize).pow(3));
    let mut part = source.precision().buffer(0);
    for k in 0..per_axis[2] {
        for j in 0..per_axis[1] {
            for i in 0..per_axis[0] {
                let at = |a: usize, b: u32| {
                    let n = u64::from(dims[a]);
                    let side = u64::from(SAMPLE_SIDE.min(dims[a]));
                    // Box b of per_axis[a], centred in its share of the axis.
                    let share = n / u64::from(per_axis[a]);
                    (u64::from(b) * share + share.saturating_sub(side) / 2) as i64
                };
                let region = Region {
                    level: 0,
                    origin: [at(0, i), at(1, j), at(2, k)],
                    size: dims.map(|n| SAMPLE_SIDE.min(n)),
                };
                source.read_region(&region, &mut part)?;
                match (&mut all, &part) {
                    (Voxels::U8(a), Voxels::U8(p)) => a.extend_from_slice(p),
                    (Voxels::U16(a), Voxels::U16(p)) => a.extend_from_slice(p),
                    _ => {
                        return Err(Error::volume(
                            source.name(),
                            "a read came back in another precision than the source's",
                        ));
                    }
                }
            }
        }
    }
    Ok(all)
}

/// Takes a volume's own defaults into `scene`: a volume placed in the patient (DICOM) stands as
/// the patient in the world (`model.rotation_deg`, see [`crate::volume::PatientFrame`]) and
/// opens in the file's WindowCenter/WindowWidth (`volume.window`). Other volumes leave the scene
/// as it is. For scenes built around a bare volume file (the viewer); a scene file states its
/// own.
pub fn apply_volume_defaults(scene: &mut Scene, volume: &Volume) {
    if let Some(d) = &volume.display {
        apply_channel_display(scene, d);
    }
    let Some(p) = &volume.patient else {
        return;
    };
    scene.model.rotation_deg = p.rotation_deg();
    let max = match volume.voxels {
        Voxels::U8(_) => 255.0,
        Voxels::U16(_) => 65535.0,
    };
    if let Some(window) = p.density_window(max).filter(|[lo, hi]| hi > lo) {
        scene.volume.window = window;
    }
}

/// A channel's display settings from the file (OME-Zarr `omero`): its window becomes
/// `volume.window`, and its colour the colour of every transfer-function entry (the opacities
/// stay), as a single-colour lookup table over the window.
fn apply_channel_display(scene: &mut Scene, display: &crate::volume::ChannelDisplay) {
    if let Some(window) = display.window {
        scene.volume.window = window;
    }
    if let Some([r, g, b]) = display.color {
        match &mut scene.transfer_function {
            TransferFunction::Points(points) => {
                for p in points {
                    p.rgba = [r, g, b, p.rgba[3]];
                }
            }
            TransferFunction::Intervals(intervals) => {
                for i in intervals {
                    i.rgba = [r, g, b, i.rgba[3]];
                }
            }
        }
    }
}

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

/// The scene for a volume file without a scene: its preset when one is known, else the
/// histogram's transfer function, with `load` as the `volume.load` block. Relative paths in
/// the result resolve against the file's folder.
///
/// # Errors
/// [`Error::Io`] / [`Error::Volume`] when the file cannot be read (only loaded without a
/// preset), [`Error::Volume`] for a plain PNG image.
pub fn scene_for_volume(path: &Path, load: Option<LoadDesc>, scenes_dir: &Path) -> Result<Opened> {
    let url = crate::volume::zarr::is_url(&path.to_string_lossy());
    let absolute = if url {
        path.to_path_buf()
    } else {
        std::path::absolute(path).map_err(|e| Error::io(path, e))?
    };
    if !url && !absolute.exists() {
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
    if let Some(opened) = paged_for_opening(&scene)? {
        // Too large to hold whole: the transfer function from boxes spread over it, and the
        // distance rule for its levels (SPEC 8), as a big volume file opens.
        let chosen = auto::from_voxels(&sampled_voxels(opened.source.as_ref())?);
        scene.volume.window = chosen.window;
        scene.transfer_function = chosen.tf.clone();
        scene.render.lod = crate::scene::LodSetting::Named(crate::scene::LodWord::Auto);
        scene.validate()?;
        return Ok(Opened {
            scene,
            how: format!(
                "no preset for this file; too large to hold whole, so paged at \"lod\": \"auto\" \
                 with a transfer function from the histogram of {SAMPLE_BOXES} boxes of it: {}",
                chosen.describe()
            ),
            volume: None,
        });
    }
    let volume = load_scene_volume(&scene)?;
    let chosen = auto::from_voxels(&volume.voxels);
    scene.volume.window = chosen.window;
    scene.transfer_function = chosen.tf.clone();
    let mut how = format!(
        "no preset for this file; transfer function from its histogram: {}",
        chosen.describe()
    );
    if let Some(d) = &volume.display {
        apply_channel_display(&mut scene, d);
        how = format!(
            "{how}; the file's omero channel: window {} colour {}",
            d.window
                .map_or("(none)".into(), |[lo, hi]| format!("{lo:.4}..{hi:.4}")),
            d.color.map_or("(none)".into(), |[r, g, b]| format!(
                "[{r:.3}, {g:.3}, {b:.3}]"
            ))
        );
    }
    if volume.patient.is_some() {
        // A DICOM series: upright in the world, and its own WindowCenter/Width when it has one.
        let before = scene.volume.window;
        apply_volume_defaults(&mut scene, &volume);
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
