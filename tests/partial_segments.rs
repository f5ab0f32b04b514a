//! Pre-integration's partial segments (SPEC 4): the stretches from the ray's entry to its first
//! sample, from its last sample to its exit and where the clip plane cuts the ray are
//! integrated over their own length, so the methods keep their orders where the transfer
//! function is visible at the box faces and at the clip plane. Every scene here has both: the
//! Marschner-Lobb field is nonzero at the faces, and the plane cuts through the visible
//! density, once where the rays enter by it and once where they leave by it.
//!
//! A partial segment integrated over the full step's length (the bug these tests exist for)
//! adds up to a step's worth of colour at every clip plane crossing: the pre-integrated
//! order falls to about 1 and the Riemann sum beats it at the coarse steps.

mod common;

use common::{assert_validation_silent, renderer, small_scene};
use vkvol::frame::Frame;
use vkvol::reference::{self, ExactDesc, Reference, SegmentModel};
use vkvol::render::OutputFormat;
use vkvol::scene::Scene;
use vkvol::study::method::Method;
use vkvol::study::metrics::measure;
use vkvol::study::report::log_slope;
use vkvol::volume::synthetic::FieldKind;

/// The two clip planes: `(name, plane)`; the camera looks along about -(0.45, 0.54, 0.72).
const PLANES: [(&str, [f64; 4]); 2] = [
    // Hides the part nearest the camera: rays enter the visible part by the plane.
    ("clip entry", [0.3, 0.2, 1.0, -0.1]),
    // Hides the far part: rays leave by the plane.
    ("clip exit", [-0.3, -0.2, -1.0, -0.1]),
];

/// The smooth scene of `tests/gpu_study.rs` (a TF transparent up to d = 0.05, visible where
/// the field meets the faces, opacity correction, no early termination) with `plane` on.
fn clipped_scene(plane: [f64; 4], size: u32) -> Scene {
    small_scene(
        &format!(
            r#", "render": {{"early_termination": 1.0, "opacity_correction": {{"reference_step": 0.01}}}},
            "clip": {{"enabled": true, "plane": {plane:?}}},
            "transfer_function": {{"points": [
                {{"d": 0, "rgba": [0, 0, 0, 0]}}, {{"d": 0.05, "rgba": [0, 0, 0, 0]}},
                {{"d": 0.3, "rgba": [0.2, 0.4, 0.9, 0.03]}}, {{"d": 0.7, "rgba": [0.9, 0.6, 0.2, 0.08]}},
                {{"d": 1, "rgba": [1, 0.3, 0.1, 0.2]}}]}}"#
        ),
        size,
        size,
    )
}

/// The steps the orders are fitted over (far above the truth's error, below saturation).
const STEPS: [f64; 4] = [0.005, 0.01, 0.02, 0.04];

/// The adaptive-quadrature truth (it cuts its pieces at the clip plane), checked to be far
/// below the errors it measures.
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

/// RMSE per step against `truth` and the fitted order.
fn order_of(truth: &Frame, mut render: impl FnMut(f64) -> Frame) -> (Vec<f64>, f64) {
    let errors: Vec<f64> = STEPS
        .iter()
        .map(|&step| measure(&render(step), truth).rmse)
        .collect();
    let points: Vec<(f64, f64)> = STEPS.iter().copied().zip(errors.clone()).collect();
    (errors, log_slope(&points))
}

fn sci(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|e| format!("{e:.2e}")).collect();
    format!("[{}]", parts.join(", "))
}

