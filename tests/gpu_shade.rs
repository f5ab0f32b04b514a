//! Shaded DVR (SPEC §4b) on the GPU against the f64 reference, with the scene variations the
//! DVR tests have, and the properties that need no reference: lighting changes the image,
//! skipping leaves it bit-identical, a flat field gives no NaN.

mod common;

use common::{TEXTURE_FILTER, assert_close, gpu_render, renderer, small_scene};
use vkvol::frame::compare;
use vkvol::reference;
use vkvol::render::VolumeLayout;
use vkvol::scene::{GradientFilter, Scene};
use vkvol::volume::{Volume, Voxels};

/// A TF with semi-transparent shells and an opaque core, so lit surfaces at several depths show.
const SHELLS_TF: &str = r#", "transfer_function": {"points": [
    {"d": 0.0, "rgba": [0, 0, 0, 0]}, {"d": 0.35, "rgba": [0, 0, 0, 0]},
    {"d": 0.45, "rgba": [0.3, 0.5, 1.0, 0.15]}, {"d": 0.55, "rgba": [0, 0, 0, 0]},
    {"d": 0.7, "rgba": [1.0, 0.7, 0.3, 0.5]}, {"d": 1.0, "rgba": [1, 1, 1, 0.95]}]}"#;

/// VTK's shading coefficients (`vtk_dvr.py --shade`), h of 1.5 voxels at n = 41.
const SHADING: &str = r#""shading": {"ambient": 0.2, "diffuse": 0.7, "specular": 0.3, "shininess": 10.0, "gradient_h": 0.04}"#;

