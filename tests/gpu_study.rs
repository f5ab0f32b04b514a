//! Step-length study machinery on lavapipe with validation: timestamps, the pre-integrated pass
//! against its CPU reference, and pre-integration's accuracy against the ground truth.

mod common;

use common::{
    Tolerance, assert_close, assert_validation_silent, gpu_render, renderer, small_scene,
};
use vkvol::reference;
use vkvol::render::{Pass, percentile};
use vkvol::scene::Scene;
use vkvol::study::method::{Method, ground_truth_scene};
use vkvol::study::metrics::measure;

/// A TF with one narrow, nearly opaque peak: the case pre-integration exists for (a point
/// sample lands in the peak only now and then, so post-classification bands and misses it).
const PEAK_TF: &str = r#", "transfer_function": {"points": [
    {"d": 0.0, "rgba": [0, 0, 0, 0]}, {"d": 0.49, "rgba": [0, 0, 0, 0]},
    {"d": 0.5, "rgba": [1.0, 0.6, 0.2, 0.9]}, {"d": 0.51, "rgba": [0, 0, 0, 0]},
    {"d": 1.0, "rgba": [0, 0, 0, 0]}]}"#;

/// GPU pre-integration against the CPU one (the same table, f32 on the GPU and bilinear
/// weights from the texture unit, f64 and exact weights on the CPU). Table entries change by
/// up to ~0.3 between neighbouring texels across the peak, so 8-bit weights move a segment by
/// up to ~0.3/512, and density moves by the same filtering rule as in every DVR test: the
/// bound is TEXTURE_FILTER's. Measured on lavapipe (R16 volume, float filtering there): RMSE
/// 3e-6, max 1.1e-4, no outliers.
const PREINT: Tolerance = common::TEXTURE_FILTER;

