//! Adaptive steps by one stride for the whole frame (SPEC §3b), where the per-brick bound
//! cannot pay (`skipping::adaptive_pays`).
//!
//! The per-brick bound is a proof, and on real data a loose one: CT and MRI noise gives every
//! brick a wide range, so it saves a few percent at most (docs/perf.md §5, §11). Yet SPEC §3b
//! judges the bound on images, by the RMSE and the 99th percentile of the difference to the
//! lattice image, and a longer uniform step keeps those far inside `E` on many scenes
//! (VisMale at 2 mm: RMSE 0.4/255, p99 2/255). So the renderer *measures* them: it renders a
//! probe of the frame (the same camera, scaled down by a whole factor to between
//! [`PROBE_SIDE`] and twice that on its shorter side, or the frame itself where it is smaller)
//! on the lattice and at [`STRIDES`], each step's opacity corrected for its length
//! (`1 - (1 - alpha)^(len / ref)`, SPEC §3b), and takes the longest stride whose probe stays
//! within [`RMSE_SHARE`] and [`P99_SHARE`] of `E`; else the lattice. The shares leave room for
//! what a probe smaller than the frame misses (a quarter of a 512² frame's pixels per axis);
//! where the probe is the frame itself, the check is exact. It is a measurement, not a proof:
//! SPEC §3b's "wherever it can bound the change" read as "judged on images", as SPEC says the
//! bound is.
//!
//! The GPU and the f64 reference decide alike ([`choose`], each on its own probe images), so
//! each can be held to the other at the stride it took.

use crate::error::Result;
use crate::frame::{Frame, compare};
use crate::scene::{Mode, OpacityCorrection, Scene};

/// Which adaptive steps users get on a scene (SPEC §3b).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Steps {
    /// The per-brick scheme: it can pay (`skipping::adaptive_pays`).
    Bricks,
    /// One stride for the frame, in lattice steps, that its probes accepted.
    Stride(f64),
    /// The lattice: the `adaptive_error = 0` image.
    Lattice,
}

impl Steps {
    /// The steps in words, for people (the `Display` form is the bench table's column).
    pub fn describe(self) -> String {
        match self {
            Steps::Bricks => "the per-brick scheme".to_string(),
            Steps::Stride(k) => format!("{k}x the step, the longest its probes accept"),
            Steps::Lattice => {
                "the lattice (no longer step held the bound on the probes)".to_string()
            }
        }
    }
}

impl std::fmt::Display for Steps {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Steps::Bricks => write!(f, "bricks"),
            Steps::Stride(k) => write!(f, "x{k}"),
            Steps::Lattice => write!(f, "lattice"),
        }
    }
}

/// The strides a frame may take, in lattice steps, shortest first. [`choose`] searches them by
/// bisection, taking a probe's error to grow with the stride (it did on every scene measured,
/// docs/perf.md §11), so it draws at most three probes beside the lattice's.
pub const STRIDES: [f64; 6] = [1.25, 1.5, 1.75, 2.0, 2.5, 3.0];

/// The probe's shorter side at least, in pixels (or the frame's, where it is smaller): the
/// frame is probed at `1 / f` of its size per axis, `f = floor(shorter side / PROBE_SIDE)`.
pub const PROBE_SIDE: u32 = 128;

/// A stride is taken where its probe's RMSE against the lattice probe is at most this share
/// of `E` ...
pub const RMSE_SHARE: f64 = 0.75;

/// ... and its 99th percentile at most this share (the issue's bound on the frame is `3 E`).
pub const P99_SHARE: f64 = 2.5;

/// Whether `scene` asks for adaptive steps that a stride could give: DVR with `E > 0` and
/// without pre-integration (whose table is built for the lattice step).
pub fn applies(scene: &Scene) -> bool {
    let r = &scene.render;
    r.mode == Mode::Dvr && r.adaptive_error > 0.0 && !r.preintegrated
}

/// The probe's size for a frame of `width x height`.
pub fn probe_size(width: u32, height: u32) -> (u32, u32) {
    let f = (width.min(height) / PROBE_SIDE).max(1);
    (width.div_ceil(f), height.div_ceil(f))
}

/// `scene` on a lattice `stride` times as long: every step's opacity corrected for its length
/// against the scene's own reference step, and at most as many lattice steps' length of ray.
/// A stride of 1 is the lattice (`adaptive_error = 0`).
pub fn strided(scene: &Scene, stride: f64) -> Scene {
    let mut s = scene.clone();
    let r = &mut s.render;
    r.adaptive_error = 0.0;
    if stride > 1.0 {
        let reference_step = r.absorption_reference_step();
        r.opacity_correction = Some(OpacityCorrection { reference_step });
        r.step *= stride;
        r.max_steps = (f64::from(r.max_steps) / stride).ceil() as u32;
    }
    s
}

/// Whether the probe `strided` is close enough to the lattice probe `lattice` for `e`, both
/// taken as the 8-bit image a frame gives.
pub fn accepts(strided: &Frame, lattice: &Frame, e: f64) -> bool {
    let levels = |f: &Frame| Frame::from_rgba8(f.width, f.height, &f.to_rgba8());
    compare(&levels(strided), &levels(lattice), 0.0)
        .is_some_and(|d| d.rmse <= RMSE_SHARE * e && d.p99 <= P99_SHARE * e)
}

