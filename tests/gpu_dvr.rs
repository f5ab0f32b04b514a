//! DVR and MIP on the GPU against the CPU reference (SPEC §3–5), on lavapipe with validation.

mod common;

use common::{TEXTURE_FILTER, assert_close, gpu_render, renderer, small_scene};
use vkvol::frame::compare;
use vkvol::reference;
use vkvol::scene::Scene;
use vkvol::volume::Volume;

/// A banded TF with sharp edges, so classification errors show.
const BANDED_TF: &str = r#", "transfer_function": {"points": [
    {"d": 0.0, "rgba": [0, 0, 0, 0]}, {"d": 0.35, "rgba": [0, 0, 0, 0]},
    {"d": 0.45, "rgba": [0.2, 0.4, 1.0, 0.08]}, {"d": 0.55, "rgba": [0, 0, 0, 0]},
    {"d": 0.7, "rgba": [1.0, 0.6, 0.1, 0.3]}, {"d": 1.0, "rgba": [1, 1, 1, 0.9]}]}"#;

fn check(name: &str, scene: &Scene) -> vkvol::render::Rendered {
    let volume = vkvol::load_scene_volume(scene).expect("volume");
    check_volume(name, scene, &volume)
}

/// The scene's volume requantized to 8 bits.
fn eight_bit(scene: &Scene) -> Volume {
    common::eight_bit(&vkvol::load_scene_volume(scene).expect("volume"))
}

fn check_volume(name: &str, scene: &Scene, volume: &Volume) -> vkvol::render::Rendered {
    let volume = volume.clone();
    let cpu = reference::render(scene, &volume);
    let Some(mut r) = renderer() else {
        return vkvol::render::Rendered {
            frame: cpu,
            samples: 0,
            gpu_ms: 0.0,
            flags: 0,
        };
    };
    let gpu = gpu_render(&mut r, scene, &volume);
    assert_close(name, &gpu.frame, &cpu, TEXTURE_FILTER);
    assert!(gpu.samples > 0, "{name}: the pass reported no samples");
    gpu
}

#[test]
fn dvr_gray() {
    let scene = small_scene(
        r#", "render": {"classification": "gray", "threshold": 0.5, "step": 0.02}"#,
        96,
        96,
    );
    check("dvr_gray", &scene);
}

#[test]
fn dvr_tf() {
    check("dvr_tf", &small_scene(BANDED_TF, 96, 96));
}

#[test]
fn dvr_8bit_volume() {
    let scene = small_scene(BANDED_TF, 96, 96);
    check_volume("dvr_tf_8bit", &scene, &eight_bit(&scene));
    let gray = small_scene(
        r#", "render": {"classification": "gray", "threshold": 0.3}"#,
        96,
        96,
    );
    check_volume("dvr_gray_8bit", &gray, &eight_bit(&gray));
}

