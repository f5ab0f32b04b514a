//! The per-frame parameter block every pass reads (binding 5, std140), built from a scene.
//!
//! Field for field the `Params` block in `glsl/common.glsl`; a test holds the offsets to the
//! layout naga computed for the shader.

use bytemuck::{Pod, Zeroable};

use crate::scene::camera::View;
use crate::scene::jitter::FrameOffset;
use crate::scene::{Classification, GradientFilter, Jitter, Scene};
use crate::transfer::Lut;

/// Clip plane on.
pub const FLAG_CLIP: u32 = 1;
/// Jitter on.
pub const FLAG_JITTER: u32 = 2;
/// Classify through the LUT (else gray).
pub const FLAG_TF: u32 = 4;
/// Opacity correction on.
pub const FLAG_OPACITY_CORRECTION: u32 = 8;
/// Isosurfaces: paint `N * 0.5 + 0.5` instead of Phong.
pub const FLAG_SHOW_NORMALS: u32 = 16;
/// Isosurfaces: gradients from 8 fetched texels with f32 weights, not the sampler.
pub const FLAG_EXACT_GRADIENT: u32 = 32;
/// Isosurfaces, tests only: write `(t_hit, d_hit, 0, 1)` (RGBA32F) instead of a colour.
pub const FLAG_ISO_DEPTH: u32 = 64;
/// Skip empty bricks (set by the renderer when the scene asks and the pass supports it).
pub const FLAG_SKIP: u32 = 128;
/// Shaded DVR (SPEC §4b).
pub const FLAG_SHADE: u32 = 256;
/// Shaded DVR: the light at the eye.
pub const FLAG_HEADLIGHT: u32 = 512;
/// Adaptive steps (SPEC §3b; set by the renderer for DVR with `adaptive_error > 0`).
pub const FLAG_ADAPTIVE: u32 = 1024;
/// Shaded DVR: opacity scaled by the gradient-magnitude ramp.
pub const FLAG_GRADIENT_OPACITY: u32 = 2048;
/// With `FLAG_SKIP`: skip only the empty bricks before a ray's first non-empty one, then march
/// the rest of the ray as one run (set by the renderer where few bricks are empty).
pub const FLAG_SKIP_ENTRY: u32 = 4096;
/// DVR (on the lattice and with adaptive steps): lanes vote to read on together through samples
/// that add nothing (set by the renderer where enough of the non-empty bricks hold such
/// densities to pay for the vote).
pub const FLAG_CLEAR: u32 = 8192;
/// The frame writes each pixel's sample count to binding 4 (set by the renderer only for a
/// frame whose counts are read: without it the passes store nothing there).
pub const FLAG_COUNT: u32 = 16384;
/// Shaded DVR over corner texels takes its central differences from the sample's cell and one
/// neighbour per axis (`gradient_cells` in `glsl/gradient.glsl`): set by the renderer where the
/// offset is at most half a texel on every axis ([`cell_gradient_fits`]).
pub const FLAG_CELL_GRADIENT: u32 = 32768;
/// Shaded DVR with precomputed gradients of 8-bit data reads the density of each sample it
/// composites from the gradient volume's fourth channel, in the one filtered read that also
/// gives its gradient (`march_density` in `glsl/dvr.comp`; samples that add nothing in every
/// lane keep the volume's cheaper read, `MARCH_VISIBLE` in `glsl/march.glsl`): set by the
/// renderer where that channel holds the data to within a sixteenth of an 8-bit step
/// ([`density_in_gradients`]).
pub const FLAG_GRADIENT_DENSITY: u32 = 65536;
/// With `FLAG_JITTER`: the offsets come from the blue-noise tile (binding 12) instead of
/// interleaved gradient noise (`render.jitter: "blue_noise"`).
pub const FLAG_BLUE_NOISE: u32 = 131072;
/// With `FLAG_ADAPTIVE`: per-region steps against the integral (SPEC §3c, `scene::steps`):
/// each brick takes the longest stride whose bound per lattice step is within
/// `adaptive_error`, on its own, instead of spending a ray's budget.
pub const FLAG_REGIONS: u32 = 262144;

/// Whether the gradient volume's fourth channel (f16, `gradients.comp`) carries `voxel_bits`
/// data closely enough to sample densities from: an 8-bit value k / 255 is within 2^-12 of its
/// nearest f16 (a sixteenth of a step). 16-bit data would lose up to 4 of its bits there.
pub fn density_in_gradients(voxel_bits: u32) -> bool {
    voxel_bits == 8
}

