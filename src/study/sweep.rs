//! The step-length sweep: every method at every step, timed on the GPU and measured against one
//! ground truth from the CPU reference.
//!
//! For DVR the ground truth is the ray integral the corrected and pre-integrated methods
//! converge to, by adaptive quadrature ([`reference::render_exact`]: pieces between voxel-centre
//! planes, RK4 refined from `min_step / truth_divisor` until two refinements agree), with its
//! own error estimate ([`GroundTruth::error`]). For shaded DVR (which the quadrature does not
//! shade) and isosurfaces it is the f64 reference at
//! `min_step / truth_divisor` (8 at least) with 8 halvings ([`ground_truth_scene`]). The plain
//! method does not converge to either: its opacity per unit length grows with the sample
//! count, so as its step shrinks it converges to a more opaque image. The study shows that as
//! an error that stops falling. Methods with no GPU pass ([`Method::cpu_only`]) are rendered by
//! the CPU reference and have no GPU time (NaN). No file output here ([`super::report`] writes
//! the files).

use std::time::Instant;

use super::method::{Method, ground_truth_scene};
use super::metrics::{Metrics, measure};
use crate::error::{Error, Result};
use crate::frame::{Accumulation, Frame};
use crate::reference::{self, ExactDesc, SegmentModel};
use crate::render::{OutputFormat, Pass, Renderer, Timing};
use crate::scene::jitter::FrameOffset;
use crate::scene::{Mode, Scene};
use crate::volume::Volume;

/// The DVR ground truth's refinement stops when two refinements agree to this per unit of
/// ray length (each colour channel and the transmittance).
pub const TRUTH_TOLERANCE: f64 = 1e-7;

/// The least error the DVR ground truth states: its frames are stored in f32, whose rounding
/// alone is an RMSE of about this for values up to 1.
pub const TRUTH_F32_FLOOR: f64 = 3e-8;

/// What to sweep.
#[derive(Clone, Debug)]
pub struct SweepDesc {
    /// The steps (world units), ascending.
    pub steps: Vec<f64>,
    /// The methods.
    pub methods: Vec<Method>,
    /// Untimed dispatches before the timed ones.
    pub warmup: usize,
    /// Timed dispatches per run (median and spread come from these).
    pub repeats: usize,
    /// The ground truth's step is the smallest step divided by this (at least 8).
    pub truth_divisor: f64,
}

/// One method at one step.
#[derive(Clone, Debug)]
pub struct Run {
    /// The method.
    pub method: Method,
    /// The step (world units).
    pub step: f64,
    /// Median GPU milliseconds of one dispatch (NaN for a CPU-only method).
    pub gpu_ms: f64,
    /// 10th percentile GPU milliseconds.
    pub gpu_ms_p10: f64,
    /// 90th percentile GPU milliseconds.
    pub gpu_ms_p90: f64,
    /// Samples taken, over all pixels.
    pub samples: u64,
    /// Samples per second at the median time.
    pub samples_per_s: f64,
    /// Error figures against the ground truth.
    pub metrics: Metrics,
    /// The image (RGBA32F).
    pub frame: Frame,
}

/// The ground truth of a study.
#[derive(Clone, Debug)]
pub struct GroundTruth {
    /// The image.
    pub frame: Frame,
    /// Its step: the first quadrature sub-step for DVR, the march step for isosurfaces.
    pub step: f64,
    /// Seconds the CPU reference took.
    pub seconds: f64,
    /// Its own estimated RMSE (DVR: against the coarser of its last two refinements, a
    /// conservative bound); `None` where no estimate exists (isosurfaces).
    pub error: Option<f64>,
}

/// `count` steps from `min` to `max`, evenly spaced in log scale (both ends included).
///
/// # Errors
/// [`Error::Scene`] (key `steps`) unless `0 < min <= max` and `count >= 1` (with `min == max`
/// only for `count == 1`).
pub fn log_steps(min: f64, max: f64, count: usize) -> Result<Vec<f64>> {
    let bad = |why: &str| Error::scene("steps", format!("{min}:{max}:{count}: {why}"));
    if !(min.is_finite() && max.is_finite() && min > 0.0 && max >= min) {
        return Err(bad("need 0 < MIN <= MAX"));
    }
    match count {
        0 => Err(bad("COUNT must be at least 1")),
        1 => Ok(vec![min]),
        _ if min == max => Err(bad("MIN equals MAX: use COUNT 1")),
        _ => {
            let (a, b) = (min.ln(), max.ln());
            Ok((0..count)
                .map(|i| (a + (b - a) * i as f64 / (count - 1) as f64).exp())
                .collect())
        }
    }
}

