//! The scene file (SPEC §1): what one image needs and nothing more, and its validation.
//!
//! A [`Scene`] is read from JSON with every key optional (defaults are SPEC's) and unknown keys
//! rejected. [`Scene::validate`] checks every number and names the key and the allowed range on
//! failure. The camera and model math lives in [`camera`]. No Vulkan, no file formats: the
//! scene describes its volume (a path with a `volume.load` block, or an analytic field, in the
//! words of [`crate::voxel`]) and never loads it; [`crate::open`] turns the description into
//! the volume module's request.

pub mod camera;
mod file;
pub mod jitter;
pub mod steps;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, readable};
use crate::transfer::TransferFunction;
use crate::voxel::{Endian, FieldKind, SourceType, parse_type};
pub use jitter::Jitter;

/// One scene: one volume, one transfer function, one camera, one light, one clip plane.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scene {
    /// The volume and its value window.
    pub volume: VolumeDesc,
    /// Placement of the volume's unit cube in the world.
    pub model: Model,
    /// The pinhole camera and the image size.
    pub camera: Camera,
    /// Background colour, each channel in [0, 1].
    pub background: [f64; 3],
    /// Render mode and ray-march settings.
    pub render: RenderSettings,
    /// Density to colour and opacity.
    pub transfer_function: TransferFunction,
    /// The clip plane.
    pub clip: Clip,
    /// Isosurface settings.
    pub iso: Iso,
    /// The one point light.
    pub light: Light,
    /// Folder that relative paths are resolved against (the scene file's folder).
    #[serde(skip)]
    pub base_dir: PathBuf,
}

/// Where the voxels come from, and the value window.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VolumeDesc {
    /// A volume file, relative to the scene file.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub path: Option<PathBuf>,
    /// An analytic volume.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub synthetic: Option<SyntheticDesc>,
    /// `[lo, hi]`: density `d = clamp((v - lo) / (hi - lo), 0, 1)` of the normalized value `v`.
    pub window: [f64; 2],
    /// How to read the file (raw layout, atlas layout, downsampling); absent: as the file says.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub load: Option<LoadDesc>,
}

/// `volume.load`: the scene-file form of the loader's options
/// ([`crate::volume::formats::LoadOptions`], made by [`LoadDesc::to_options`] in
/// [`crate::open`]). Every key is optional.
///
/// ```json
/// "load": { "dims": [256, 256, 256], "type": "uint16", "endian": "big", "header_skip": 0,
///           "spacing": [1, 1, 2], "atlas_grid": [16, 16], "atlas_slices": 178,
///           "atlas_channel": 3, "downsample": 2, "series": "2" }
/// ```
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoadDesc {
    /// Raw files: voxel counts (nx, ny, nz).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dims: Option<[u32; 3]>,
    /// Raw files: sample type (`uint8`, `int16`, `float32`, ... or the C names).
    #[serde(rename = "type", skip_serializing_if = "Option::is_none")]
    pub source_type: Option<String>,
    /// Raw files: `little` or `big`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub endian: Option<String>,
    /// Raw files: bytes to skip before the voxels.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub header_skip: Option<u64>,
    /// Any file: voxel spacing replacing the file's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spacing: Option<[f64; 3]>,
    /// Atlases: tile grid (columns, rows).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub atlas_grid: Option<[u32; 2]>,
    /// Atlases: number of slices.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub atlas_slices: Option<u32>,
    /// Atlases: PNG channel holding the data (0..3).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub atlas_channel: Option<u8>,
    /// Box-filter factor per axis (1: none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub downsample: Option<u32>,
    /// DICOM folders with several series: the SeriesInstanceUID or its 1-based number.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub series: Option<String>,
    /// OME-Zarr images with a `t` axis: the time point (0 by default; checked against the file
    /// when it is opened).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t: Option<u32>,
    /// OME-Zarr images with a `c` axis: the channel (0 by default; checked against the file).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub c: Option<u32>,
}

/// The largest `volume.load.downsample` factor.
pub const MAX_DOWNSAMPLE: u32 = 64;

/// A `volume.load` block's words, checked and typed.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckedLoad {
    /// `type`, parsed.
    pub source_type: Option<SourceType>,
    /// `endian`, parsed.
    pub endian: Option<Endian>,
    /// `downsample`, 1 when absent.
    pub downsample: u32,
}

