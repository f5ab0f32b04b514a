//! The DVR passes' subgroup vote (`glsl/march.glsl`): where every lane of a subgroup holds a
//! sample that adds nothing (its density at most `Params::clear_below`), they read on together
//! without compositing or shading. That must change no pixel: each scene renders byte-identical
//! with the vote and without it (the module the renderer builds for a device without votes),
//! with the same samples, and (16-bit) within the texture-filter tolerance of the reference.

mod common;

use common::{TEXTURE_FILTER, assert_close, gpu_render, renderer, small_scene};
use vkvol::frame::compare;
use vkvol::reference;
use vkvol::render::skipping::{AdaptivePolicy, VotePolicy};
use vkvol::scene::Scene;

/// Opacity 0 up to 0.35, then a faint ramp: clear samples to vote on, and smooth bricks that
/// take long adaptive strides.
const FAINT_TF: &str = r#""transfer_function": {"points": [
    {"d": 0.0, "rgba": [0.5, 0.5, 0.5, 0]}, {"d": 0.35, "rgba": [0.5, 0.5, 0.5, 0]},
    {"d": 0.6, "rgba": [0.2, 0.4, 1.0, 0.02]}, {"d": 1.0, "rgba": [1.0, 0.8, 0.5, 0.06]}]}"#;

/// Opacity 0 up to 0.35, so many samples add nothing; then bands.
const BANDED_TF: &str = r#""transfer_function": {"points": [
    {"d": 0.0, "rgba": [0.5, 0.5, 0.5, 0]}, {"d": 0.35, "rgba": [0.5, 0.5, 0.5, 0]},
    {"d": 0.45, "rgba": [0.2, 0.4, 1.0, 0.08]}, {"d": 0.55, "rgba": [0, 0, 0, 0]},
    {"d": 0.7, "rgba": [1.0, 0.6, 0.1, 0.3]}, {"d": 1.0, "rgba": [1, 1, 1, 0.9]}]}"#;

const SHADING: &str =
    r#""ambient": 0.2, "diffuse": 0.7, "specular": 0.3, "shininess": 10.0, "gradient_h": 0.04"#;

#[test]
fn voting_changes_no_pixel_on_any_dvr_specialization() {
    let clip = r#""clip": {"enabled": true, "plane": [0.2, 0.1, 1.0, -0.2]}"#;
    let scenes = [
        (
            "dvr",
            format!(r#", {BANDED_TF}, "render": {{"step": 0.02}}"#),
        ),
        (
            "clip_jitter_corrected",
            format!(
                r#", {BANDED_TF}, {clip}, "render": {{"step": 0.02, "jitter": true, "opacity_correction": {{"reference_step": 0.01}}}}"#
            ),
        ),
        (
            "gray",
            r#", "render": {"step": 0.02, "classification": "gray"}"#.to_string(),
        ),
        (
            "threshold_above_the_clear_range",
            format!(r#", {BANDED_TF}, "render": {{"step": 0.02, "threshold": 0.5}}"#),
        ),
        (
            "shaded_on_the_fly_headlight",
            format!(
                r#", {BANDED_TF}, "render": {{"step": 0.02, "shading": {{{SHADING}}}}}, "light": {{"headlight": true}}"#
            ),
        ),
        (
            "shaded_precomputed_gradient_opacity",
            format!(
                r#", {BANDED_TF}, "render": {{"step": 0.02, "shading": {{{SHADING}, "gradients": "precomputed", "gradient_opacity": [0.5, 2.0]}}}}"#
            ),
        ),
        // Adaptive steps (SPEC 3b) read on through clear samples at their stride.
        (
            "adaptive",
            format!(r#", {FAINT_TF}, "render": {{"step": 0.01, "adaptive_error": 0.02}}"#),
        ),
        (
            "adaptive_shaded_precomputed",
            format!(
                r#", {FAINT_TF}, "render": {{"step": 0.01, "adaptive_error": 0.02, "shading": {{{SHADING}, "gradients": "precomputed"}}}}"#
            ),
        ),
        (
            "no_skipping",
            format!(r#", {BANDED_TF}, "render": {{"step": 0.02, "empty_space_skipping": false}}"#),
        ),
    ];
    let Some(mut r) = renderer() else { return };
    let votes = r.device().info.subgroup_vote;
    assert!(
        votes || !r.device().info.is_cpu,
        "lavapipe has subgroup votes in compute; without them this test compares a module with itself"
    );
    if !votes {
        eprintln!("this device has no subgroup votes: both renders run the module without them");
    }
    for (name, extra) in &scenes {
        let mut scene = if name.starts_with("adaptive") {
            // A smooth field, where most bricks take long strides.
            let text = format!(
                r#"{{"volume": {{"synthetic": {{"kind": "sphere", "n": 48}}}},
                    "camera": {{"eye": [1.4, 1.1, 2.9], "width": 64, "height": 64}} {extra}}}"#
            );
            Scene::from_json(&text, ".".into()).expect("test scene parses")
        } else {
            small_scene(extra, 64, 64)
        };
        if *name == "no_skipping" {
            // The camera inside the volume.
            scene.camera.eye = [0.1, 0.2, 0.3];
            scene.camera.target = [1.0, 1.0, 1.0];
        }
        let volume16 = vkvol::load_scene_volume(&scene).expect("volume");
        let volume8 = common::eight_bit(&volume16);
        // The adaptive scenes take their strides whether or not they pay.
        let adaptive = if name.starts_with("adaptive") {
            AdaptivePolicy::Always
        } else {
            AdaptivePolicy::WherePays
        };
        r.set_adaptive_policy(adaptive);
        for (bits, volume) in [("16", &volume16), ("8", &volume8)] {
            let label = format!("{name}_{bits}bit");
            r.set_vote_policy(VotePolicy::Always);
            let voted = gpu_render(&mut r, &scene, volume);
            r.set_vote_policy(VotePolicy::Off);
            let plain = gpu_render(&mut r, &scene, volume);
            r.set_vote_policy(VotePolicy::WherePays);
            let d = compare(&voted.frame, &plain.frame, 0.0).expect("same size");
            assert!(
                d.max_abs == 0.0 && d.max_alpha == 0.0,
                "{label}: the vote changed pixels: {d}"
            );
            assert_eq!(voted.samples, plain.samples, "{label}: samples");
            assert!(voted.samples > 0, "{label}: no samples");
            if bits == "16" {
                // 8-bit data meets a hard threshold through lavapipe's 8-bit filter weights,
                // which flips samples beyond this tolerance; the module without the vote is
                // held to the reference there by the other GPU tests, and the vote matches it.
                let cpu = reference::render_with_adaptive_policy(&scene, volume, adaptive);
                assert_close(&label, &voted.frame, &cpu, TEXTURE_FILTER);
            }
        }
        r.set_adaptive_policy(AdaptivePolicy::WherePays);
    }
}