/// Renders the ground truth for `scene` on the CPU reference.
///
/// # Errors
/// [`Error::Scene`] when the fine-step scene fails validation.
pub fn ground_truth(
    scene: &Scene,
    volume: &Volume,
    min_step: f64,
    divisor: f64,
) -> Result<GroundTruth> {
    let truth_scene = ground_truth_scene(scene, min_step, divisor)?;
    let start = Instant::now();
    // The adaptive quadrature does not shade: a shaded scene's truth is the f64 Riemann sum
    // at the fine step, as for isosurfaces.
    if scene.render.mode == Mode::Dvr && scene.render.shading.is_none() {
        let desc = ExactDesc {
            initial_step: truth_scene.render.step,
            tolerance: TRUTH_TOLERANCE,
        };
        let exact = reference::render_exact(&truth_scene, volume, &desc);
        return Ok(GroundTruth {
            error: Some(exact.error_rmse().max(TRUTH_F32_FLOOR)),
            frame: exact.frame,
            step: desc.initial_step,
            seconds: start.elapsed().as_secs_f64(),
        });
    }
    let frame = reference::render(&truth_scene, volume);
    Ok(GroundTruth {
        frame,
        step: truth_scene.render.step,
        seconds: start.elapsed().as_secs_f64(),
        error: None,
    })
}

/// What bounds a method's error from below at the smallest step, whatever the step does.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Floor {
    /// The method.
    pub method: Method,
    /// RMSE of its GPU image against the CPU reference of the same method and step: the
    /// device's own error (f32, fixed-point filter weights).
    pub device: f64,
    /// For table pre-integration: RMSE of the CPU table image against the same linear model
    /// integrated without a table: the table's interpolation error.
    pub table: Option<f64>,
}

impl Floor {
    /// The larger of the two.
    pub fn rmse(&self) -> f64 {
        self.device.max(self.table.unwrap_or(0.0))
    }
}

/// The [`Floor`] of each GPU method, measured at the smallest step (CPU-only and
/// accumulated methods have none).
///
/// # Errors
/// [`Error::Scene`] when a method does not fit the scene.
pub fn floors(runs: &[Run], scene: &Scene, volume: &Volume) -> Result<Vec<Floor>> {
    let mut floors = Vec::new();
    let Some(min_step) = runs.iter().map(|r| r.step).reduce(f64::min) else {
        return Ok(floors);
    };
    for r in runs
        .iter()
        // An accumulated mean has no one-frame reference to hold it to.
        .filter(|r| r.step == min_step && !r.method.cpu_only() && r.method.frames() == 1)
    {
        let s = r.method.apply(scene, r.step)?;
        let cpu = reference::render(&s, volume);
        let table = s.render.preintegrated.then(|| {
            let exact = reference::render_preintegrated(&s, volume, SegmentModel::Linear, None);
            measure(&cpu, &exact).rmse
        });
        floors.push(Floor {
            method: r.method,
            device: measure(&r.frame, &cpu).rmse,
            table,
        });
    }
    Ok(floors)
}

/// Runs every method at every step on the GPU (the volume must already be uploaded) and
/// measures each image against `truth`. `progress(done, total, what)` is called before each run.
///
/// # Errors
/// [`Error::Scene`] when a method does not fit the scene, Vulkan errors from the renderer.
pub fn run(
    renderer: &mut Renderer,
    scene: &Scene,
    volume: &Volume,
    desc: &SweepDesc,
    truth: &Frame,
    progress: &mut dyn FnMut(usize, usize, &str),
) -> Result<Vec<Run>> {
    if desc.truth_divisor < 8.0 {
        return Err(Error::scene(
            "truth_divisor",
            format!("{} is below 8", desc.truth_divisor),
        ));
    }
    let total = desc.steps.len() * desc.methods.len();
    let mut runs = Vec::with_capacity(total);
    for &step in &desc.steps {
        for &method in &desc.methods {
            progress(runs.len(), total, &format!("{method} step {step:.5}"));
            let s = method.apply(scene, step)?;
            if method.cpu_only() {
                let frame =
                    reference::render_preintegrated(&s, volume, SegmentModel::Quadratic, None);
                runs.push(Run {
                    method,
                    step,
                    gpu_ms: f64::NAN,
                    gpu_ms_p10: f64::NAN,
                    gpu_ms_p90: f64::NAN,
                    samples: 0,
                    samples_per_s: 0.0,
                    metrics: measure(&frame, truth),
                    frame,
                });
                continue;
            }
            if method.frames() > 1 {
                runs.push(accumulated(renderer, &s, method, step, desc, truth)?);
                continue;
            }
            let pass = Pass::for_scene(&s);
            let rendered = renderer.render_pass(&s, pass, OutputFormat::Rgba32f)?;
            let timing = renderer.time_pass(&s, pass, desc.warmup, desc.repeats.max(1))?;
            runs.push(Run {
                method,
                step,
                gpu_ms: timing.median_ms(),
                gpu_ms_p10: timing.p10_ms(),
                gpu_ms_p90: timing.p90_ms(),
                samples: rendered.samples,
                samples_per_s: timing.samples_per_second(),
                metrics: measure(&rendered.frame, truth),
                frame: rendered.frame,
            });
        }
    }
    progress(total, total, "done");
    Ok(runs)
}