impl LoadDesc {
    /// Checks every key of this block and types the words; errors name `volume.load.<key>`.
    ///
    /// # Errors
    /// [`Error::Scene`] for an unknown type or byte order, a zero dimension, a bad spacing,
    /// an atlas channel past 3 or a downsample factor outside [1, 64].
    pub fn check(&self) -> Result<CheckedLoad> {
        let key = |k: &str| format!("volume.load.{k}");
        if let Some(i) = self.dims.and_then(|d| d.iter().position(|&n| n == 0)) {
            return Err(Error::scene(
                format!("volume.load.dims[{i}]"),
                "0 is outside [1, 4294967295]",
            ));
        }
        let source_type = match &self.source_type {
            None => None,
            Some(t) => Some(parse_type(t).ok_or_else(|| {
                Error::scene(
                    key("type"),
                    format!(
                        "unknown sample type `{t}`: use uint8, int8, uint16, int16, uint32, \
                         int32, float32 or float64"
                    ),
                )
            })?),
        };
        let endian = match self.endian.as_deref() {
            None => None,
            Some("little") => Some(Endian::Little),
            Some("big") => Some(Endian::Big),
            Some(e) => {
                return Err(Error::scene(
                    key("endian"),
                    format!("`{e}` is not `little` or `big`"),
                ));
            }
        };
        if let Some(spacing) = self.spacing {
            for (i, s) in spacing.iter().enumerate() {
                // From the smallest normal number, as every other "> 0" in the scene check.
                if !(s.is_finite() && *s >= f64::MIN_POSITIVE) {
                    return Err(Error::scene(
                        format!("volume.load.spacing[{i}]"),
                        format!(
                            "{} must be finite and > 0 (at least {})",
                            readable(*s),
                            readable(f64::MIN_POSITIVE)
                        ),
                    ));
                }
            }
        }
        if let Some(i) = self.atlas_grid.and_then(|g| g.iter().position(|&n| n == 0)) {
            return Err(Error::scene(
                format!("volume.load.atlas_grid[{i}]"),
                "0 is outside [1, 4294967295]",
            ));
        }
        if self.atlas_slices == Some(0) {
            return Err(Error::scene(
                key("atlas_slices"),
                "0 is outside [1, 4294967295]",
            ));
        }
        if let Some(c) = self.atlas_channel.filter(|&c| c > 3) {
            return Err(Error::scene(
                key("atlas_channel"),
                format!("{c} is outside [0, 3] (0 = red or gray, 3 = alpha)"),
            ));
        }
        let downsample = self.downsample.unwrap_or(1);
        if !(1..=MAX_DOWNSAMPLE).contains(&downsample) {
            return Err(Error::scene(
                key("downsample"),
                format!("{downsample} is outside [1, {MAX_DOWNSAMPLE}]"),
            ));
        }
        Ok(CheckedLoad {
            source_type,
            endian,
            downsample,
        })
    }
}

/// An analytic volume: `{"kind": "sphere", "n": 64, "spacing": [1, 1, 2]}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SyntheticDesc {
    /// Which field.
    pub kind: FieldKind,
    /// Voxel counts: one size for a cube, or three.
    pub n: OneOrThree<u32>,
    /// Voxel spacing: one value or three (default 1).
    #[serde(default = "one_spacing")]
    pub spacing: OneOrThree<f64>,
}

fn one_spacing() -> OneOrThree<f64> {
    OneOrThree::One(1.0)
}

/// A value given once for all three axes, or per axis.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum OneOrThree<T> {
    /// The same on every axis.
    One(T),
    /// Per axis.
    Three([T; 3]),
}

impl<T: Copy> OneOrThree<T> {
    /// The three per-axis values.
    pub fn get(&self) -> [T; 3] {
        match *self {
            OneOrThree::One(v) => [v; 3],
            OneOrThree::Three(v) => v,
        }
    }
}

/// World placement: world = T * R * S(scale * e) * U (SPEC §2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Model {
    /// Translation T.
    pub translation: [f64; 3],
    /// Rotation R in degrees: about X first, then Y, then Z.
    pub rotation_deg: [f64; 3],
    /// Uniform scale of the box.
    pub scale: f64,
}

/// A pinhole camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Camera {
    /// Eye position (world).
    pub eye: [f64; 3],
    /// Point looked at (world).
    pub target: [f64; 3],
    /// Up hint (world).
    pub up: [f64; 3],
    /// Vertical field of view, degrees, in (0, 180).
    pub fov_y_deg: f64,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
}