fn shaded(extra_render: &str, rest: &str) -> Scene {
    let render = if extra_render.is_empty() {
        format!(r#", "render": {{{SHADING}}}"#)
    } else {
        format!(r#", "render": {{{SHADING}, {extra_render}}}"#)
    };
    small_scene(&format!("{SHELLS_TF}{render}{rest}"), 80, 80)
}

fn check(name: &str, scene: &Scene) -> vkvol::frame::Frame {
    let volume = vkvol::load_scene_volume(scene).expect("volume");
    check_volume(name, scene, &volume)
}

fn check_volume(name: &str, scene: &Scene, volume: &Volume) -> vkvol::frame::Frame {
    let cpu = reference::render(scene, volume);
    assert_eq!(cpu.non_finite_count(), 0, "{name}: NaN in the reference");
    let Some(mut r) = renderer() else {
        return cpu;
    };
    let gpu = gpu_render(&mut r, scene, volume);
    assert_close(name, &gpu.frame, &cpu, TEXTURE_FILTER);
    assert!(gpu.samples > 0, "{name}: the pass reported no samples");
    gpu.frame
}

#[test]
fn shaded_tf_and_gray() {
    let lit = check("shade_tf", &shaded("", ""));
    // Lighting must matter: the unlit image differs.
    let unlit = small_scene(SHELLS_TF, 80, 80);
    let volume = vkvol::load_scene_volume(&unlit).unwrap();
    let d = compare(&reference::render(&unlit, &volume), &lit, 0.02).unwrap();
    assert!(
        d.outlier_fraction() > 0.1,
        "shading changed too little: {d}"
    );
    check(
        "shade_gray",
        &shaded(r#""classification": "gray", "threshold": 0.4"#, ""),
    );
}

#[test]
fn shaded_headlight_and_point_light() {
    let head = check(
        "shade_headlight",
        &shaded(
            "",
            r#", "light": {"headlight": true, "position": [9, 9, 9]}"#,
        ),
    );
    let point = check(
        "shade_point_light",
        &shaded("", r#", "light": {"position": [-3, 1, 2]}"#),
    );
    let d = compare(&head, &point, 0.02).unwrap();
    assert!(
        d.outlier_fraction() > 0.05,
        "the light's place made no difference: {d}"
    );
}

#[test]
fn shaded_clip_plane_lights_the_cut_with_the_data_gradient() {
    check(
        "shade_clip",
        &shaded(
            "",
            r#", "clip": {"enabled": true, "plane": [0.3, 0.2, 1.0, -0.1]}"#,
        ),
    );
}

#[test]
fn shaded_jitter_and_opacity_correction() {
    check(
        "shade_jitter",
        &shaded(r#""jitter": true, "step": 0.03"#, ""),
    );
    check(
        "shade_oc",
        &shaded(
            r#""step": 0.025, "opacity_correction": {"reference_step": 0.01}"#,
            "",
        ),
    );
}

#[test]
fn shaded_exact_gradient_filter_and_gradient_opacity() {
    check(
        "shade_exact",
        &shaded("", r#", "iso": {"gradient_filter": "exact"}"#),
    );
    let text = small_scene(
        &format!(
            r#"{SHELLS_TF}, "render": {{"shading": {{"ambient": 0.2, "diffuse": 0.7, "specular": 0.3, "shininess": 10.0, "gradient_h": 0.04, "gradient_opacity": [0.5, 3.0]}}}}"#
        ),
        80,
        80,
    );
    let ramped = check("shade_gradient_opacity", &text);
    let plain = check("shade_tf_for_ramp", &shaded("", ""));
    let d = compare(&ramped, &plain, 0.02).unwrap();
    assert!(
        d.outlier_fraction() > 0.05,
        "gradient opacity changed too little: {d}"
    );
}

#[test]
fn shaded_rotated_anisotropic_model_and_camera_inside() {
    let text = format!(
        r#"{{"volume": {{"synthetic": {{"kind": "sphere", "n": [40, 28, 20], "spacing": [1, 1, 2]}}}},
            "model": {{"translation": [0.2, -0.1, 0.3], "rotation_deg": [20, 35, -10], "scale": 1.3}},
            "camera": {{"eye": [0.5, 1.0, 3.8], "width": 80, "height": 80}},
            "render": {{"threshold": 0.2, {SHADING}}} {SHELLS_TF}}}"#
    );
    check("shade_model", &Scene::from_json(&text, ".".into()).unwrap());
    let inside = format!(
        r#"{{"volume": {{"synthetic": {{"kind": "marschner_lobb", "n": 41}}}},
            "camera": {{"eye": [0.1, 0.2, 0.3], "target": [1, 0.5, -1], "width": 80, "height": 80, "fov_y_deg": 70}},
            "render": {{{SHADING}}} {SHELLS_TF}}}"#
    );
    check(
        "shade_inside",
        &Scene::from_json(&inside, ".".into()).unwrap(),
    );
}

#[test]
fn shaded_8bit_volume() {
    // R8 takes lavapipe's 8-bit-weight path; the exact filter keeps the gradients f32.
    let scene = shaded("", r#", "iso": {"gradient_filter": "exact"}"#);
    let mut volume = vkvol::load_scene_volume(&scene).unwrap();
    let n = volume.voxels.len();
    volume.voxels = Voxels::U8(
        (0..n)
            .map(|i| (volume.voxels.normalized(i) * 255.0).round() as u8)
            .collect(),
    );
    check_volume("shade_8bit", &scene, &volume);
}

#[test]
fn shaded_skipping_is_bit_identical_and_flat_fields_stay_finite() {
    // The sphere field in a window where most bricks are empty: skipping must change nothing.
    let text = format!(
        r#"{{"volume": {{"synthetic": {{"kind": "sphere", "n": 64}}, "window": [0.3, 1.0]}},
            "camera": {{"eye": [1.5, 1.2, 2.8], "width": 64, "height": 64}},
            "render": {{"threshold": 0.05, {SHADING}}} {SHELLS_TF}}}"#
    );
    let on = Scene::from_json(&text, ".".into()).unwrap();
    let mut off = on.clone();
    off.render.empty_space_skipping = false;
    let volume = vkvol::load_scene_volume(&on).unwrap();
    // A constant field: every gradient vanishes, every sample stays unlit, nothing is NaN.
    let flat_text = format!(
        r#"{{"volume": {{"synthetic": {{"kind": "sphere", "n": 16}}, "window": [0.0, 0.001]}},
            "camera": {{"eye": [1.5, 1.2, 2.8], "width": 32, "height": 32}},
            "render": {{{SHADING}}}}}"#
    );
    let flat = Scene::from_json(&flat_text, ".".into()).unwrap();
    let flat_volume = vkvol::load_scene_volume(&flat).unwrap();
    let flat_cpu = reference::render(&flat, &flat_volume);
    assert_eq!(flat_cpu.non_finite_count(), 0);
    let Some(mut r) = renderer() else { return };
    let a = gpu_render(&mut r, &on, &volume);
    let b = gpu_render(&mut r, &off, &volume);
    assert_eq!(
        a.frame.pixels, b.frame.pixels,
        "skipping changed the shaded image"
    );
    assert!(
        a.samples < b.samples,
        "skipping skipped nothing: {} vs {}",
        a.samples,
        b.samples
    );
    let flat_gpu = gpu_render(&mut r, &flat, &flat_volume);
    assert_eq!(
        flat_gpu.frame.non_finite_count(),
        0,
        "NaN in a flat shaded field"
    );
    assert_close("shade_flat", &flat_gpu.frame, &flat_cpu, TEXTURE_FILTER);
}