/// `method`'s mean of N frames of `scene` (already the method's), frame `i` reading its noise
/// at [`FrameOffset::frame`]`(i)`, accumulated in f64. Its time is N times one jittered
/// frame's, timed as every run is (the frames differ only in where they read the noise), and
/// its samples are the sum over the frames.
fn accumulated(
    renderer: &mut Renderer,
    scene: &Scene,
    method: Method,
    step: f64,
    desc: &SweepDesc,
    truth: &Frame,
) -> Result<Run> {
    let n = method.frames();
    let pass = Pass::for_scene(scene);
    let mut sum = Accumulation::default();
    let mut samples = 0;
    let mut frames = || -> Result<Timing> {
        for i in 0..n {
            renderer.set_frame_offset(FrameOffset::frame(i));
            let one = renderer.render_pass(scene, pass, OutputFormat::Rgba32f)?;
            sum.add(&one.frame);
            samples += one.samples;
        }
        renderer.set_frame_offset(FrameOffset::frame(1));
        renderer.time_pass(scene, pass, desc.warmup, desc.repeats.max(1))
    };
    let timing = frames();
    renderer.set_frame_offset(FrameOffset::NONE);
    let timing = timing?;
    let frame = sum.mean();
    let frames = f64::from(n);
    Ok(Run {
        method,
        step,
        gpu_ms: frames * timing.median_ms(),
        gpu_ms_p10: frames * timing.p10_ms(),
        gpu_ms_p90: frames * timing.p90_ms(),
        samples,
        samples_per_s: timing.samples_per_second(),
        metrics: measure(&frame, truth),
        frame,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_steps_are_geometric_with_both_ends() {
        let s = log_steps(0.002, 0.05, 5).unwrap();
        assert_eq!(s.len(), 5);
        assert!((s[0] - 0.002).abs() < 1e-15 && (s[4] - 0.05).abs() < 1e-15);
        let r = s[1] / s[0];
        for w in s.windows(2) {
            assert!((w[1] / w[0] - r).abs() < 1e-12);
        }
        assert_eq!(log_steps(0.01, 0.01, 1).unwrap(), vec![0.01]);
        assert!(log_steps(0.0, 0.1, 3).is_err());
        assert!(log_steps(0.1, 0.01, 3).is_err());
        assert!(log_steps(0.01, 0.1, 0).is_err());
    }

    /// The quadrature does not shade: a shaded scene's truth is the shaded f64 Riemann sum at
    /// the fine step, and differs from the unshaded quadrature's.
    #[test]
    fn a_shaded_truth_is_shaded() {
        let mut scene = Scene::builtin_default();
        scene.camera.width = 16;
        scene.camera.height = 16;
        scene.render.shading = Some(crate::scene::Shading::default());
        let volume = crate::load_scene_volume(&scene).unwrap();
        let truth = ground_truth(&scene, &volume, 0.02, 8.0).unwrap();
        assert!(truth.error.is_none());
        let fine = ground_truth_scene(&scene, 0.02, 8.0).unwrap();
        let shaded = reference::render(&fine, &volume);
        assert_eq!(measure(&truth.frame, &shaded).rmse, 0.0);
        scene.render.shading = None;
        let unshaded = ground_truth(&scene, &volume, 0.02, 8.0).unwrap();
        assert!(measure(&truth.frame, &unshaded.frame).rmse > 1e-3);
    }
}