/// Whether central differences at offset `h` (in U) over a volume of `dims` voxels stay within
/// half a texel on every axis: then at most one tap of each pair leaves the sample's cell, by
/// one cell (U spans 2 over `n` texels, so `h` is `h n / 2` texels). The shader computes the
/// offset in f32, so the bound keeps a margin of 1/100 texel.
pub fn cell_gradient_fits(h: f64, dims: [u32; 3]) -> bool {
    dims.iter().all(|&n| h * f64::from(n) / 2.0 <= 0.49)
}

/// Every flag by its name in `glsl/common.glsl` (a test holds the shader's values to these).
pub const FLAGS: [(&str, u32); 19] = [
    ("FLAG_CLIP", FLAG_CLIP),
    ("FLAG_JITTER", FLAG_JITTER),
    ("FLAG_TF", FLAG_TF),
    ("FLAG_OPACITY_CORRECTION", FLAG_OPACITY_CORRECTION),
    ("FLAG_SHOW_NORMALS", FLAG_SHOW_NORMALS),
    ("FLAG_EXACT_GRADIENT", FLAG_EXACT_GRADIENT),
    ("FLAG_ISO_DEPTH", FLAG_ISO_DEPTH),
    ("FLAG_SKIP", FLAG_SKIP),
    ("FLAG_SHADE", FLAG_SHADE),
    ("FLAG_HEADLIGHT", FLAG_HEADLIGHT),
    ("FLAG_ADAPTIVE", FLAG_ADAPTIVE),
    ("FLAG_GRADIENT_OPACITY", FLAG_GRADIENT_OPACITY),
    ("FLAG_SKIP_ENTRY", FLAG_SKIP_ENTRY),
    ("FLAG_CLEAR", FLAG_CLEAR),
    ("FLAG_COUNT", FLAG_COUNT),
    ("FLAG_CELL_GRADIENT", FLAG_CELL_GRADIENT),
    ("FLAG_GRADIENT_DENSITY", FLAG_GRADIENT_DENSITY),
    ("FLAG_BLUE_NOISE", FLAG_BLUE_NOISE),
    ("FLAG_REGIONS", FLAG_REGIONS),
];

/// DVR: the density at or under which a sample adds nothing: `threshold`, or (with `tf`) the
/// densities the LUT gives opacity exactly 0 ([`Lut::clear_below`]).
pub fn clear_below(scene: &Scene, lut: &Lut) -> f64 {
    let class = if scene.render.classification == Classification::Tf {
        lut.clear_below()
    } else {
        0.0
    };
    scene.render.threshold.max(class)
}

/// The shader's `Params` block.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct Params {
    /// Column-major U-from-world matrix.
    pub unit_from_world: [[f32; 4]; 4],
    /// Eye in U (xyz).
    pub eye_unit: [f32; 4],
    /// Forward (world), w = tan(fov_y / 2).
    pub cam_forward: [f32; 4],
    /// Right (world), w = aspect.
    pub cam_right: [f32; 4],
    /// True up (world).
    pub cam_up: [f32; 4],
    /// Background rgb.
    pub background: [f32; 4],
    /// Colour multiplier rgba.
    pub color: [f32; 4],
    /// Clip plane (a, b, c, d) in U.
    pub clip_plane: [f32; 4],
    /// Voxel counts.
    pub volume_size: [f32; 4],
    /// Step (world).
    pub step: f32,
    /// Threshold.
    pub threshold: f32,
    /// Early termination opacity.
    pub early_termination: f32,
    /// Intensity.
    pub intensity: f32,
    /// Window low end.
    pub window_lo: f32,
    /// `1 / (hi - lo)`.
    pub window_scale: f32,
    /// `step / reference_step` (1 when off).
    pub opacity_exponent: f32,
    /// Samples per ray at most.
    pub max_steps: u32,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// `FLAG_*` bits.
    pub flags: u32,
    /// The volume's precision in bits (8 or 16): the corner-texel layout decodes by it.
    pub voxel_bits: u32,
    /// `M^-T` (column-major, upper 3x3): gradients from U to the world.
    pub normal_from_unit: [[f32; 4]; 4],
    /// Eye (world, xyz).
    pub eye_world: [f32; 4],
    /// Light position (world, xyz).
    pub light_position: [f32; 4],
    /// Light ambient `La` (rgb).
    pub light_ambient: [f32; 4],
    /// Light diffuse `Ld` (rgb).
    pub light_diffuse: [f32; 4],
    /// Light specular `Ls` (rgb).
    pub light_specular: [f32; 4],
    /// Material ambient `ka` (rgb).
    pub material_ambient: [f32; 4],
    /// Material diffuse `kd` (rgb).
    pub material_diffuse: [f32; 4],
    /// Material specular `ks` (rgb).
    pub material_specular: [f32; 4],
    /// Phong exponent.
    pub shininess: f32,
    /// Central-difference offset in U.
    pub gradient_h: f32,
    /// Isosurface candidates with LUT alpha below this are skipped (tf only).
    pub min_alpha: f32,
    /// Bisection halvings.
    pub refine_steps: u32,
    /// Bricks per axis (xyz) and voxels per brick side (w).
    pub brick_grid: [u32; 4],
    /// Shaded DVR: ka, kd, ks, shininess.
    pub shade_coeffs: [f32; 4],
    /// Shaded DVR: central-difference offset in U.
    pub shade_h: f32,
    /// Gradient-opacity ramp start `lo`.
    pub gradient_opacity_lo: f32,
    /// Gradient-opacity ramp `1 / (hi - lo)`.
    pub gradient_opacity_scale: f32,
    /// A ray's error budget for adaptive steps: SPEC §3b's `E` times
    /// [`BUDGET_PER_ERROR`](super::skipping::BUDGET_PER_ERROR).
    pub adaptive_error: f32,
    /// DVR: a sample whose density is at most this adds nothing (`threshold`, and the densities
    /// whose LUT opacity is exactly 0).
    pub clear_below: f32,
    /// The frame's noise shift in x ([`FrameOffset::shift`]; 0 for the scene's own image).
    pub jitter_shift_x: u32,
    /// The frame's noise shift in y.
    pub jitter_shift_y: u32,
    /// The frame's noise rotation ([`FrameOffset::rotation`]).
    pub jitter_rotation: f32,
}