const SWEEP_H: [f64; 7] = [1e-4, 1e-3, 3e-3, 0.01, 0.03, 0.1, 0.2];

/// The stability sweep (issue 12): gradient offsets from 1e-4 to 0.2 on both filter paths, 16-
/// and 8-bit data, a flat field and noise, in slice pairs (where the sampler path reads through
/// the device's filter weights) and corner texels (f32 weights on both paths, and the sample's
/// cell at offsets under half a texel). Never a NaN on either side; on the exact path the GPU
/// stays within the DVR tolerance of the reference at every h; the table shows where the
/// sampler's 8-bit weights take over.
#[test]
fn stability_sweep_and_table() {
    let sphere_text = format!(
        r#"{{"volume": {{"synthetic": {{"kind": "sphere", "n": 48}}}},
            "camera": {{"eye": [1.5, 1.2, 2.8], "width": 48, "height": 48}},
            "render": {{{SHADING}}} {SHELLS_TF}}}"#
    );
    let sphere = Scene::from_json(&sphere_text, ".".into()).unwrap();
    let sphere16 = vkvol::load_scene_volume(&sphere).unwrap();
    let to_8bit = |v: &Volume| {
        let mut out = v.clone();
        out.voxels = Voxels::U8(
            (0..v.voxels.len())
                .map(|i| (v.voxels.normalized(i) * 255.0).round() as u8)
                .collect(),
        );
        out
    };
    let sphere8 = to_8bit(&sphere16);
    // Noise: a hash of the voxel index, uniform in [0, 1].
    let mut noise = sphere16.clone();
    noise.voxels = Voxels::U16(
        (0..sphere16.voxels.len() as u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 16) as u16)
            .collect(),
    );
    // Flat: the window maps every voxel of the sphere field's corner region to 0 or 1.
    let mut flat = sphere.clone();
    flat.volume.window = [0.0, 1e-6];
    println!("| layout | field | h | filter | bits | RMSE vs reference | max | NaN |");
    println!("| --- | --- | --- | --- | --- | --- | --- | --- |");
    let Some(mut r) = renderer() else { return };
    let default = r.volume_layout();
    let cases: [(&str, &Scene, &Volume, u32); 4] = [
        ("sphere", &sphere, &sphere16, 16),
        ("sphere", &sphere, &sphere8, 8),
        ("noise", &sphere, &noise, 16),
        ("flat", &flat, &sphere16, 16),
    ];
    for layout in [VolumeLayout::SlicePairs, VolumeLayout::Corners] {
        r.set_volume_layout(Some(layout));
        for (field, scene, volume, bits) in cases {
            sweep(&mut r, layout, field, scene, volume, bits);
        }
    }
    r.set_volume_layout(default);
}

