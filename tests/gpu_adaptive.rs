//! Adaptive sampling (SPEC §3b): the scheme itself (`AdaptivePolicy::Always`), the GPU against
//! the f64 reference of the same scheme, and the bound it promises: against the lattice image
//! (`adaptive_error = 0`), RMSE <= 1/255 and the 99th percentile <= 3/255 at
//! `adaptive_error = 1/255`, on every test scene, never with more samples; a larger bound takes
//! fewer. And what users get (`WherePays`): where the scheme cannot save enough to pay for its
//! walk, the longest stride whose probes stay within the bound (`render::stride`), else the
//! lattice image itself, on the GPU and in the reference alike.

mod common;

use std::path::Path;

use common::{TEXTURE_FILTER, assert_close, gpu_render, renderer, small_scene};
use vkvol::frame::compare;
use vkvol::reference;
use vkvol::render::Rendered;
use vkvol::render::skipping::AdaptivePolicy;
use vkvol::render::stride;
use vkvol::scene::Scene;

/// SPEC §3b's unit: one PNG level.
const LEVEL: f64 = 1.0 / 255.0;

const BANDED_TF: &str = r#", "transfer_function": {"points": [
    {"d": 0.0, "rgba": [0, 0, 0, 0]}, {"d": 0.35, "rgba": [0, 0, 0, 0]},
    {"d": 0.45, "rgba": [0.2, 0.4, 1.0, 0.08]}, {"d": 0.55, "rgba": [0, 0, 0, 0]},
    {"d": 0.7, "rgba": [1.0, 0.6, 0.1, 0.3]}, {"d": 1.0, "rgba": [1, 1, 1, 0.9]}]}"#;

/// A smooth, mostly faint TF over the sphere field: where adaptive steps have room.
const FAINT_TF: &str = r#", "transfer_function": {"points": [
    {"d": 0.0, "rgba": [0, 0, 0, 0]}, {"d": 0.2, "rgba": [0.2, 0.3, 0.6, 0.01]},
    {"d": 0.7, "rgba": [0.9, 0.6, 0.3, 0.05]}, {"d": 1.0, "rgba": [1, 1, 1, 0.8]}]}"#;