fn v4(v: glam::DVec3, w: f64) -> [f32; 4] {
    [v.x as f32, v.y as f32, v.z as f32, w as f32]
}

/// What the parameters need of the uploaded volume.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VolumeShape {
    /// Voxel counts.
    pub dims: [u32; 3],
    /// The box's half extents in the model frame (`Volume::extent`).
    pub extent: [f64; 3],
    /// 8 or 16.
    pub voxel_bits: u32,
}

impl Params {
    /// The parameters for `scene` over the uploaded `volume`, with `lut` its baked transfer
    /// function.
    pub fn new(scene: &Scene, volume: VolumeShape, lut: &Lut) -> Params {
        let VolumeShape {
            dims,
            extent,
            voxel_bits,
        } = volume;
        let view = View::new(scene, extent);
        let r = &scene.render;
        let mut flags = 0;
        if scene.clip.enabled {
            flags |= FLAG_CLIP;
        }
        if r.jitter.is_on() {
            flags |= FLAG_JITTER;
        }
        if r.jitter == Jitter::BlueNoise {
            flags |= FLAG_BLUE_NOISE;
        }
        if r.classification == Classification::Tf {
            flags |= FLAG_TF;
        }
        let opacity_exponent = match &r.opacity_correction {
            Some(oc) => {
                flags |= FLAG_OPACITY_CORRECTION;
                r.step / oc.reference_step
            }
            None => 1.0,
        };
        let iso = &scene.iso;
        if iso.show_normals {
            flags |= FLAG_SHOW_NORMALS;
        }
        if iso.gradient_filter == GradientFilter::Exact {
            flags |= FLAG_EXACT_GRADIENT;
        }
        let shading = r.shading.clone().unwrap_or_default();
        if r.shading.is_some() {
            flags |= FLAG_SHADE;
            if scene.light.headlight {
                flags |= FLAG_HEADLIGHT;
            }
            if shading.gradient_opacity.is_some() {
                flags |= FLAG_GRADIENT_OPACITY;
            }
        }
        let [g_lo, g_hi] = shading.gradient_opacity.unwrap_or([0.0, 1.0]);
        let normal_from_unit = glam::DMat4::from_mat3(view.normal_from_unit());
        let (light, mat) = (&scene.light, &iso.material);
        let rgb = |c: [f64; 3]| v4(glam::DVec3::from(c), 0.0);
        let [lo, hi] = scene.volume.window;
        let bg = scene.background;
        Params {
            unit_from_world: view.unit_from_world.as_mat4().to_cols_array_2d(),
            eye_unit: v4(view.eye_unit(), 1.0),
            cam_forward: v4(view.forward, view.tan_half_fov),
            cam_right: v4(view.right, view.aspect),
            cam_up: v4(view.up, 0.0),
            background: [bg[0] as f32, bg[1] as f32, bg[2] as f32, 0.0],
            color: r.color.map(|c| c as f32),
            clip_plane: scene.clip.plane.map(|c| c as f32),
            volume_size: [dims[0] as f32, dims[1] as f32, dims[2] as f32, 0.0],
            step: r.step as f32,
            threshold: r.threshold as f32,
            early_termination: r.early_termination as f32,
            intensity: r.intensity as f32,
            window_lo: lo as f32,
            window_scale: (1.0 / (hi - lo)) as f32,
            opacity_exponent: opacity_exponent as f32,
            max_steps: r.max_steps,
            width: scene.camera.width,
            height: scene.camera.height,
            flags,
            voxel_bits,
            normal_from_unit: normal_from_unit.as_mat4().to_cols_array_2d(),
            eye_world: v4(view.eye_world, 1.0),
            light_position: rgb(light.position),
            light_ambient: rgb(light.ambient),
            light_diffuse: rgb(light.diffuse),
            light_specular: rgb(light.specular),
            material_ambient: rgb(mat.ambient),
            material_diffuse: rgb(mat.diffuse),
            material_specular: rgb(mat.specular),
            shininess: mat.shininess as f32,
            gradient_h: iso.gradient_h as f32,
            min_alpha: iso.min_alpha as f32,
            refine_steps: iso.refine_steps,
            brick_grid: {
                let [gx, gy, gz] = super::skipping::grid_dims(dims);
                [gx, gy, gz, super::skipping::BRICK_SIDE]
            },
            shade_coeffs: [
                shading.ambient as f32,
                shading.diffuse as f32,
                shading.specular as f32,
                shading.shininess as f32,
            ],
            shade_h: shading.gradient_h.unwrap_or(iso.gradient_h) as f32,
            gradient_opacity_lo: g_lo as f32,
            gradient_opacity_scale: (1.0 / (g_hi - g_lo)) as f32,
            adaptive_error: (r.adaptive_error * super::skipping::BUDGET_PER_ERROR) as f32,
            clear_below: clear_below(scene, lut) as f32,
            jitter_shift_x: 0,
            jitter_shift_y: 0,
            jitter_rotation: 0.0,
        }
    }

