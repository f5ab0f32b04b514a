//! The study's `accumulate-N` methods on lavapipe with validation: the mean of N blue-noise
//! jittered frames falls in error against the study's ground truth as N grows, and sits on the
//! same runs (time, samples) as the fixed steps.

mod common;

use common::{assert_validation_silent, renderer, small_scene};
use vkvol::study::method::Method;
use vkvol::study::sweep::{self, SweepDesc};

#[test]
fn accumulated_error_falls_as_the_frame_count_grows() {
    let Some(mut r) = renderer() else { return };
    // A coarse step, so that one jittered frame's error is mostly the jitter's noise, which
    // the frames average away; no early termination, which would cut rays at a jittered depth.
    let scene = small_scene(
        r#", "render": {"early_termination": 1.0, "opacity_correction": {"reference_step": 0.01}},
        "transfer_function": {"points": [
            {"d": 0, "rgba": [0, 0, 0, 0]}, {"d": 0.05, "rgba": [0, 0, 0, 0]},
            {"d": 0.3, "rgba": [0.2, 0.4, 0.9, 0.03]}, {"d": 0.7, "rgba": [0.9, 0.6, 0.2, 0.08]},
            {"d": 1, "rgba": [1, 0.3, 0.1, 0.2]}]}"#,
        48,
        48,
    );
    let volume = vkvol::load_scene_volume(&scene).expect("volume");
    let step = 0.04;
    let truth = sweep::ground_truth(&scene, &volume, step, 8.0).expect("ground truth");
    let counts = [1, 4, 16];
    let desc = SweepDesc {
        steps: vec![step],
        methods: counts.map(Method::Accumulate).to_vec(),
        warmup: 0,
        repeats: 1,
        truth_divisor: 8.0,
    };
    r.upload_volume(&volume).expect("upload");
    let runs = sweep::run(
        &mut r,
        &scene,
        &volume,
        &desc,
        &truth.frame,
        &mut |_, _, _| {},
    )
    .expect("sweep");
    assert_validation_silent(r.device());
    let rmse: Vec<f64> = runs.iter().map(|run| run.metrics.rmse).collect();
    eprintln!("accumulate {counts:?}: RMSE {rmse:?}");
    assert_eq!(runs.len(), counts.len());
    for (run, n) in runs.iter().zip(counts) {
        assert_eq!(run.method, Method::Accumulate(n));
        assert!(run.samples > 0, "accumulate-{n}: no samples");
        assert!(run.gpu_ms > 0.0, "accumulate-{n}: no GPU time");
    }
    // One frame's error is the jitter's noise, well above the truth's own error...
    assert!(
        rmse[0] > 1e-3,
        "one jittered frame is already at {:.2e}",
        rmse[0]
    );
    // ... and each 4x the frames takes a good part of it away (measured on lavapipe: 8.7e-3, 5.2e-3, 2.8e-3).
    for (w, n) in rmse.windows(2).zip(counts.windows(2)) {
        assert!(
            w[1] < 0.7 * w[0],
            "accumulate-{} RMSE {:.3e} is not well under accumulate-{}'s {:.3e}",
            n[1],
            w[1],
            n[0],
            w[0]
        );
    }
    // The samples are the frames': 16 frames take about 16x one frame's.
    let ratio = runs[2].samples as f64 / runs[0].samples as f64;
    assert!((15.0..17.0).contains(&ratio), "sample ratio {ratio}");
}

#[test]
fn accumulate_names_parse_and_are_bounded() {
    assert_eq!(
        "accumulate-16".parse::<Method>().unwrap(),
        Method::Accumulate(16)
    );
    assert_eq!(Method::Accumulate(16).to_string(), "accumulate-16");
    for bad in [
        "accumulate-0",
        "accumulate-",
        "accumulate-x",
        "accumulate-5000",
    ] {
        let e = bad.parse::<Method>().unwrap_err().to_string();
        assert!(e.contains(bad) && e.contains("1024"), "{e}");
    }
    let scene = small_scene("", 16, 16);
    let s = Method::Accumulate(4).apply(&scene, 0.02).unwrap();
    assert_eq!(s.render.jitter, vkvol::scene::Jitter::BlueNoise);
    assert!(s.render.opacity_correction.is_some() && !s.render.preintegrated);
}