#[test]
fn dvr_clip_plane() {
    let extra =
        format!(r#"{BANDED_TF}, "clip": {{"enabled": true, "plane": [0.3, 0.2, 1.0, -0.1]}}"#);
    let clipped = small_scene(&extra, 96, 96);
    check("dvr_clip_plane", &clipped);
    // The plane must matter: without it the image differs.
    let open = small_scene(BANDED_TF, 96, 96);
    let volume = vkvol::load_scene_volume(&open).unwrap();
    let d = compare(
        &reference::render(&open, &volume),
        &reference::render(&clipped, &volume),
        0.02,
    )
    .unwrap();
    assert!(
        d.outlier_fraction() > 0.05,
        "clip plane changed too little: {d}"
    );
}

#[test]
fn dvr_jitter() {
    let extra = format!(r#"{BANDED_TF}, "render": {{"jitter": true, "step": 0.03}}"#);
    check("dvr_jitter", &small_scene(&extra, 96, 96));
}

#[test]
fn dvr_opacity_correction() {
    let extra = format!(
        r#"{BANDED_TF}, "render": {{"step": 0.025, "opacity_correction": {{"reference_step": 0.01}}}}"#
    );
    check("dvr_opacity_correction", &small_scene(&extra, 96, 96));
}

#[test]
fn dvr_early_termination() {
    let gray = r#", "render": {"classification": "gray", "early_termination": 0.5}"#;
    let early = small_scene(gray, 96, 96);
    let stopped = check("dvr_early_termination", &early);
    // Early termination must matter in this scene: running to the end gives another image and
    // takes more samples.
    let late = small_scene(
        r#", "render": {"classification": "gray", "early_termination": 1.0}"#,
        96,
        96,
    );
    let volume = vkvol::load_scene_volume(&late).unwrap();
    let d = compare(&reference::render(&late, &volume), &stopped.frame, 0.02).unwrap();
    assert!(d.max_abs > 0.1, "early termination made no difference: {d}");
    if let Some(mut r) = renderer() {
        let full = common::gpu_render(&mut r, &late, &volume);
        assert!(
            full.samples > stopped.samples,
            "{} vs {}",
            full.samples,
            stopped.samples
        );
    }
}

#[test]
fn mip_gray_and_tf() {
    check(
        "mip_gray",
        &small_scene(
            r#", "render": {"mode": "mip", "classification": "gray"}"#,
            80,
            80,
        ),
    );
    let extra = format!(r#"{BANDED_TF}, "render": {{"mode": "mip", "threshold": 0.4}}"#);
    check("mip_tf", &small_scene(&extra, 80, 80));
    // The pass takes the running maximum before the window and applies the window and the
    // threshold once: a window that clamps both ends and a threshold inside it must give SPEC
    // 5's image (the largest windowed density over the threshold).
    let windowed = Scene::from_json(
        r#"{"volume": {"synthetic": {"kind": "marschner_lobb", "n": 41}, "window": [0.3, 0.6]},
            "camera": {"eye": [1.6, 1.9, 2.6], "width": 80, "height": 80},
            "render": {"mode": "mip", "classification": "gray", "threshold": 0.5}}"#,
        ".".into(),
    )
    .expect("scene");
    let frame = check("mip_windowed", &windowed).frame;
    // Both kinds of pixel occur: background (no density over the threshold) and lit.
    let alpha = |keep: fn(f32) -> bool| frame.pixels.iter().any(|p| keep(p[3]));
    assert!(
        alpha(|a| a == 0.0) && alpha(|a| a > 0.5),
        "mip_windowed: background and lit pixels"
    );
}

#[test]
fn camera_inside_the_volume() {
    let extra = format!(
        r#"{BANDED_TF}, "camera": {{"eye": [0.1, 0.2, 0.3], "target": [1, 0.5, -1], "width": 96, "height": 96, "fov_y_deg": 70}}"#
    );
    let text =
        format!(r#"{{"volume": {{"synthetic": {{"kind": "marschner_lobb", "n": 41}}}}{extra}}}"#);
    let scene = Scene::from_json(&text, ".".into()).unwrap();
    check("camera_inside", &scene);
}

#[test]
fn rotated_translated_anisotropic_model() {
    let text = format!(
        r#"{{"volume": {{"synthetic": {{"kind": "sphere", "n": [40, 28, 20], "spacing": [1, 1, 2]}}}},
            "model": {{"translation": [0.2, -0.1, 0.3], "rotation_deg": [20, 35, -10], "scale": 1.3}},
            "camera": {{"eye": [0.5, 1.0, 3.8], "width": 96, "height": 96}},
            "render": {{"threshold": 0.2}} {BANDED_TF}}}"#
    );
    let scene = Scene::from_json(&text, ".".into()).unwrap();
    check("model_transform", &scene);
}

#[test]
fn non_square_image() {
    let scene = small_scene(BANDED_TF, 120, 64);
    let out = check("non_square", &scene);
    assert_eq!((out.frame.width, out.frame.height), (120, 64));
}

#[test]
fn ray_grazing_a_box_edge() {
    // Look straight down the edge x = 1, y = 1 of the box: rays there enter and leave through
    // faces at nearly the same t, or touch only an edge.
    let text = r#"{"volume": {"synthetic": {"kind": "marschner_lobb", "n": 32}},
            "camera": {"eye": [1.0, 1.0, 4.0], "target": [1.0, 1.0, 0.0], "fov_y_deg": 10, "width": 64, "height": 64},
            "render": {"classification": "gray"}, "background": [0.2, 0.3, 0.4]}"#;
    let scene = Scene::from_json(text, ".".into()).unwrap();
    check("grazing_edge", &scene);
}