    /// Reads the noise as accumulated frame `offset` does (progressive refinement).
    pub fn set_frame_offset(&mut self, offset: FrameOffset) {
        [self.jitter_shift_x, self.jitter_shift_y] = offset.shift;
        self.jitter_rotation = offset.rotation;
    }
}

/// Layout facts naga computed for the shaders (written by `build.rs`).
pub mod shader_layout {
    include!(concat!(env!("OUT_DIR"), "/params_layout.rs"));
}

/// The passes' workgroup size (`local_size` in `glsl/common.glsl`).
pub const WORKGROUP_SIZE: [u32; 3] = shader_layout::WORKGROUP_SIZE;

#[cfg(test)]
mod tests {
    use super::*;

    use super::shader_layout as shader;

    #[test]
    fn rust_struct_matches_the_shader_block() {
        macro_rules! rust_layout {
            ($($field:ident),*) => {
                vec![$((stringify!($field), std::mem::offset_of!(Params, $field) as u32)),*]
            };
        }
        let rust = rust_layout!(
            unit_from_world,
            eye_unit,
            cam_forward,
            cam_right,
            cam_up,
            background,
            color,
            clip_plane,
            volume_size,
            step,
            threshold,
            early_termination,
            intensity,
            window_lo,
            window_scale,
            opacity_exponent,
            max_steps,
            width,
            height,
            flags,
            voxel_bits,
            normal_from_unit,
            eye_world,
            light_position,
            light_ambient,
            light_diffuse,
            light_specular,
            material_ambient,
            material_diffuse,
            material_specular,
            shininess,
            gradient_h,
            min_alpha,
            refine_steps,
            brick_grid,
            shade_coeffs,
            shade_h,
            gradient_opacity_lo,
            gradient_opacity_scale,
            adaptive_error,
            clear_below,
            jitter_shift_x,
            jitter_shift_y,
            jitter_rotation
        );
        assert_eq!(rust, shader::PARAMS_LAYOUT.to_vec());
        assert_eq!(std::mem::size_of::<Params>() as u32, shader::PARAMS_SIZE);
    }

    #[test]
    fn rust_flags_match_the_shader_constants() {
        let rust: Vec<(&str, u32)> = FLAGS.to_vec();
        assert_eq!(rust, shader::FLAGS.to_vec());
    }
}
