//! Every volume layout (`VolumeLayout`: one 3D texture, slice pairs in an RG 2D array, corner
//! texels) against the CPU reference, on every pass that reads the volume. The other GPU tests
//! run in the device's own choice (on lavapipe, a CPU device: corner texels for their small
//! volumes); these hold each layout to the same tolerance on the same scenes, 16- and 8-bit,
//! including the volume's last slice (where a pair holds one slice twice and a corner texel its
//! clamped neighbours), a one-slice volume and a rotated anisotropic model.

mod common;

use common::{TEXTURE_FILTER, assert_close, gpu_render, renderer, small_scene};
use vkvol::frame::compare;
use vkvol::reference;
use vkvol::render::VolumeLayout;
use vkvol::render::params::{
    FLAG_CELL_GRADIENT, FLAG_GRADIENT_DENSITY, cell_gradient_fits, density_in_gradients,
};
use vkvol::scene::{GradientSource, Scene};
use vkvol::volume::{Volume, Voxels};

const LAYOUTS: [VolumeLayout; 3] = [
    VolumeLayout::Texture3D,
    VolumeLayout::SlicePairs,
    VolumeLayout::Corners,
];

/// A banded TF with sharp edges, so classification errors show.
const BANDED_TF: &str = r#""transfer_function": {"points": [
    {"d": 0.0, "rgba": [0, 0, 0, 0]}, {"d": 0.35, "rgba": [0, 0, 0, 0]},
    {"d": 0.45, "rgba": [0.2, 0.4, 1.0, 0.08]}, {"d": 0.55, "rgba": [0, 0, 0, 0]},
    {"d": 0.7, "rgba": [1.0, 0.6, 0.1, 0.3]}, {"d": 1.0, "rgba": [1, 1, 1, 0.9]}]}"#;

const SHADING: &str = r#""shading": {"ambient": 0.2, "diffuse": 0.7, "specular": 0.3, "shininess": 10.0, "gradient_h": 0.04}"#;

