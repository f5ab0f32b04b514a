//! Step-length study machinery on lavapipe with validation: timestamps, the pre-integrated pass
//! against its CPU reference, pre-integration's accuracy against the ground truth, and the
//! convergence orders of the methods (CPU and GPU) against the adaptive-quadrature truth.

mod common;

use common::{
    Tolerance, assert_close, assert_validation_silent, gpu_render, renderer, small_scene,
};
use vkvol::frame::Frame;
use vkvol::reference::{self, ExactDesc, Reference, SegmentModel};
use vkvol::render::{OutputFormat, Pass, percentile};
use vkvol::scene::Scene;
use vkvol::study::method::{Method, ground_truth_scene};
use vkvol::study::metrics::measure;
use vkvol::study::report::log_slope;
use vkvol::volume::Volume;
use vkvol::volume::synthetic::FieldKind;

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
    // With a clip plane: both renderers integrate the partial segments at the plane.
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

/// A smooth scene for convergence orders: the Marschner-Lobb field (41³, nonzero at the box
/// faces, so the Riemann sum's first-order end terms show), a piecewise-linear TF that is
/// transparent up to d = 0.05 (no jump in extinction where the density reaches 0 and the
/// threshold rule takes over), opacity correction, no clip, no early termination.
fn smooth_scene(size: u32) -> Scene {
    small_scene(
        r#", "render": {"early_termination": 1.0, "opacity_correction": {"reference_step": 0.01}},
        "transfer_function": {"points": [
            {"d": 0, "rgba": [0, 0, 0, 0]}, {"d": 0.05, "rgba": [0, 0, 0, 0]},
            {"d": 0.3, "rgba": [0.2, 0.4, 0.9, 0.03]}, {"d": 0.7, "rgba": [0.9, 0.6, 0.2, 0.08]},
            {"d": 1, "rgba": [1, 0.3, 0.1, 0.2]}]}"#,
        size,
        size,
    )
}

/// The steps the order tests fit over: errors there are far above the truth's (about 1e-8) and
/// the GPU's floors, and below saturation.
const ORDER_STEPS: [f64; 4] = [0.005, 0.01, 0.02, 0.04];

/// The adaptive-quadrature truth, checked to be far below the errors it measures.
fn exact_truth(reference: &Reference<'_>) -> Frame {
    let truth = reference::render_exact_with(
        reference,
        &ExactDesc {
            initial_step: 0.001,
            tolerance: 1e-7,
        },
    );
    let e = truth.error_rmse();
    assert!(e < 1e-7, "the ground truth's own error estimate is {e:.2e}");
    truth.frame
}

/// RMSE per step of `render(step)` against `truth`, and the fitted order.
fn order_of(truth: &Frame, mut render: impl FnMut(f64) -> Frame) -> (Vec<f64>, f64) {
    let errors: Vec<f64> = ORDER_STEPS
        .iter()
        .map(|&step| measure(&render(step), truth).rmse)
        .collect();
    let points: Vec<(f64, f64)> = ORDER_STEPS.iter().copied().zip(errors.clone()).collect();
    (errors, log_slope(&points))
}

/// Errors in short scientific notation.
fn sci(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|e| format!("{e:.2e}")).collect();
    format!("[{}]", parts.join(", "))
}

/// Corrected within 0.85-1.25, pre-integrated at least 1.8 and more accurate at every step.
fn assert_orders(who: &str, corrected: &(Vec<f64>, f64), preint: &(Vec<f64>, f64)) {
    eprintln!(
        "{who}: corrected RMSE {}, order {:.2}; preintegrated RMSE {}, order {:.2}",
        sci(&corrected.0),
        corrected.1,
        sci(&preint.0),
        preint.1
    );
    assert!(
        (0.85..=1.25).contains(&corrected.1),
        "{who}: corrected order {:.2} outside 0.85-1.25 ({})",
        corrected.1,
        sci(&corrected.0)
    );
    assert!(
        preint.1 >= 1.8,
        "{who}: pre-integration order {:.2} below 1.8 ({})",
        preint.1,
        sci(&preint.0)
    );
    for (i, step) in ORDER_STEPS.iter().enumerate() {
        assert!(
            preint.0[i] < corrected.0[i],
            "{who}: at step {step} pre-integration ({:.2e}) is not more accurate than the \
             corrected Riemann sum ({:.2e})",
            preint.0[i],
            corrected.0[i]
        );
    }
}

fn method_scene(base: &Scene, method: Method, step: f64) -> Scene {
    method.apply(base, step).expect("method")
}

#[test]
fn convergence_orders_hold_on_a_smooth_scene_cpu() {
    let base = smooth_scene(32);
    let volume = vkvol::load_scene_volume(&base).expect("volume");
    let truth = exact_truth(&Reference::new(&base, &volume));
    let corrected = order_of(&truth, |step| {
        reference::render(&method_scene(&base, Method::Corrected, step), &volume)
    });
    let preint = order_of(&truth, |step| {
        reference::render(&method_scene(&base, Method::Preintegrated, step), &volume)
    });
    assert_orders("CPU", &corrected, &preint);
}

#[test]
fn convergence_orders_hold_on_a_smooth_scene_gpu() {
    let base = smooth_scene(32);
    let volume: Volume = vkvol::load_scene_volume(&base).expect("volume");
    let truth = exact_truth(&Reference::new(&base, &volume));
    let Some(mut r) = renderer() else { return };
    r.upload_volume(&volume).expect("upload");
    let mut gpu = |method: Method, step: f64| {
        r.render(&method_scene(&base, method, step), OutputFormat::Rgba32f)
            .expect("render")
            .frame
    };
    let corrected = order_of(&truth, |step| gpu(Method::Corrected, step));
    let preint = order_of(&truth, |step| gpu(Method::Preintegrated, step));
    assert_validation_silent(r.device());
    assert_orders("GPU", &corrected, &preint);
}

#[test]
fn second_order_preintegration_is_third_order_on_a_smooth_density() {
    // On the analytic field the density is C-infinity along every ray: the quadratic model's
    // error is third order. (On trilinear data the field is only C0 across voxel-centre
    // planes, which holds every model that ignores the grid at second order; the study's
    // summary shows that.)
    let base = smooth_scene(32);
    let volume = vkvol::load_scene_volume(&base).expect("volume");
    let kind = FieldKind::MarschnerLobb;
    let truth = exact_truth(&Reference::new(&base, &volume).with_analytic_field(kind));
    let (base, volume) = (&base, &volume);
    let model = |m: SegmentModel| {
        move |step: f64| {
            let s = method_scene(base, Method::Preintegrated, step);
            reference::render_preintegrated(&s, volume, m, Some(kind))
        }
    };
    let linear = order_of(&truth, model(SegmentModel::Linear));
    let quadratic = order_of(&truth, model(SegmentModel::Quadratic));
    eprintln!(
        "analytic ML: linear RMSE {}, order {:.2}; quadratic RMSE {}, order {:.2}",
        sci(&linear.0),
        linear.1,
        sci(&quadratic.0),
        quadratic.1
    );
    assert!(
        linear.1 >= 1.8,
        "linear model order {:.2} ({})",
        linear.1,
        sci(&linear.0)
    );
    assert!(
        quadratic.1 >= 2.5,
        "second-order pre-integration order {:.2} below 2.5 ({})",
        quadratic.1,
        sci(&quadratic.0)
    );
    for (step, (q, l)) in ORDER_STEPS.iter().zip(quadratic.0.iter().zip(&linear.0)) {
        assert!(q < l, "step {step}: quadratic {q:.2e}, linear {l:.2e}");
    }
}