/// The stride for `scene` (1 for the lattice), judged on probes that `render` draws.
///
/// # Errors
/// What `render` returns.
pub fn choose(scene: &Scene, mut render: impl FnMut(&Scene) -> Result<Frame>) -> Result<f64> {
    if !applies(scene) {
        return Ok(1.0);
    }
    let mut probe = strided(scene, 1.0);
    let (w, h) = probe_size(scene.camera.width, scene.camera.height);
    probe.camera.width = w;
    probe.camera.height = h;
    let lattice = render(&probe)?;
    // The longest accepted stride lies in STRIDES[lo..hi], or is 1.
    let (mut best, mut lo, mut hi) = (1.0, 0, STRIDES.len());
    while lo < hi {
        let mid = (lo + hi) / 2;
        let frame = render(&strided(&probe, STRIDES[mid]))?;
        if accepts(&frame, &lattice, scene.render.adaptive_error) {
            best = STRIDES[mid];
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    Ok(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene() -> Scene {
        Scene::from_json(
            r#"{"volume": {"synthetic": {"kind": "sphere", "n": 8}},
                "render": {"step": 0.01, "max_steps": 1001, "adaptive_error": 0.004}}"#,
            ".".into(),
        )
        .unwrap()
    }

    #[test]
    fn a_stride_corrects_opacity_against_the_scene_own_reference_step() {
        let s = strided(&scene(), 2.0);
        assert_eq!(s.render.step, 0.02);
        // Without correction the TF's opacity is per lattice step: that step is the reference.
        assert_eq!(s.render.absorption_reference_step(), 0.01);
        assert_eq!(s.render.max_steps, 501);
        assert_eq!(s.render.adaptive_error, 0.0);
        let mut corrected = scene();
        corrected.render.opacity_correction = Some(OpacityCorrection {
            reference_step: 0.05,
        });
        let s = strided(&corrected, 1.5);
        assert!((s.render.step - 0.015).abs() < 1e-15);
        assert_eq!(s.render.absorption_reference_step(), 0.05);
        let lattice = strided(&scene(), 1.0);
        assert_eq!(lattice.render.step, 0.01);
        assert_eq!(lattice.render.opacity_correction, None);
    }

    #[test]
    fn the_probe_is_a_quarter_of_a_512_frame_and_the_whole_of_a_small_one() {
        assert_eq!(probe_size(512, 512), (128, 128));
        assert_eq!(probe_size(1920, 1080), (240, 135));
        assert_eq!(probe_size(72, 40), (72, 40));
        assert_eq!(probe_size(255, 300), (255, 300));
    }

    #[test]
    fn the_longest_stride_within_the_shares_is_taken_else_the_lattice() {
        let grey = 102.0 / 255.0;
        let flat = Frame::filled(16, 16, [grey, grey, grey, 1.0]);
        // One level everywhere: RMSE 1/255 > 0.75 E at E = 1/255.
        let off = |level: f32, pixels: usize| {
            let mut f = flat.clone();
            for p in &mut f.pixels[..pixels] {
                for v in &mut p[..3] {
                    *v += level / 255.0;
                }
            }
            f
        };
        let e = 1.0 / 255.0;
        assert!(accepts(&flat, &flat, e));
        assert!(!accepts(&off(1.0, 256), &flat, e));
        // Two levels on 2 pixels of 256: p99 is 0, RMSE 0.18/255.
        assert!(accepts(&off(2.0, 2), &flat, e));
        // Three levels on 3% of them: p99 3/255 > 2.5 E.
        assert!(!accepts(&off(3.0, 8), &flat, e));
        // Strides up to `limit` keep the image, longer ones move it by a level.
        let search = |limit: f64| {
            let mut tried = Vec::new();
            let k = choose(&scene(), |s| {
                let stride = (s.render.step / 0.01 * 100.0).round() / 100.0;
                tried.push(stride);
                Ok(if stride > limit {
                    off(1.0, 256)
                } else {
                    flat.clone()
                })
            })
            .unwrap();
            (k, tried)
        };
        assert_eq!(search(1.25), (1.25, vec![1.0, 2.0, 1.5, 1.25]));
        assert_eq!(search(1.75), (1.75, vec![1.0, 2.0, 1.5, 1.75]));
        assert_eq!(search(2.0), (2.0, vec![1.0, 2.0, 3.0, 2.5]));
        assert_eq!(search(3.0), (3.0, vec![1.0, 2.0, 3.0]));
        let never = choose(&scene(), |s| {
            Ok(if s.render.step > 0.01 {
                off(1.0, 256)
            } else {
                flat.clone()
            })
        })
        .unwrap();
        assert_eq!(never, 1.0);
        let mut lattice = scene();
        lattice.render.adaptive_error = 0.0;
        assert_eq!(choose(&lattice, |_| unreachable!()).unwrap(), 1.0);
    }
}