/// One case of the stability sweep: every offset on both filter paths, one table row each.
fn sweep(
    r: &mut common::Gpu,
    layout: VolumeLayout,
    field: &str,
    scene: &Scene,
    volume: &Volume,
    bits: u32,
) {
    for filter in [GradientFilter::Hardware, GradientFilter::Exact] {
        for h in SWEEP_H {
            let mut s = scene.clone();
            s.iso.gradient_filter = filter;
            if let Some(sh) = s.render.shading.as_mut() {
                sh.gradient_h = Some(h);
            }
            let cpu = reference::render(&s, volume);
            let gpu = gpu_render(r, &s, volume).frame;
            let nan = cpu.non_finite_count() + gpu.non_finite_count();
            let d = compare(&gpu, &cpu, 4.0 / 255.0).unwrap();
            println!(
                "| {layout:?} | {field} | {h} | {filter:?} | {bits} | {:.5} | {:.4} | {nan} |",
                d.rmse, d.max_abs
            );
            let case = format!("{layout:?} {field} h {h} {filter:?} {bits}-bit");
            assert_eq!(nan, 0, "{case}: NaN");
            if filter == GradientFilter::Exact && field != "noise" {
                assert!(d.rmse <= TEXTURE_FILTER.rmse, "{case}: {d}");
            }
        }
    }
}

/// The precomputed gradient volume (`render.shading.gradients = precomputed`): the GPU against
/// the f64 reference of the same approximation, and close to SPEC 4b's on-the-fly gradients at
/// a one-voxel offset.
#[test]
fn precomputed_gradients_match_their_reference_and_the_on_the_fly_image() {
    let precomputed = r#""shading": {"ambient": 0.2, "diffuse": 0.7, "specular": 0.3, "shininess": 10.0, "gradients": "precomputed"}"#;
    check(
        "shade_precomputed_ml",
        &small_scene(
            &format!(r#"{SHELLS_TF}, "render": {{{precomputed}}}"#),
            80,
            80,
        ),
    );
    // On a smooth field the approximation is close to central differences of the trilinear
    // field at one voxel (2 / 48 in U).
    let text = format!(
        r#"{{"volume": {{"synthetic": {{"kind": "sphere", "n": 48}}}},
            "camera": {{"eye": [1.5, 1.2, 2.8], "width": 80, "height": 80}},
            "render": {{{precomputed}}} {SHELLS_TF}}}"#
    );
    let scene = Scene::from_json(&text, ".".into()).unwrap();
    let fast = check("shade_precomputed_sphere", &scene);
    let mut exact = scene.clone();
    if let Some(sh) = exact.render.shading.as_mut() {
        sh.gradients = vkvol::scene::GradientSource::OnTheFly;
        sh.gradient_h = Some(2.0 / 48.0);
    }
    let volume = vkvol::load_scene_volume(&exact).unwrap();
    let d = compare(&fast, &reference::render(&exact, &volume), 4.0 / 255.0).unwrap();
    eprintln!("precomputed against on-the-fly at one voxel: {d}");
    assert!(d.rmse < 0.02, "the approximation strays: {d}");
    let text = format!(
        r#"{{"volume": {{"synthetic": {{"kind": "sphere", "n": [40, 28, 20], "spacing": [1, 1, 2]}}, "window": [0.1, 0.9]}},
            "model": {{"rotation_deg": [20, 35, -10]}},
            "camera": {{"eye": [0.5, 1.0, 3.8], "width": 80, "height": 80}},
            "clip": {{"enabled": true, "plane": [0.3, 0.2, 1.0, -0.1]}},
            "render": {{"threshold": 0.2, {precomputed}}} {SHELLS_TF}}}"#
    );
    check(
        "shade_precomputed_model",
        &Scene::from_json(&text, ".".into()).unwrap(),
    );
}