/// How rays are marched and composited.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderSettings {
    /// `dvr`, `mip` or `iso`.
    pub mode: Mode,
    /// Step length in world units.
    pub step: f64,
    /// Upper bound on samples per ray.
    pub max_steps: u32,
    /// Stop once accumulated opacity reaches this.
    pub early_termination: f64,
    /// Samples with `d <= threshold` add nothing (the isovalue in `iso`).
    pub threshold: f64,
    /// Multiplies the composited colour.
    pub intensity: f64,
    /// Multiplies the composited colour (rgb) per channel; alpha is kept for the lab's layout.
    pub color: [f64; 4],
    /// `tf` or `gray`.
    pub classification: Classification,
    /// Start offsets (SPEC §3): `false`, `true` or `"ign"` (interleaved gradient noise),
    /// `"blue_noise"`.
    pub jitter: Jitter,
    /// `null` (off) or `{"reference_step": s}`.
    pub opacity_correction: Option<OpacityCorrection>,
    /// Pre-integrated classification.
    pub preintegrated: bool,
    /// Skip empty bricks (an optimization: the image does not change).
    pub empty_space_skipping: bool,
    /// SPEC §3b: the bound `E` (output units) on the change adaptive sampling may make to a
    /// pixel against the lattice image; `0` is the lattice of SPEC §3 exactly.
    pub adaptive_error: f64,
    /// SPEC §4b: Phong lighting of every visible DVR sample; `null` leaves samples unlit.
    pub shading: Option<Shading>,
    /// SPEC §3c: the bound `E` (output units) on the image's error against the exact integral;
    /// `0` leaves the steps to `step` and `adaptive_error`.
    #[serde(skip_serializing_if = "is_zero")]
    pub integral_error: f64,
    /// SPEC §8: the level every sample reads (`0`, the volume itself; an integer) or `"auto"`.
    #[serde(skip_serializing_if = "LodSetting::is_zero")]
    pub lod: LodSetting,
    /// SPEC §8: added to `"auto"`'s level (an integer).
    #[serde(skip_serializing_if = "is_zero_i32")]
    pub lod_bias: i32,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

fn is_zero_i32(v: &i32) -> bool {
    *v == 0
}

/// `render.lod` (SPEC §8) as the file spells it: a level number or the word `"auto"`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum LodSetting {
    /// Level `min(l, last)` everywhere.
    Level(u32),
    /// The distance rule.
    Named(LodWord),
}

/// The one word `render.lod` takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LodWord {
    /// `"auto"`.
    Auto,
}

impl Default for LodSetting {
    fn default() -> Self {
        LodSetting::Level(0)
    }
}

impl LodSetting {
    fn is_zero(&self) -> bool {
        *self == LodSetting::Level(0)
    }
}

/// `render.shading` (SPEC §4b): the Phong coefficients for shaded DVR.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Shading {
    /// ka: scales the light's ambient colour.
    pub ambient: f64,
    /// kd: scales the light's diffuse colour.
    pub diffuse: f64,
    /// ks: scales the light's specular colour.
    pub specular: f64,
    /// The specular exponent n.
    pub shininess: f64,
    /// Central-difference offset in U; `null` takes `iso.gradient_h`.
    pub gradient_h: Option<f64>,
    /// Where gradients come from: `on_the_fly` (SPEC 4b: central differences of the trilinear
    /// field at each sample, six reads) or `precomputed` (central differences at the voxels,
    /// built once on the GPU, read trilinearly: one read, 8 bytes a voxel, an approximation).
    #[serde(skip_serializing_if = "GradientSource::is_on_the_fly")]
    pub gradients: GradientSource,
    /// `[lo, hi]`: opacity scaled by `clamp((|g| - lo) / (hi - lo), 0, 1)` (boundary emphasis,
    /// `|g|` in density per unit of U); `null` leaves opacity alone.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gradient_opacity: Option<[f64; 2]>,
}

/// `render.shading.gradients`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GradientSource {
    /// SPEC 4b: central differences of the trilinear density at each sample.
    #[default]
    OnTheFly,
    /// Central differences at the voxels (offset one voxel), interpolated trilinearly.
    Precomputed,
}

impl GradientSource {
    fn is_on_the_fly(&self) -> bool {
        *self == GradientSource::OnTheFly
    }
}

impl Default for Shading {
    fn default() -> Self {
        Shading {
            ambient: 0.2,
            diffuse: 0.7,
            specular: 0.2,
            shininess: 10.0,
            gradient_h: None,
            gradients: GradientSource::OnTheFly,
            gradient_opacity: None,
        }
    }
}

/// Render mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Direct volume rendering (front-to-back compositing).
    Dvr,
    /// Maximum intensity projection.
    Mip,
    /// First-hit isosurface with Phong lighting.
    Iso,
}