fn scenes() -> Vec<(&'static str, Scene)> {
    let sphere = |extra: &str| {
        let text = format!(
            r#"{{"volume": {{"synthetic": {{"kind": "sphere", "n": 48}}}},
                "camera": {{"eye": [1.4, 1.1, 2.9], "width": 72, "height": 72}},
                "render": {{"step": 0.01, "opacity_correction": {{"reference_step": 0.01}} {extra}}}
                {FAINT_TF}}}"#
        );
        Scene::from_json(&text, ".".into()).unwrap()
    };
    vec![
        ("ml_banded", small_scene(BANDED_TF, 72, 72)),
        (
            "ml_banded_oc",
            small_scene(
                &format!(
                    r#"{BANDED_TF}, "render": {{"step": 0.005, "opacity_correction": {{"reference_step": 0.01}}}}"#
                ),
                72,
                72,
            ),
        ),
        ("sphere_faint", sphere("")),
        ("sphere_faint_jitter", sphere(r#", "jitter": true"#)),
        (
            "sphere_faint_clip",
            sphere(r#"}, "clip": {"enabled": true, "plane": [0.2, 0.1, 1.0, -0.2]"#),
        ),
        // The threshold cuts the TF where it is not 0: steps across it jump (their bound
        // carries the contribution just above it).
        ("sphere_faint_threshold", sphere(r#", "threshold": 0.5"#)),
        (
            "sphere_faint_shaded",
            sphere(
                r#", "shading": {"ambient": 0.3, "diffuse": 0.7, "specular": 0.2, "shininess": 10, "gradient_h": 0.03}"#,
            ),
        ),
    ]
}

fn with_error(scene: &Scene, e: f64) -> Scene {
    let mut s = scene.clone();
    s.render.adaptive_error = e;
    s
}

/// Holds the GPU frame `fast` to the bound against the lattice frame `lattice` (RMSE <= 1/255,
/// p99 <= 3/255), saying how far it is and the samples each took.
fn assert_within_bound(what: &str, fast: &Rendered, lattice: &Rendered) {
    let d = compare(&fast.frame, &lattice.frame, 3.0 * LEVEL).unwrap();
    eprintln!(
        "{what}: {d}; samples {} vs {}",
        fast.samples, lattice.samples
    );
    assert!(d.rmse <= LEVEL && d.p99 <= 3.0 * LEVEL, "{what}: {d}");
}

#[test]
fn adaptive_gpu_matches_its_reference() {
    for (name, scene) in scenes() {
        let adaptive = with_error(&scene, LEVEL);
        let volume = vkvol::load_scene_volume(&adaptive).unwrap();
        let walk =
            reference::Reference::with_adaptive_policy(&adaptive, &volume, AdaptivePolicy::Always);
        let cpu = walk.render();
        let Some(mut r) = renderer() else { return };
        r.set_adaptive_policy(AdaptivePolicy::Always);
        let gpu = gpu_render(&mut r, &adaptive, &volume);
        r.set_adaptive_policy(AdaptivePolicy::WherePays);
        // The same walk takes the same samples (up to f32 rounding at the bricks' faces): a
        // run that started where its last stride overshot would take fewer.
        let (g, c) = (gpu.samples as f64, walk.samples() as f64);
        eprintln!("adaptive_{name}: samples GPU {g} reference {c}");
        assert!(
            (g - c).abs() <= 2e-3 * c,
            "adaptive_{name}: samples GPU {g}, reference {c}"
        );
        assert_close(
            &format!("adaptive_{name}"),
            &gpu.frame,
            &cpu,
            TEXTURE_FILTER,
        );
    }
}

#[test]
fn adaptive_holds_the_bound_and_never_takes_more_samples() {
    for (name, scene) in scenes() {
        let adaptive = with_error(&scene, LEVEL);
        let volume = vkvol::load_scene_volume(&scene).unwrap();
        // The f64 reference: the scheme's own error, without texture filtering in it.
        let d = compare(
            &reference::render_with_adaptive_policy(&adaptive, &volume, AdaptivePolicy::Always),
            &reference::render(&scene, &volume),
            3.0 * LEVEL,
        )
        .unwrap();
        eprintln!("{name} (reference, adaptive vs lattice): {d}");
        assert!(d.rmse <= LEVEL && d.p99 <= 3.0 * LEVEL, "{name}: {d}");
        let Some(mut r) = renderer() else { continue };
        let lattice = gpu_render(&mut r, &scene, &volume);
        r.set_adaptive_policy(AdaptivePolicy::Always);
        let fast = gpu_render(&mut r, &adaptive, &volume);
        r.set_adaptive_policy(AdaptivePolicy::WherePays);
        assert_within_bound(&format!("{name} (GPU, adaptive)"), &fast, &lattice);
        assert!(fast.samples <= lattice.samples, "{name}: more samples");
    }
}

#[test]
fn adaptive_zero_is_the_lattice_and_a_larger_bound_saves_more() {
    let (_, scene) = scenes().remove(2);
    let volume = vkvol::load_scene_volume(&scene).unwrap();
    let Some(mut r) = renderer() else { return };
    r.set_adaptive_policy(AdaptivePolicy::Always);
    let lattice = gpu_render(&mut r, &scene, &volume);
    let zero = gpu_render(&mut r, &with_error(&scene, 0.0), &volume);
    assert_eq!(lattice.frame.pixels, zero.frame.pixels);
    let small = gpu_render(&mut r, &with_error(&scene, LEVEL), &volume);
    let large = gpu_render(&mut r, &with_error(&scene, 8.0 * LEVEL), &volume);
    r.set_adaptive_policy(AdaptivePolicy::WherePays);
    assert!(
        large.samples < small.samples && small.samples < lattice.samples,
        "samples: lattice {}, E = 1/255 {}, E = 8/255 {}",
        lattice.samples,
        small.samples,
        large.samples
    );
}

/// Users' policy on the test scenes at 1/255. The per-brick scheme saves a few percent at
/// most there, so it does not run; users get the stride whose probes stay within the bound
/// (`render::stride`), else the lattice. The GPU and the reference take the same stride. Each
/// frame holds the bound against its lattice image, takes no more samples, and is the lattice
/// image itself at stride 1. Some scene keeps the lattice and some takes a stride, so the test
/// decides both ways.
#[test]
fn users_get_the_stride_their_probes_accept_else_the_lattice() {
    let mut strides = Vec::new();
    let mut scheme_saved = false;
    for (name, scene) in scenes() {
        let adaptive = with_error(&scene, LEVEL);
        let volume = vkvol::load_scene_volume(&scene).unwrap();
        let cpu_stride = reference::adaptive_stride(&adaptive, &volume);
        let cpu = reference::render(&adaptive, &volume);
        let cpu_lattice = reference::render(&scene, &volume);
        let d = compare(&cpu, &cpu_lattice, 3.0 * LEVEL).unwrap();
        eprintln!("{name} (reference, stride {cpu_stride} vs lattice): {d}");
        assert!(d.rmse <= LEVEL && d.p99 <= 3.0 * LEVEL, "{name}: {d}");
        if cpu_stride == 1.0 {
            assert_eq!(cpu.pixels, cpu_lattice.pixels, "{name}: not the lattice");
        }
        let Some(mut r) = renderer() else { continue };
        let lattice = gpu_render(&mut r, &scene, &volume);
        let stride = r.adaptive_stride(&adaptive).unwrap();
        assert_eq!(
            stride, cpu_stride,
            "{name}: the GPU and the reference differ"
        );
        let users = gpu_render(&mut r, &adaptive, &volume);
        assert_within_bound(&format!("{name} (GPU, stride {stride})"), &users, &lattice);
        assert_close(&format!("users_{name}"), &users.frame, &cpu, TEXTURE_FILTER);
        if stride == 1.0 {
            assert_eq!(users.frame.pixels, lattice.frame.pixels, "{name}: image");
            assert_eq!(users.samples, lattice.samples, "{name}: samples");
        } else {
            assert!(users.samples < lattice.samples, "{name}: samples");
        }
        strides.push(stride);
        // Where the per-brick scheme itself leaves the lattice, not running it was a decision.
        r.set_adaptive_policy(AdaptivePolicy::Always);
        let scheme = gpu_render(&mut r, &adaptive, &volume);
        r.set_adaptive_policy(AdaptivePolicy::WherePays);
        scheme_saved |= scheme.samples < lattice.samples;
    }
    if renderer().is_some() {
        assert!(
            scheme_saved,
            "the per-brick scheme saved samples on no scene"
        );
        assert!(
            strides.contains(&1.0) && strides.iter().any(|&k| k > 1.0),
            "strides {strides:?}: the test decides one way only"
        );
    }
}

/// A frame larger than the probe (`PROBE_SIDE`): the probe, at half the resolution here,
/// stands for the frame, which still holds the bound.
#[test]
fn a_probe_smaller_than_the_frame_still_holds_the_bound() {
    let (_, mut scene) = scenes().remove(2);
    scene.camera.width = 2 * stride::PROBE_SIDE + 20;
    scene.camera.height = 2 * stride::PROBE_SIDE;
    assert_eq!(
        stride::probe_size(scene.camera.width, scene.camera.height),
        (stride::PROBE_SIDE + 10, stride::PROBE_SIDE)
    );
    let volume = vkvol::load_scene_volume(&scene).unwrap();
    let Some(mut r) = renderer() else { return };
    let adaptive = with_error(&scene, LEVEL);
    let lattice = gpu_render(&mut r, &scene, &volume);
    let k = r.adaptive_stride(&adaptive).unwrap();
    let users = gpu_render(&mut r, &adaptive, &volume);
    assert!(k > 1.0, "the faint sphere takes a stride");
    assert_within_bound(&format!("stride {k}"), &users, &lattice);
}

/// The viewer's frames: one that moves (uncounted) keeps the stride probed for the scene it
/// moves from, where only the camera differs; a settled frame, or any other change, probes.
#[test]
fn a_moving_view_keeps_the_stride_of_the_scene_it_moves_from() {
    let (_, scene) = scenes().remove(2);
    let adaptive = with_error(&scene, LEVEL);
    let volume = vkvol::load_scene_volume(&scene).unwrap();
    let Some(mut r) = renderer() else { return };
    r.upload_volume(&volume).unwrap();
    let probed = |r: &common::Gpu| r.last_adaptive_steps().map(|(s, steps)| (s.clone(), steps));
    r.prepare_for_target(&adaptive, true).unwrap();
    let (first, steps) = probed(&r).unwrap();
    assert_eq!(first, adaptive);
    assert!(matches!(steps, stride::Steps::Stride(_)), "{steps:?}");
    let mut moved = adaptive.clone();
    moved.camera.eye[0] += 0.3;
    r.prepare_for_target(&moved, false).unwrap();
    assert_eq!(probed(&r).unwrap().0, adaptive, "a moving frame probed");
    r.prepare_for_target(&moved, true).unwrap();
    assert_eq!(
        probed(&r).unwrap().0,
        moved,
        "the settled frame kept the old probe"
    );
    let mut other = moved.clone();
    other.render.threshold = 0.05;
    r.prepare_for_target(&other, false).unwrap();
    assert_eq!(
        probed(&r).unwrap().0,
        other,
        "a new TF or threshold kept the old probe"
    );
    common::assert_validation_silent(r.device());
}

/// The shared datasets' presets, when the files are here: the scheme's bound on real data.
#[test]
fn adaptive_holds_the_bound_on_real_presets() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let mut ran = 0;
    for preset in ["engine", "vismale", "aneurism", "daisy"] {
        let mut scene = Scene::load(&dir.join(format!("{preset}.json"))).unwrap();
        if !scene.volume_path().is_some_and(|p| p.exists()) {
            eprintln!("skipping {preset}: its volume file is not here");
            continue;
        }
        scene.camera.width = 96;
        scene.camera.height = 96;
        scene.render.adaptive_error = 0.0;
        // The presets that choose their steps against the integral (SPEC 3c) instead.
        scene.render.integral_error = 0.0;
        let volume = vkvol::load_scene_volume(&scene).unwrap();
        let Some(mut r) = renderer() else { return };
        let lattice = gpu_render(&mut r, &scene, &volume);
        r.set_adaptive_policy(AdaptivePolicy::Always);
        let fast = gpu_render(&mut r, &with_error(&scene, LEVEL), &volume);
        r.set_adaptive_policy(AdaptivePolicy::WherePays);
        assert_within_bound(preset, &fast, &lattice);
        // What users get, at a size whose probe is a quarter of the frame.
        scene.camera.width = 4 * stride::PROBE_SIDE;
        scene.camera.height = 4 * stride::PROBE_SIDE;
        let lattice = gpu_render(&mut r, &scene, &volume);
        let adaptive = with_error(&scene, LEVEL);
        let k = r.adaptive_stride(&adaptive).unwrap();
        let users = gpu_render(&mut r, &adaptive, &volume);
        assert_within_bound(&format!("{preset}, users (stride {k})"), &users, &lattice);
        ran += 1;
    }
    eprintln!("real presets checked: {ran}");
}
