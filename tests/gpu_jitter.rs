//! Jitter on the GPU against the CPU reference (issue 29): SPEC §3's `"blue_noise"`, and
//! progressive refinement (the mean of N frames, each reading the noise at its own
//! `FrameOffset`), on lavapipe with validation.

mod common;

use common::{TEXTURE_FILTER, assert_close, gpu_render, renderer, small_scene};
use vkvol::frame::{Accumulation, Frame, compare};
use vkvol::reference;
use vkvol::render::OutputFormat;
use vkvol::scene::Scene;
use vkvol::scene::jitter::FrameOffset;

/// A banded TF with sharp edges over a coarse step: wood-grain that jitter must move.
const BANDED: &str = r#", "transfer_function": {"points": [
    {"d": 0.0, "rgba": [0, 0, 0, 0]}, {"d": 0.35, "rgba": [0, 0, 0, 0]},
    {"d": 0.45, "rgba": [0.2, 0.4, 1.0, 0.08]}, {"d": 0.55, "rgba": [0, 0, 0, 0]},
    {"d": 0.7, "rgba": [1.0, 0.6, 0.1, 0.3]}, {"d": 1.0, "rgba": [1, 1, 1, 0.9]}]}"#;

fn scene(jitter: &str, size: u32) -> Scene {
    let extra = format!(
        r#"{BANDED}, "render": {{"jitter": {jitter}, "step": 0.04,
            "opacity_correction": {{"reference_step": 0.01}}}}"#
    );
    small_scene(&extra, size, size)
}

/// RGB RMSE between two frames.
fn rmse(a: &Frame, b: &Frame) -> f64 {
    compare(a, b, 1.0).expect("same size").rmse
}

#[test]
fn blue_noise_dvr_matches_the_reference_and_differs_from_ign() {
    let blue = scene(r#""blue_noise""#, 96);
    let volume = vkvol::load_scene_volume(&blue).unwrap();
    let cpu_blue = reference::render(&blue, &volume);
    let cpu_ign = reference::render(&scene("true", 96), &volume);
    let cpu_off = reference::render(&scene("false", 96), &volume);
    // The offsets matter: at a step of 0.04 each noise gives its own image.
    for (name, other) in [("ign", &cpu_ign), ("no jitter", &cpu_off)] {
        let d = compare(&cpu_blue, other, 4.0 / 255.0).unwrap();
        assert!(
            d.outlier_fraction() > 0.05,
            "blue noise against {name}: {d}"
        );
    }
    let Some(mut r) = renderer() else { return };
    let gpu = gpu_render(&mut r, &blue, &volume);
    assert_close("dvr_blue_noise", &gpu.frame, &cpu_blue, TEXTURE_FILTER);
    assert!(gpu.samples > 0, "the pass reported no samples");
}

#[test]
fn the_mean_of_n_gpu_frames_matches_the_reference_mean_and_converges() {
    let size = 64;
    for jitter in [r#""blue_noise""#, r#""ign""#] {
        let s = scene(jitter, size);
        let volume = vkvol::load_scene_volume(&s).unwrap();
        // The converged image: the reference mean of many frames.
        let converged = reference::render_accumulated(&s, &volume, 128);
        let Some(mut r) = renderer() else { return };
        r.upload_volume(&volume).unwrap();
        let mut sum = Accumulation::default();
        let mut errors = Vec::new();
        for i in 0..16 {
            r.set_frame_offset(FrameOffset::frame(i));
            let frame = r.render(&s, OutputFormat::Rgba32f).expect("render").frame;
            assert!(
                frame.pixels.iter().any(|p| p[3] > 0.05),
                "frame {i} drew nothing"
            );
            sum.add(&frame);
            let n = sum.count();
            if [1, 4, 16].contains(&n) {
                let cpu = reference::render_accumulated(&s, &volume, n);
                let name = format!("accumulate_{}_{n}", jitter.trim_matches('"'));
                assert_close(&name, &sum.mean(), &cpu, TEXTURE_FILTER);
                errors.push((n, rmse(&sum.mean(), &converged)));
            }
        }
        r.set_frame_offset(FrameOffset::NONE);
        common::assert_validation_silent(r.device());
        drop(r);
        eprintln!("{jitter}: RMSE against the converged image by N: {errors:?}");
        // Measured on lavapipe (64 x 64): blue noise 0.026, 0.014, 0.006 at N = 1, 4, 16;
        // interleaved gradient noise 0.023, 0.016, 0.0034.
        for w in errors.windows(2) {
            assert!(
                w[1].1 < 0.85 * w[0].1,
                "{jitter}: the error did not fall from N = {} to {}: {errors:?}",
                w[0].0,
                w[1].0
            );
        }
    }
}

#[test]
fn frame_zero_is_the_scenes_own_image() {
    let s = scene(r#""blue_noise""#, 48);
    let volume = vkvol::load_scene_volume(&s).unwrap();
    let own = reference::render(&s, &volume);
    let first = reference::render_accumulated(&s, &volume, 1);
    assert_eq!(own.pixels, first.pixels);
    let shifted = reference::Reference::new(&s, &volume)
        .with_frame_offset(FrameOffset::frame(3))
        .render();
    let d = compare(&own, &shifted, 4.0 / 255.0).unwrap();
    assert!(
        d.outlier_fraction() > 0.05,
        "frame 3 reads other offsets: {d}"
    );
}