#[test]
fn empty_volume_gives_exactly_the_background() {
    let text = r#"{"volume": {"synthetic": {"kind": "sphere", "n": 16}, "window": [0.5, 1.0]},
        "render": {"threshold": 0.0}, "background": [0.25, 0.5, 0.75],
        "camera": {"eye": [0, 0, 3.5], "width": 48, "height": 48},
        "clip": {"enabled": true, "plane": [0, 0, 1, 2]}}"#;
    // The clip plane z + 2 > 0 hides the whole box: every pixel must be the background exactly.
    let scene = Scene::from_json(text, ".".into()).unwrap();
    let volume = vkvol::load_scene_volume(&scene).unwrap();
    let Some(mut r) = renderer() else { return };
    let out = gpu_render(&mut r, &scene, &volume);
    for p in &out.frame.pixels {
        assert_eq!(*p, [0.25, 0.5, 0.75, 0.0]);
    }
}

#[test]
fn mirrored_view_gives_the_mirrored_image() {
    // The sphere field is symmetric under x -> -x: a camera mirrored in x sees the mirror image.
    let make = |x: f64| {
        let text = format!(
            r#"{{"volume": {{"synthetic": {{"kind": "sphere", "n": 33}}}},
                "camera": {{"eye": [{x}, 0.8, 3.0], "width": 64, "height": 64}},
                "render": {{"classification": "gray", "threshold": 0.1}}}}"#
        );
        Scene::from_json(&text, ".".into()).unwrap()
    };
    let (left, right) = (make(-1.2), make(1.2));
    let volume = vkvol::load_scene_volume(&left).unwrap();
    let Some(mut r) = renderer() else { return };
    let a = gpu_render(&mut r, &left, &volume).frame;
    let b = gpu_render(&mut r, &right, &volume).frame;
    let mut worst: f32 = 0.0;
    for y in 0..64 {
        for x in 0..64 {
            let (p, q) = (a.at(x, y), b.at(63 - x, y));
            for c in 0..4 {
                worst = worst.max((p[c] - q[c]).abs());
            }
        }
    }
    // Mirrored rays sample mirrored texel positions; only filtering-weight rounding differs.
    assert!(worst < 0.02, "mirror images differ by {worst}");
}

#[test]
fn validation_canary_catches_a_bad_call() {
    // Proves the layer is active and its messages reach the log: an invalid buffer size.
    let Some(r) = renderer() else { return };
    let device = r.device().clone();
    let info = ash::vk::BufferCreateInfo::default()
        .size(0)
        .usage(ash::vk::BufferUsageFlags::STORAGE_BUFFER);
    // SAFETY: deliberately invalid (size 0) to provoke the layer; the buffer, if any, is
    // destroyed at once.
    unsafe {
        if let Ok(b) = device.raw.create_buffer(&info, None) {
            device.raw.destroy_buffer(b, None);
        }
    }
    let messages = device.validation_log().take();
    assert!(
        messages
            .iter()
            .any(|m| m.contains("VUID-VkBufferCreateInfo-size")),
        "validation layer did not report the zero-size buffer: {messages:?}"
    );
}