/// The scenes over Marschner-Lobb (41³): one per pass and specialization that reads the volume.
fn ml_scenes() -> Vec<(&'static str, Scene)> {
    let clip = r#""clip": {"enabled": true, "plane": [0.2, 0.1, 1.0, -0.2]}"#;
    [
        ("dvr", format!(r#", {BANDED_TF}, "render": {{"step": 0.02}}"#)),
        (
            "dvr_clip_jitter_corrected",
            format!(
                r#", {BANDED_TF}, {clip}, "render": {{"step": 0.02, "jitter": true, "opacity_correction": {{"reference_step": 0.01}}}}"#
            ),
        ),
        (
            "mip",
            r#", "render": {"mode": "mip", "step": 0.02}"#.to_string(),
        ),
        (
            "iso",
            r#", "render": {"mode": "iso", "step": 0.02}, "iso": {"refine_steps": 4}"#.to_string(),
        ),
        (
            "iso_exact_gradients",
            r#", "render": {"mode": "iso", "step": 0.02}, "iso": {"refine_steps": 4, "gradient_filter": "exact"}"#
                .to_string(),
        ),
        (
            "shaded",
            format!(r#", {BANDED_TF}, "render": {{"step": 0.02, {SHADING}}}"#),
        ),
        (
            // Offsets within half a texel: over corner texels, the cell gradient; the other
            // layouts take f32 weights (the sampler's 8-bit ones are blocky at such offsets:
            // the iso stability sweep).
            "shaded_cell",
            format!(
                r#", {BANDED_TF}, {clip}, "render": {{"step": 0.02, "shading": {{"ambient": 0.2, "diffuse": 0.7, "specular": 0.3, "shininess": 10.0, "gradient_h": 0.02}}}}, "iso": {{"gradient_filter": "exact"}}"#
            ),
        ),
        (
            // Just inside the bound, 0.49 texels (41 texels over U's 2).
            "shaded_cell_edge",
            format!(
                r#", {BANDED_TF}, "render": {{"step": 0.02, "shading": {{"ambient": 0.2, "diffuse": 0.7, "specular": 0.3, "shininess": 10.0, "gradient_h": {}}}}}, "light": {{"headlight": true}}, "iso": {{"gradient_filter": "exact"}}"#,
                0.98 / 41.0
            ),
        ),
        (
            "shaded_precomputed",
            format!(
                r#", {BANDED_TF}, "render": {{"step": 0.02, "shading": {{"ambient": 0.2, "diffuse": 0.7, "specular": 0.3, "shininess": 10.0, "gradients": "precomputed"}}}}"#
            ),
        ),
        (
            "preintegrated",
            format!(r#", {BANDED_TF}, "render": {{"step": 0.02, "preintegrated": true}}"#),
        ),
        (
            "adaptive",
            format!(r#", {BANDED_TF}, "render": {{"step": 0.02, "adaptive_error": 0.004}}"#),
        ),
    ]
    .into_iter()
    .map(|(name, extra)| (name, small_scene(&extra, 64, 64)))
    .collect()
}

/// Renders `scene` over `volume` in each layout, each against the reference; returns the
/// frames in `LAYOUTS` order.
fn check_each(
    r: &mut common::Gpu,
    name: &str,
    scene: &Scene,
    volume: &Volume,
) -> Vec<vkvol::frame::Frame> {
    let cpu = reference::render(scene, volume);
    LAYOUTS
        .iter()
        .map(|&layout| {
            r.set_volume_layout(Some(layout));
            let gpu = gpu_render(r, scene, volume);
            assert_eq!(
                r.uploaded_layout(),
                Some(layout),
                "{name}: the layout taken"
            );
            assert!(gpu.samples > 0, "{name} ({layout:?}): no samples");
            // Corner texels take the shaded gradient from the sample's cell where the offset
            // fits half a texel; every other layout and offset takes six taps.
            let cells = layout == VolumeLayout::Corners
                && scene.render.shading.as_ref().is_some_and(|sh| {
                    sh.gradients == GradientSource::OnTheFly
                        && cell_gradient_fits(
                            sh.gradient_h.unwrap_or(scene.iso.gradient_h),
                            volume.dims,
                        )
                });
            assert_eq!(
                gpu.flags & FLAG_CELL_GRADIENT != 0,
                cells,
                "{name} ({layout:?}): the cell gradient"
            );
            // Precomputed gradients of 8-bit data carry the densities too; 16-bit data keeps
            // its own precision in the volume texture.
            let bits = 8 * volume.voxels.bytes_per_voxel() as u32;
            let from_gradients = scene
                .render
                .shading
                .as_ref()
                .is_some_and(|sh| sh.gradients == GradientSource::Precomputed)
                && density_in_gradients(bits);
            assert_eq!(
                gpu.flags & FLAG_GRADIENT_DENSITY != 0,
                from_gradients,
                "{name} ({layout:?}): densities from the gradient volume"
            );
            if name == "shaded_precomputed_8bit" {
                assert!(from_gradients, "{name} ({layout:?}) covers that path");
            }
            assert_close(
                &format!("{name}_{layout:?}"),
                &gpu.frame,
                &cpu,
                TEXTURE_FILTER,
            );
            gpu.frame
        })
        .collect()
}

#[test]
fn every_layout_matches_the_reference_on_every_pass_16_and_8_bit() {
    let scenes = ml_scenes();
    let volume16 = vkvol::load_scene_volume(&scenes[0].1).expect("volume");
    assert!(matches!(volume16.voxels, Voxels::U16(_)), "ML is 16-bit");
    let volume8 = common::eight_bit(&volume16);
    let Some(mut r) = renderer() else { return };
    let default = r.volume_layout();
    for (name, scene) in &scenes {
        for (bits, volume) in [("16", &volume16), ("8", &volume8)] {
            let frames = check_each(&mut r, &format!("{name}_{bits}bit"), scene, volume);
            // The layouts differ only in their filter weights: the device's on some axes, f32
            // on others.
            for (layout, frame) in LAYOUTS.iter().zip(&frames).skip(1) {
                let d = compare(&frames[0], frame, 4.0 / 255.0).expect("same size");
                assert!(
                    d.rmse < TEXTURE_FILTER.rmse,
                    "{name} ({bits}-bit): {layout:?} differs from the 3D texture by {d}"
                );
            }
        }
    }
    r.set_volume_layout(default);
}

#[test]
fn every_layout_holds_at_the_last_slice_a_single_slice_and_a_rotated_anisotropic_model() {
    let scenes = [
        // Odd sizes, a camera looking along z through the last slice.
        r#"{"volume": {"synthetic": {"kind": "sphere", "n": [40, 28, 21], "spacing": [1, 1, 2]}, "window": [0.1, 0.9]},
            "model": {"rotation_deg": [20, 35, -10]},
            "camera": {"eye": [0.5, 1.0, 3.8], "width": 64, "height": 64},
            "render": {"threshold": 0.2}}"#,
        // One slice deep: every pair is that slice twice.
        r#"{"volume": {"synthetic": {"kind": "marschner_lobb", "n": [33, 33, 1]}},
            "camera": {"eye": [0.3, 0.2, 3.0], "width": 48, "height": 48},
            "render": {"mode": "mip"}}"#,
        // The camera inside the volume.
        r#"{"volume": {"synthetic": {"kind": "marschner_lobb", "n": 41}},
            "camera": {"eye": [0.1, 0.2, 0.3], "target": [1, 1, 1], "width": 48, "height": 48},
            "render": {"step": 0.02}}"#,
    ];
    let Some(mut r) = renderer() else { return };
    let default = r.volume_layout();
    for (i, text) in scenes.iter().enumerate() {
        let scene = Scene::from_json(text, ".".into()).expect("scene");
        let volume = vkvol::load_scene_volume(&scene).expect("volume");
        check_each(&mut r, &format!("edge_{i}"), &scene, &volume);
    }
    r.set_volume_layout(default);
}

#[test]
fn a_cpu_device_takes_corner_texels_only_while_they_stay_small() {
    let Some(mut r) = renderer() else { return };
    if !r.device().info.is_cpu {
        eprintln!("not a CPU device: it takes a 3D texture whatever the size");
        return;
    }
    let default = r.volume_layout();
    r.set_volume_layout(None);
    // 8-bit, 8 bytes of corner texels a voxel: 128³ is exactly the budget, one more slice
    // passes it.
    let voxels = (vkvol::render::CORNERS_MAX_BYTES / 8) as u32;
    for (depth, layout) in [
        (voxels / (128 * 128), VolumeLayout::Corners),
        (voxels / (128 * 128) + 1, VolumeLayout::SlicePairs),
    ] {
        let dims = [128, 128, depth];
        let n = (dims[0] * dims[1] * dims[2]) as usize;
        let volume = Volume::new(
            "layout budget",
            dims,
            [1.0; 3],
            Voxels::U8((0..n).map(|i| (i % 251) as u8).collect()),
            vkvol::volume::SourceInfo {
                format: "test".into(),
                source_type: vkvol::voxel::SourceType::U8,
                value_range: (0.0, 250.0),
                credits: vec![],
            },
        )
        .expect("volume");
        r.upload_volume(&volume).expect("upload");
        assert_eq!(r.uploaded_layout(), Some(layout), "{dims:?}");
    }
    r.set_volume_layout(default);
    common::assert_validation_silent(r.device());
}