impl Mode {
    /// The name the scene file uses (`dvr`, `mip`, `iso`).
    pub fn name(self) -> &'static str {
        match self {
            Mode::Dvr => "dvr",
            Mode::Mip => "mip",
            Mode::Iso => "iso",
        }
    }
}

/// How a density becomes a colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Classification {
    /// Through the transfer function's LUT.
    Tf,
    /// `(d, d, d, d)`.
    Gray,
}

/// Opacity correction for a step that differs from the one the TF was designed for.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OpacityCorrection {
    /// The step at which the TF's alpha is meant.
    pub reference_step: f64,
}

/// The clip plane `a x + b y + c z + d > 0` (in U) hides a sample.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Clip {
    /// On or off.
    pub enabled: bool,
    /// `(a, b, c, d)`.
    pub plane: [f64; 4],
}

/// Isosurface settings (SPEC §6).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Iso {
    /// Central-difference offset in U.
    pub gradient_h: f64,
    /// Bisection halvings that refine a hit.
    pub refine_steps: u32,
    /// Show normals as colours.
    pub show_normals: bool,
    /// With `tf`, candidates whose LUT alpha is below this are skipped.
    pub min_alpha: f64,
    /// `hardware` (the sampler's weights) or `exact` (f32 weights in the shader).
    pub gradient_filter: GradientFilter,
    /// Phong material.
    pub material: Material,
}

/// Which trilinear filter the gradient uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GradientFilter {
    /// The texture unit's fixed-point weights.
    Hardware,
    /// Eight texel fetches with f32 weights.
    Exact,
}

/// Phong material coefficients.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Material {
    /// ka.
    pub ambient: [f64; 3],
    /// kd.
    pub diffuse: [f64; 3],
    /// ks.
    pub specular: [f64; 3],
    /// Specular exponent.
    pub shininess: f64,
}

/// The one point light.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Light {
    /// Position (world).
    pub position: [f64; 3],
    /// La.
    pub ambient: [f64; 3],
    /// Ld.
    pub diffuse: [f64; 3],
    /// Ls.
    pub specular: [f64; 3],
    /// Shaded DVR: the light sits at the eye (`L = V`), ignoring `position`.
    pub headlight: bool,
}

impl Default for Scene {
    fn default() -> Self {
        Scene {
            volume: VolumeDesc::default(),
            model: Model::default(),
            camera: Camera::default(),
            background: [0.0; 3],
            render: RenderSettings::default(),
            transfer_function: TransferFunction::default(),
            clip: Clip::default(),
            iso: Iso::default(),
            light: Light::default(),
            base_dir: PathBuf::from("."),
        }
    }
}

impl Default for VolumeDesc {
    fn default() -> Self {
        VolumeDesc {
            path: None,
            synthetic: None,
            window: [0.0, 1.0],
            load: None,
        }
    }
}

impl Default for Model {
    fn default() -> Self {
        Model {
            translation: [0.0; 3],
            rotation_deg: [0.0; 3],
            scale: 1.0,
        }
    }
}

impl Default for Camera {
    fn default() -> Self {
        Camera {
            eye: [0.0, 0.0, 3.5],
            target: [0.0; 3],
            up: [0.0, 1.0, 0.0],
            fov_y_deg: 45.0,
            width: 512,
            height: 512,
        }
    }
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            mode: Mode::Dvr,
            step: 0.01,
            max_steps: 100_000,
            early_termination: 0.99,
            threshold: 0.0,
            intensity: 1.0,
            color: [1.0; 4],
            classification: Classification::Tf,
            jitter: Jitter::Off,
            opacity_correction: None,
            preintegrated: false,
            empty_space_skipping: true,
            adaptive_error: 0.0,
            shading: None,
            integral_error: 0.0,
            lod: LodSetting::Level(0),
            lod_bias: 0,
        }
    }
}

impl RenderSettings {
    /// The level choice `render.lod` and `render.lod_bias` make (SPEC §8).
    pub fn lod_policy(&self) -> crate::policy::lod::Lod {
        match self.lod {
            LodSetting::Level(l) => crate::policy::lod::Lod::Fixed(l),
            LodSetting::Named(LodWord::Auto) => crate::policy::lod::Lod::Auto {
                bias: self.lod_bias,
            },
        }
    }

    /// The step the TF's opacity is meant for: `opacity_correction.reference_step`, or the step
    /// itself without opacity correction (then TF opacity is per sample, as the lab had it).
    pub fn absorption_reference_step(&self) -> f64 {
        self.opacity_correction
            .as_ref()
            .map_or(self.step, |oc| oc.reference_step)
    }
}

