//! `render.integral_error` (SPEC 3c) and `--estimate-error`, judged against the ground truth:
//! the study's adaptive-quadrature integral for DVR, and for shaded DVR and MIP (which that
//! quadrature does not model) the f64 reference at a step 128 times shorter than the scenes'
//! (first order at worst, so its own error is under 1/100 of the errors it judges).
//!
//! Scenes of nine kinds, 32x32 (the probes are the frame itself), all starting the search at
//! step 0.02, where most of them are outside the bound, so the search must refine:
//! a smooth field with the TF visible at the faces, sharp bands, a thin shell, a smooth
//! sphere, shaded, MIP, a clip plane, the camera inside the volume, anisotropic voxels.
//!
//! Planted bugs these fail on (tried, see the branch's report): an estimate off by 2x (the
//! Richardson factor halved), a refinement that never triggers (the step never shortened),
//! and the verification skipped (the step the search met taken as it is).

mod common;

use common::{Tolerance, assert_close, assert_validation_silent, renderer};
use vkvol::frame::{Frame, compare};
use vkvol::policy::integral::{COST_SHARE, Steps};
use vkvol::policy::skipping::AdaptivePolicy;
use vkvol::reference::{self, ExactDesc, Reference};
use vkvol::render::OutputFormat;
use vkvol::scene::{Mode, Scene, steps};
use vkvol::volume::Volume;

/// One PNG level: the bound every scene asks for.
const E: f64 = 1.0 / 255.0;

const SMOOTH_TF: &str = r#"{"points": [
    {"d": 0, "rgba": [0, 0, 0, 0]}, {"d": 0.05, "rgba": [0, 0, 0, 0]},
    {"d": 0.3, "rgba": [0.2, 0.4, 0.9, 0.03]}, {"d": 0.7, "rgba": [0.9, 0.6, 0.2, 0.08]},
    {"d": 1, "rgba": [1, 0.3, 0.1, 0.2]}]}"#;

const BANDS_TF: &str = r#"{"points": [
    {"d": 0, "rgba": [0, 0, 0, 0]}, {"d": 0.4, "rgba": [0, 0, 0, 0]},
    {"d": 0.45, "rgba": [1.0, 0.6, 0.2, 0.4]}, {"d": 0.5, "rgba": [0, 0, 0, 0]},
    {"d": 0.65, "rgba": [0, 0, 0, 0]}, {"d": 0.7, "rgba": [0.2, 0.5, 1.0, 0.3]},
    {"d": 0.75, "rgba": [0, 0, 0, 0]}, {"d": 1, "rgba": [0, 0, 0, 0]}]}"#;

const SHELL_TF: &str = r#"{"points": [
    {"d": 0, "rgba": [0, 0, 0, 0]}, {"d": 0.27, "rgba": [0, 0, 0, 0]},
    {"d": 0.3, "rgba": [0.9, 0.8, 0.3, 0.5]}, {"d": 0.33, "rgba": [0, 0, 0, 0]},
    {"d": 1, "rgba": [0, 0, 0, 0]}]}"#;

const SPHERE_TF: &str = r#"{"points": [
    {"d": 0.0, "rgba": [0, 0, 0, 0]}, {"d": 0.05, "rgba": [0, 0, 0, 0]},
    {"d": 0.3, "rgba": [0.1, 0.3, 0.9, 0.03]}, {"d": 0.6, "rgba": [0.2, 0.9, 0.4, 0.06]},
    {"d": 1.0, "rgba": [1.0, 0.2, 0.1, 0.3]}]}"#;

/// A case: name, scene JSON (the volume, camera and render keys), voxel spacing to impose.
struct Case {
    name: &'static str,
    json: String,
    spacing: Option<[f64; 3]>,
}

fn dvr(kind: &str, tf: &str, extra: &str, render: &str) -> String {
    format!(
        r#"{{"volume": {{"synthetic": {{"kind": "{kind}", "n": 41}}}},
            "camera": {{"eye": [1.6, 1.9, 2.6], "width": 32, "height": 32}} {extra},
            "render": {{"step": 0.02, "integral_error": {E},
                        "opacity_correction": {{"reference_step": 0.01}} {render}}},
            "transfer_function": {tf}}}"#
    )
}