/// Pre-integrated order at least 1.8 and more accurate than the Riemann sum at every step.
fn assert_preint_orders(who: &str, corrected: &(Vec<f64>, f64), preint: &(Vec<f64>, f64)) {
    eprintln!(
        "{who}: corrected RMSE {}, order {:.2}; preintegrated RMSE {}, order {:.2}",
        sci(&corrected.0),
        corrected.1,
        sci(&preint.0),
        preint.1
    );
    assert!(
        preint.1 >= 1.8,
        "{who}: pre-integration order {:.2} below 1.8 ({})",
        preint.1,
        sci(&preint.0)
    );
    for (i, step) in STEPS.iter().enumerate() {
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
fn preintegration_is_second_order_at_the_faces_and_the_clip_plane_cpu() {
    for (name, plane) in PLANES {
        let base = clipped_scene(plane, 32);
        let volume = vkvol::load_scene_volume(&base).expect("volume");
        let truth = exact_truth(&Reference::new(&base, &volume));
        let render = |m: Method| {
            let (base, volume) = (&base, &volume);
            move |step: f64| reference::render(&method_scene(base, m, step), volume)
        };
        let corrected = order_of(&truth, render(Method::Corrected));
        let preint = order_of(&truth, render(Method::Preintegrated));
        assert_preint_orders(&format!("CPU, {name}"), &corrected, &preint);
        // Jittered rays start with a partial segment of their own.
        let jitter = order_of(&truth, render(Method::PreintegratedJitter));
        let jittered = order_of(&truth, render(Method::CorrectedJitter));
        assert_preint_orders(&format!("CPU jitter, {name}"), &jittered, &jitter);
    }
}

#[test]
fn preintegration_is_second_order_at_the_faces_and_the_clip_plane_gpu() {
    let Some(mut r) = renderer() else { return };
    for (name, plane) in PLANES {
        let base = clipped_scene(plane, 32);
        let volume = vkvol::load_scene_volume(&base).expect("volume");
        let truth = exact_truth(&Reference::new(&base, &volume));
        r.upload_volume(&volume).expect("upload");
        let mut gpu = |method: Method, step: f64| {
            let out = r
                .render(&method_scene(&base, method, step), OutputFormat::Rgba32f)
                .expect("render");
            assert!(out.samples > 0, "{name}: the GPU took no samples");
            out.frame
        };
        let corrected = order_of(&truth, |step| gpu(Method::Corrected, step));
        let preint = order_of(&truth, |step| gpu(Method::Preintegrated, step));
        assert_preint_orders(&format!("GPU, {name}"), &corrected, &preint);
    }
    assert_validation_silent(r.device());
}

#[test]
fn second_order_preintegration_keeps_its_orders_at_the_clip_plane() {
    for (name, plane) in PLANES {
        let base = clipped_scene(plane, 32);
        let volume = vkvol::load_scene_volume(&base).expect("volume");
        let (base, volume) = (&base, &volume);
        let quadratic = |analytic: Option<FieldKind>| {
            move |step: f64| {
                let s = method_scene(base, Method::Preintegrated2, step);
                reference::render_preintegrated(&s, volume, SegmentModel::Quadratic, analytic)
            }
        };
        // Trilinear data: C0 across voxel-centre planes, which holds every model that ignores
        // the grid at second order.
        let truth = exact_truth(&Reference::new(base, volume));
        let trilinear = order_of(&truth, quadratic(None));
        // The analytic field: C-infinity along rays, the quadratic model's third order.
        let kind = FieldKind::MarschnerLobb;
        let truth = exact_truth(&Reference::new(base, volume).with_analytic_field(kind));
        let analytic = order_of(&truth, quadratic(Some(kind)));
        eprintln!(
            "{name}: preintegrated2 trilinear RMSE {}, order {:.2}; analytic RMSE {}, order {:.2}",
            sci(&trilinear.0),
            trilinear.1,
            sci(&analytic.0),
            analytic.1
        );
        assert!(
            trilinear.1 >= 1.8,
            "{name}: trilinear order {:.2} below 1.8 ({})",
            trilinear.1,
            sci(&trilinear.0)
        );
        assert!(
            analytic.1 >= 2.5,
            "{name}: analytic order {:.2} below 2.5 ({})",
            analytic.1,
            sci(&analytic.0)
        );
    }
}