impl Default for Clip {
    fn default() -> Self {
        Clip {
            enabled: false,
            plane: [0.0, 0.0, 1.0, 0.0],
        }
    }
}

impl Default for Iso {
    fn default() -> Self {
        Iso {
            gradient_h: 0.01,
            refine_steps: 0,
            show_normals: false,
            min_alpha: 1.0,
            gradient_filter: GradientFilter::Hardware,
            material: Material::default(),
        }
    }
}

impl Default for Material {
    fn default() -> Self {
        Material {
            ambient: [1.0; 3],
            diffuse: [1.0; 3],
            specular: [1.0; 3],
            shininess: 256.0,
        }
    }
}

impl Default for Light {
    fn default() -> Self {
        Light {
            position: [2.0, 2.0, 2.0],
            ambient: [0.1; 3],
            diffuse: [1.0; 3],
            specular: [1.0; 3],
            headlight: false,
        }
    }
}

/// The largest image side we accept (a 16k image is already 1 GiB in RGBA32F).
pub const MAX_IMAGE_SIDE: u32 = 16384;
/// The largest synthetic volume side: 65536 (a 2^48-voxel field is only ever paged; whether a
/// field is held whole or paged is decided from its size against the budgets, SPEC 8).
pub const MAX_SYNTHETIC_SIDE: u32 = 65536;

impl Scene {
    /// Reads and validates a scene file; relative paths resolve against its folder.
    ///
    /// # Errors
    /// [`Error::Io`] when the file cannot be read, [`Error::Scene`] for bad JSON or values.
    pub fn load(path: &Path) -> Result<Scene> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            if e.kind() == std::io::ErrorKind::InvalidData {
                Error::io(
                    path,
                    std::io::Error::other("not a text file, so not a scene file (JSON)"),
                )
            } else {
                Error::io(path, e)
            }
        })?;
        let base_dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
        Scene::parse(&text, base_dir, path)
    }

    /// Parses and validates scene JSON; relative paths resolve against `base_dir`. JSON errors
    /// name the file as `(file)`; [`Scene::load`] names the real one.
    ///
    /// # Errors
    /// [`Error::SceneFile`] for bad JSON or unknown keys, [`Error::Scene`] for bad values.
    pub fn from_json(text: &str, base_dir: PathBuf) -> Result<Scene> {
        Scene::parse(text, base_dir, Path::new("(file)"))
    }

    fn parse(text: &str, base_dir: PathBuf, name: &Path) -> Result<Scene> {
        let mut scene: Scene =
            serde_json::from_str(text).map_err(|e| file::json_error(name, text, &e))?;
        scene.base_dir = base_dir;
        scene.validate()?;
        Ok(scene)
    }

    /// The scene as pretty JSON (what `Scene::from_json` reads back to the same scene).
    pub fn to_json(&self) -> String {
        // A Scene holds only plain numbers, strings and enums: serializing cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// The built-in default scene: a Marschner-Lobb volume with a banded transfer function,
    /// seen from above at an angle. Needs no files.
    pub fn builtin_default() -> Scene {
        let mut scene = Scene::default();
        scene.volume.synthetic = Some(SyntheticDesc {
            kind: FieldKind::MarschnerLobb,
            n: OneOrThree::One(64),
            spacing: OneOrThree::One(1.0),
        });
        scene.camera.eye = [2.9, 2.1, 2.9];
        scene.camera.target = [0.0, -0.15, 0.0];
        scene.model.rotation_deg = [-90.0, 0.0, 0.0];
        scene.transfer_function = TransferFunction::default_banded();
        scene.background = [0.05, 0.05, 0.08];
        scene.render.opacity_correction = Some(OpacityCorrection {
            reference_step: 0.01,
        });
        scene
    }

    /// The volume file path resolved against the scene's folder.
    pub fn volume_path(&self) -> Option<PathBuf> {
        self.volume.path.as_ref().map(|p| {
            // An `http(s)://` URL (an OME-Zarr on a server) is not a file under base_dir.
            let text = p.to_string_lossy().to_ascii_lowercase();
            if p.is_absolute() || text.starts_with("http://") || text.starts_with("https://") {
                p.clone()
            } else {
                self.base_dir.join(p)
            }
        })
    }

    /// Checks every value; the error names the key and the allowed range.
    ///
    /// # Errors
    /// [`Error::Scene`] for the first bad value found.
    pub fn validate(&self) -> Result<()> {
        validate::scene(self)
    }
}

mod validate;