fn cases() -> Vec<Case> {
    let case = |name, json| Case {
        name,
        json,
        spacing: None,
    };
    let shading =
        r#", "shading": {"ambient": 0.3, "diffuse": 0.7, "specular": 0.2, "shininess": 10.0}"#;
    vec![
        case("smooth field", dvr("marschner_lobb", SMOOTH_TF, "", "")),
        case("sharp bands", dvr("marschner_lobb", BANDS_TF, "", "")),
        case("thin shell", dvr("sphere", SHELL_TF, "", "")),
        case("smooth sphere", dvr("sphere", SPHERE_TF, "", "")),
        case("shaded", dvr("marschner_lobb", SMOOTH_TF, "", shading)),
        case(
            "mip",
            format!(
                r#"{{"volume": {{"synthetic": {{"kind": "marschner_lobb", "n": 41}}}},
                    "camera": {{"eye": [1.6, 1.9, 2.6], "width": 32, "height": 32}},
                    "render": {{"mode": "mip", "step": 0.02, "integral_error": {E}}}}}"#
            ),
        ),
        case(
            "clip plane",
            dvr(
                "marschner_lobb",
                SMOOTH_TF,
                r#", "clip": {"enabled": true, "plane": [0.3, 0.2, 1.0, -0.1]}"#,
                "",
            ),
        ),
        case(
            "camera inside",
            dvr("marschner_lobb", SMOOTH_TF, "", r#", "max_steps": 2000"#).replace(
                r#""eye": [1.6, 1.9, 2.6]"#,
                r#""eye": [0.3, 0.2, 0.6], "target": [-0.2, -0.1, -1.0], "fov_y_deg": 60"#,
            ),
        ),
        Case {
            name: "anisotropic",
            json: dvr("marschner_lobb", SMOOTH_TF, "", ""),
            spacing: Some([1.0, 1.0, 2.5]),
        },
    ]
}

fn load(case: &Case) -> (Scene, Volume) {
    let scene = Scene::from_json(&case.json, ".".into()).expect("test scene parses");
    let mut volume = vkvol::load_scene_volume(&scene).expect("synthetic volume");
    if let Some(s) = case.spacing {
        volume.spacing = s;
    }
    (scene, volume)
}

/// The truth `scene` converges to (see the module).
fn truth(scene: &Scene, volume: &Volume) -> Frame {
    let fine = steps::stepped(scene, 0.02 / 128.0);
    if scene.render.mode == Mode::Mip || scene.render.shading.is_some() {
        return reference::render(&fine, volume);
    }
    let exact = reference::render_exact_with(
        &Reference::new(&fine, volume),
        &ExactDesc {
            initial_step: 0.001,
            tolerance: 1e-7,
        },
    );
    assert!(
        exact.error_rmse() < 1e-6,
        "truth error {:.1e}",
        exact.error_rmse()
    );
    exact.frame
}

/// The samples `scene`'s full image takes at `steps` on the reference's per-brick walk (a
/// threshold of nothing for a uniform step: the same walk, so both skip the same empty bricks).
fn samples(scene: &Scene, volume: &Volume, steps: Steps) -> u64 {
    let steps = Steps {
        threshold: steps.threshold.max(1e-12),
        ..steps
    };
    let s = steps::with_steps(scene, steps);
    let reference = Reference::with_adaptive_policy(&s, volume, AdaptivePolicy::Always);
    reference.render();
    reference.samples()
}

/// `(rmse, p99)` of `image` against `truth`.
fn error(image: &Frame, truth: &Frame) -> (f64, f64) {
    let d = compare(image, truth, f64::INFINITY).expect("same size");
    (d.rmse, d.p99)
}