fn peak_scene(render: &str, size: u32) -> Scene {
    small_scene(&format!(r#"{PEAK_TF}, "render": {{{render}}}"#), size, size)
}

#[test]
fn preintegrated_gpu_matches_reference() {
    for (name, render) in [
        (
            "preint",
            r#""step": 0.02, "preintegrated": true, "opacity_correction": {"reference_step": 0.01}"#,
        ),
        (
            "preint_no_correction",
            r#""step": 0.03, "preintegrated": true"#,
        ),
        (
            "preint_jitter",
            r#""step": 0.03, "preintegrated": true, "jitter": true, "threshold": 0.2"#,
        ),
    ] {
        let scene = peak_scene(render, 96);
        let volume = vkvol::load_scene_volume(&scene).expect("volume");
        let cpu = reference::render(&scene, &volume);
        let Some(mut r) = renderer() else { return };
        let gpu = gpu_render(&mut r, &scene, &volume);
        assert_close(name, &gpu.frame, &cpu, PREINT);
        assert!(gpu.samples > 0, "{name}: no samples");
    }
    // With a clip plane: a hidden sample ends the run of segments on both renderers.
    let extra = format!(
        r#"{PEAK_TF}, "render": {{"step": 0.02, "preintegrated": true}}, "clip": {{"enabled": true, "plane": [0.3, 0.2, 1.0, -0.1]}}"#
    );
    let scene = small_scene(&extra, 96, 96);
    let volume = vkvol::load_scene_volume(&scene).expect("volume");
    let cpu = reference::render(&scene, &volume);
    let Some(mut r) = renderer() else { return };
    let gpu = gpu_render(&mut r, &scene, &volume);
    assert_close("preint_clip", &gpu.frame, &cpu, PREINT);
}

#[test]
fn preintegration_beats_post_classification_on_a_sharp_peak() {
    // At equal step, against the fine-step opacity-corrected ground truth (step / 8).
    let base = peak_scene(r#""opacity_correction": {"reference_step": 0.01}"#, 64);
    let volume = vkvol::load_scene_volume(&base).expect("volume");
    let step = 0.02;
    let truth = reference::render(
        &ground_truth_scene(&base, step, 8.0).expect("truth scene"),
        &volume,
    );
    let rmse = |m: Method| {
        let s = m.apply(&base, step).expect("method");
        measure(&reference::render(&s, &volume), &truth).rmse
    };
    let (plain, corrected, preint) = (
        rmse(Method::Plain),
        rmse(Method::Corrected),
        rmse(Method::Preintegrated),
    );
    eprintln!(
        "RMSE at step {step}: plain {plain:.4}, corrected {corrected:.4}, preint {preint:.4}"
    );
    // The literature's large gain: at least 3x lower error than either point method.
    assert!(
        preint * 3.0 < corrected && preint * 3.0 < plain,
        "pre-integration is not clearly better: plain {plain}, corrected {corrected}, preint {preint}"
    );
    // The same holds for the GPU images.
    let Some(mut r) = renderer() else { return };
    r.upload_volume(&volume).expect("upload");
    let gpu_rmse = |m: Method, r: &mut vkvol::render::Renderer| {
        let s = m.apply(&base, step).expect("method");
        let out = r
            .render(&s, vkvol::render::OutputFormat::Rgba32f)
            .expect("render");
        measure(&out.frame, &truth).rmse
    };
    let (gc, gp) = (
        gpu_rmse(Method::Corrected, &mut r),
        gpu_rmse(Method::Preintegrated, &mut r),
    );
    assert_validation_silent(r.device());
    assert!(gp * 3.0 < gc, "GPU: corrected {gc}, preint {gp}");
}

#[test]
fn timestamps_are_positive_and_grow_with_the_sample_count() {
    let Some(mut r) = renderer() else { return };
    // Gray, no early termination: the sample count is proportional to 1 / step.
    let make = |step: f64| {
        small_scene(
            &format!(
                r#", "render": {{"classification": "gray", "early_termination": 1.0, "step": {step}}}"#
            ),
            128,
            128,
        )
    };
    let steps = [0.02, 0.01, 0.005];
    let scenes: Vec<Scene> = steps.iter().map(|&s| make(s)).collect();
    let volume = vkvol::load_scene_volume(&scenes[0]).expect("volume");
    r.upload_volume(&volume).expect("upload");
    let mut ms: Vec<Vec<f64>> = vec![Vec::new(); steps.len()];
    let mut samples = vec![0u64; steps.len()];
    // Side by side: the three steps take turns, so a slow spell of the machine hits them all.
    for _round in 0..4 {
        for (i, scene) in scenes.iter().enumerate() {
            let t = r.time_pass(scene, Pass::Dvr, 1, 3).expect("time");
            assert!(t.p10_ms() <= t.median_ms() && t.median_ms() <= t.p90_ms());
            ms[i].extend(&t.ms);
            samples[i] = t.samples;
        }
    }
    assert_validation_silent(r.device());
    for (i, v) in ms.iter().enumerate() {
        assert!(
            v.iter().all(|&x| x.is_finite() && x > 0.0),
            "step {}: non-positive GPU times {v:?}",
            steps[i]
        );
    }
    let medians: Vec<f64> = ms.iter().map(|v| percentile(v, 0.5)).collect();
    eprintln!("samples {samples:?}, median ms {medians:?}");
    // Step / 4 takes about 4x the samples...
    let ratio = samples[2] as f64 / samples[0] as f64;
    assert!((3.5..4.5).contains(&ratio), "sample ratio {ratio}");
    // ... and more GPU time, monotonely in the sample count.
    assert!(
        medians[0] < medians[1] && medians[1] < medians[2],
        "GPU time is not monotone in the sample count: {medians:?} ms for {samples:?} samples"
    );
    assert!(
        medians[2] > 1.5 * medians[0],
        "4x the samples took only {:.2}x the time",
        medians[2] / medians[0]
    );
}