#[test]
fn integral_error_holds_its_bound_against_the_truth_and_estimates_within_2x() {
    let mut meets = 0;
    let mut cheaper = 0;
    let mut fewer = 0;
    let mut compared = 0;
    let mut regions = 0;
    let mut worst: f64 = 0.0;
    let mut near = 0;
    let mut failures = Vec::new();
    let mut estimates = 0;
    for case in cases() {
        let (scene, volume) = load(&case);
        let truth = truth(&scene, &volume);
        let choice = reference::integral_choice(&scene, &volume).expect("a choice");
        let image = reference::render(&scene, &volume);
        let (rmse, p99) = error(&image, &truth);
        // The longest uniform step (of a ladder in steps of 2^(1/4)) whose image meets the bound.
        let best = (0..24)
            .map(|k| 0.04 * 2f64.powf(-f64::from(k) / 4.0))
            .find(|&h| {
                let (r, p) = error(
                    &reference::render(&steps::stepped(&scene, h), &volume),
                    &truth,
                );
                r <= E && p <= 4.0 * E
            });
        eprintln!(
            "{}: chose step {:.5} ({} probes, estimated RMSE {:.2}/255 p99 {:.2}/255, order \
             {:.2}); against the truth RMSE {:.2}/255 p99 {:.2}/255; longest uniform step \
             meeting the bound {:?}",
            case.name,
            choice.step,
            choice.probes,
            choice.estimate.rmse * 255.0,
            choice.estimate.p99 * 255.0,
            choice.estimate.order,
            rmse * 255.0,
            p99 * 255.0,
            best
        );
        if rmse <= E && p99 <= 4.0 * E {
            meets += 1;
        } else {
            failures.push(format!(
                "{}: RMSE {:.2}/255, p99 {:.2}/255",
                case.name,
                rmse * 255.0,
                p99 * 255.0
            ));
        }
        if best.is_some_and(|b| choice.step >= b) {
            cheaper += 1;
        }
        // Samples against the best uniform step's and against the uniform step the search
        // started the per-brick choice from, DVR (the per-brick walk counts them).
        if let (Mode::Dvr, Some(b)) = (scene.render.mode, best) {
            let chosen = Steps {
                step: choice.step,
                threshold: choice.threshold,
            };
            let ours = samples(&scene, &volume, chosen);
            let theirs = samples(&scene, &volume, Steps::uniform(b));
            eprintln!(
                "{}: threshold {:.2e}, {ours} samples against the best uniform step's {theirs} \
                 ({:.2}x)",
                case.name,
                choice.threshold,
                ours as f64 / theirs as f64
            );
            compared += 1;
            fewer += usize::from(ours < theirs);
            worst = worst.max(ours as f64 / theirs as f64);
            near += usize::from(ours as f64 <= 1.06 * theirs as f64);
            if choice.threshold > 0.0 {
                regions += 1;
                let (probe, uniform) = choice.samples;
                if probe as f64 > COST_SHARE * uniform as f64 {
                    failures.push(format!(
                        "{}: per-brick strides took {probe} samples on the probe against the \
                         uniform step's {uniform}",
                        case.name
                    ));
                }
            }
        }
        // --estimate-error at uniform steps where the error is well above the truth's: within
        // a factor of 2 of the error against the truth.
        for h in [0.02, 0.01] {
            let mut uniform = steps::stepped(&scene, h);
            uniform.render.integral_error = 0.0;
            let est = reference::estimate_error(&uniform, &volume);
            let (r, _) = error(&reference::render(&uniform, &volume), &truth);
            let ratio = est.rmse / r;
            eprintln!(
                "{} at step {h}: estimated RMSE {:.3}/255, against the truth {:.3}/255 \
                 (ratio {ratio:.2}, order {:.2})",
                case.name,
                est.rmse * 255.0,
                r * 255.0,
                est.order
            );
            if !(0.5..=2.0).contains(&ratio) {
                failures.push(format!(
                    "{} at step {h}: the estimate is {ratio:.2}x the truth's RMSE",
                    case.name
                ));
            }
            estimates += 1;
        }
    }
    eprintln!(
        "{meets} of 9 scenes meet the bound; {cheaper} took a step at least as long as the \
         longest uniform step of the ladder that meets it; {regions} of {compared} DVR scenes \
         took per-brick strides, {fewer} fewer samples than that step; {estimates} estimates \
         checked"
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    // Measured (round 13, with the verification): per-brick strides on 2 of 8 DVR scenes
    // (smooth field and clip plane, 0.58x and 0.54x the best uniform step's samples); fewer
    // samples than the best uniform step on 3 of 8 (the smooth sphere 0.41x besides), within
    // 1.06x on 5 (shaded 1.05x, anisotropic 1.01x), the most 1.14x (sharp bands, which the
    // verification leaves: its direct estimate does not meet; camera inside 1.13x). Without
    // the verification: shaded 1.27x, anisotropic 1.25x, camera inside 1.57x. The issue's goal,
    // fewer on most, is still not met in samples (see docs/studies/README.md). These floors
    // hold what was measured, and fail where per-brick strides never trigger or the
    // verification never lengthens the step.
    assert!(
        regions >= 2 && fewer >= 3 && near >= 5 && worst <= 1.15,
        "per-brick strides on {regions} of {compared} DVR scenes, fewer samples than the best \
         uniform step on {fewer}, within 1.06x on {near}, at most {worst:.2}x its samples"
    );
}

/// GPU and reference agree within the DVR tolerance (each on its own probes: f32 moves the
/// chosen step by a little, and the images by less than the tolerance's RMSE), and the
/// GPU's image meets the bound too.
#[test]
fn integral_error_on_the_gpu_matches_the_reference() {
    let Some(mut r) = renderer() else { return };
    let tol: Tolerance = common::TEXTURE_FILTER;
    for case in cases()
        .into_iter()
        .filter(|c| matches!(c.name, "smooth field" | "shaded" | "mip" | "clip plane"))
    {
        let (scene, volume) = load(&case);
        let cpu_choice = reference::integral_choice(&scene, &volume).expect("a choice");
        let cpu = reference::render(&scene, &volume);
        r.upload_volume(&volume).expect("upload");
        let gpu_choice = r
            .integral_choice(&scene)
            .expect("probes")
            .expect("a choice");
        let gpu = r.render(&scene, OutputFormat::Rgba32f).expect("render");
        assert!(gpu.samples > 0, "{}: the GPU took no samples", case.name);
        eprintln!(
            "{}: CPU step {:.5} threshold {:.2e}, GPU step {:.5} threshold {:.2e}",
            case.name, cpu_choice.step, cpu_choice.threshold, gpu_choice.step, gpu_choice.threshold
        );
        // One uniform step each: the same within f32. Per-brick strides: the lattice and
        // threshold may differ by a rung where two candidates are close (each judged within
        // the bound), so the images are held to each other and to the truth.
        let ratio = gpu_choice.step / cpu_choice.step;
        let uniform = gpu_choice.threshold == 0.0 && cpu_choice.threshold == 0.0;
        assert!(
            !uniform || (0.9..=1.1).contains(&ratio),
            "{}: GPU step {:.5}, CPU {:.5}",
            case.name,
            gpu_choice.step,
            cpu_choice.step
        );
        assert_close(case.name, &gpu.frame, &cpu, tol);
        if gpu_choice.threshold > 0.0 {
            // The same per-brick walk takes the same samples (up to f32 rounding at the
            // bricks' faces): a run that started where its last stride overshot would take
            // fewer.
            let steps = Steps {
                step: gpu_choice.step,
                threshold: gpu_choice.threshold,
            };
            let (g, c) = (gpu.samples as f64, samples(&scene, &volume, steps) as f64);
            eprintln!("{}: samples GPU {g}, reference {c}", case.name);
            assert!(
                (g - c).abs() <= 2e-3 * c,
                "{}: samples GPU {g}, reference {c}",
                case.name
            );
        }
        let (rmse, p99) = error(&gpu.frame, &truth(&scene, &volume));
        assert!(
            rmse <= E && p99 <= 4.0 * E,
            "{}: GPU RMSE {:.2}/255, p99 {:.2}/255",
            case.name,
            rmse * 255.0,
            p99 * 255.0
        );
    }
    assert_validation_silent(r.device());
}
