//! Steps chosen against the integral (SPEC §3c, `render.integral_error`), and the error
//! estimate `vkvol render --estimate-error` prints.
//!
//! # The estimate
//!
//! Richardson extrapolation on probes: a probe of the frame (the same camera at
//! [`probe_size`], the frame itself where it is small) rendered at steps `h`, `h/2` and `h/4`.
//! Where the error of the step-`h` image behaves as `c h^p`, the difference `I_h - I_{h/2}` is
//! `c h^p (1 - 2^-p)`, so the error of `I_h` is that difference times `2^p / (2^p - 1)`; the
//! order `p` is fitted from the ratio of the two differences' RMSEs (`2^p`), clamped to
//! [`MIN_ORDER`]-[`MAX_ORDER`] (a clamp at 1 makes the factor 2, the most cautious). The
//! factor applied to the difference image's RMSE and 99th percentile (largest RGB difference
//! per pixel, as [`crate::frame::compare`]) estimates the image's own.
//!
//! # The choice
//!
//! One step for the frame, uniform along every ray (per-region steps are not done here). From
//! `render.step`, the estimate at the step gives the step predicted to meet the targets
//! (`E` times [`RMSE_SHARE`], `4 E` times [`P99_SHARE`]) at the fitted order,
//! `h' = h (target / estimate)^(1/p)` bounded to [`MAX_SHRINK`] and [`MAX_GROWTH`] per move;
//! it is estimated in turn (two more probes, `h'` and `h'/2`, at the order already fitted),
//! and so on for at most [`MAX_MOVES`] moves. The longest step whose estimate met the targets
//! is taken; where none did, the shortest estimated. DVR's steps keep the scene's opacity
//! correction (SPEC §3c asks for it), so every step converges to the same integral.
//!
//! The GPU and the f64 reference decide alike ([`choose`], each on its own probes).

use crate::error::Result;
use crate::frame::{Frame, compare};
use crate::scene::{Mode, Scene};

/// The probe's shorter side at least (as `render::stride`'s probes): a frame is probed at
/// `1 / f` of its size per axis, `f = floor(shorter side / PROBE_SIDE)`.
pub const PROBE_SIDE: u32 = 128;

/// The fitted order's bounds.
pub const MIN_ORDER: f64 = 1.0;
/// See [`MIN_ORDER`].
pub const MAX_ORDER: f64 = 3.0;

/// A step is taken where its estimated RMSE is at most this share of `E` ...
pub const RMSE_SHARE: f64 = 0.7;
/// ... and its estimated 99th percentile at most this share of `4 E`.
pub const P99_SHARE: f64 = 0.7;

/// Moves of the search after the first estimate.
pub const MAX_MOVES: usize = 3;
/// The most a move lengthens the step.
pub const MAX_GROWTH: f64 = 8.0;
/// The most a move shortens it.
pub const MAX_SHRINK: f64 = 1.0 / 16.0;
/// The shortest step taken, as a share of `render.step` (bounds the probes' and the frame's
/// samples).
pub const MIN_SHARE: f64 = 1.0 / 64.0;

/// An image's estimated error against the integral.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// Estimated RMSE over RGB (output units).
    pub rmse: f64,
    /// Estimated 99th percentile of the largest RGB error per pixel.
    pub p99: f64,
    /// The convergence order it assumed (fitted, clamped).
    pub order: f64,
}

impl Estimate {
    /// Whether it meets `e` with the shares' margins.
    pub fn meets(&self, e: f64) -> bool {
        self.rmse <= RMSE_SHARE * e && self.p99 <= P99_SHARE * 4.0 * e
    }

    /// The figures in 1/255 and how they were obtained, for people.
    pub fn describe(&self, probe: (u32, u32)) -> String {
        format!(
            "RMSE {:.2}/255, p99 {:.2}/255 (Richardson on {}x{} probes at steps h, h/2, h/4; \
             order {:.2})",
            self.rmse * 255.0,
            self.p99 * 255.0,
            probe.0,
            probe.1,
            self.order
        )
    }
}

/// What [`choose`] took.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Choice {
    /// The step (world units).
    pub step: f64,
    /// Its estimated error.
    pub estimate: Estimate,
    /// Whether the estimate met the targets (else the shortest step estimated).
    pub met: bool,
    /// Probes rendered.
    pub probes: usize,
}

/// Whether `scene` asks for steps against the integral.
pub fn applies(scene: &Scene) -> bool {
    scene.render.integral_error > 0.0 && scene.render.mode != Mode::Iso
}

/// The probe's size for a frame of `width x height`.
pub fn probe_size(width: u32, height: u32) -> (u32, u32) {
    let f = (width.min(height) / PROBE_SIDE).max(1);
    (width.div_ceil(f), height.div_ceil(f))
}

/// `scene` at `step` on the lattice: `integral_error` off, as many steps' length of ray as the
/// scene allows (`max_steps` scaled by the step's ratio), the rest as it is.
pub fn stepped(scene: &Scene, step: f64) -> Scene {
    let mut s = scene.clone();
    let r = &mut s.render;
    let length = f64::from(r.max_steps) * r.step;
    r.integral_error = 0.0;
    r.step = step;
    r.max_steps = (length / step).ceil().min(f64::from(u32::MAX)) as u32;
    s
}

/// The Richardson estimate of `coarse`'s error (step `h`) from `half` (`h/2`) and, to fit the
/// order, `quarter` (`h/4`); without it, at `order`.
pub fn estimate(coarse: &Frame, half: &Frame, quarter: Option<&Frame>, order: f64) -> Estimate {
    let d1 = compare(coarse, half, f64::INFINITY).unwrap_or_default();
    let order = match quarter.and_then(|q| compare(half, q, f64::INFINITY)) {
        Some(d2) if d2.rmse > 0.0 && d1.rmse > 0.0 => (d1.rmse / d2.rmse).log2(),
        _ => order,
    };
    let order = if order.is_finite() {
        order.clamp(MIN_ORDER, MAX_ORDER)
    } else {
        MIN_ORDER
    };
    let factor = 2f64.powf(order) / (2f64.powf(order) - 1.0);
    Estimate {
        rmse: factor * d1.rmse,
        p99: factor * d1.p99,
        order,
    }
}

/// Probes of `scene` (shrunk to [`probe_size`]) at steps, drawn by `render` and kept.
struct Probes<'a, F> {
    scene: Scene,
    render: &'a mut F,
    frames: Vec<(f64, Frame)>,
}

impl<F: FnMut(&Scene) -> Result<Frame>> Probes<'_, F> {
    fn at(&mut self, step: f64) -> Result<Frame> {
        if let Some((_, f)) = self.frames.iter().find(|(s, _)| *s == step) {
            return Ok(f.clone());
        }
        let frame = (self.render)(&stepped(&self.scene, step))?;
        self.frames.push((step, frame.clone()));
        Ok(frame)
    }
}

/// The estimated error of `scene` as it is (at its own step), on probes `render` draws.
///
/// # Errors
/// What `render` returns.
pub fn estimate_scene(
    scene: &Scene,
    mut render: impl FnMut(&Scene) -> Result<Frame>,
) -> Result<Estimate> {
    let mut probes = Probes {
        scene: probe_scene(scene),
        render: &mut render,
        frames: Vec::new(),
    };
    let h = scene.render.step;
    let (a, b, c) = (probes.at(h)?, probes.at(h / 2.0)?, probes.at(h / 4.0)?);
    Ok(estimate(&a, &b, Some(&c), MIN_ORDER))
}

fn probe_scene(scene: &Scene) -> Scene {
    let mut probe = scene.clone();
    let (w, h) = probe_size(scene.camera.width, scene.camera.height);
    probe.camera.width = w;
    probe.camera.height = h;
    probe
}

/// The step for `scene` against its `integral_error` (see the module), on probes `render`
/// draws; `None` where the scene asks for none.
///
/// # Errors
/// What `render` returns.
pub fn choose(
    scene: &Scene,
    mut render: impl FnMut(&Scene) -> Result<Frame>,
) -> Result<Option<Choice>> {
    if !applies(scene) {
        return Ok(None);
    }
    let e = scene.render.integral_error;
    let h0 = scene.render.step;
    let mut probes = Probes {
        scene: probe_scene(scene),
        render: &mut render,
        frames: Vec::new(),
    };
    let (a, b, c) = (probes.at(h0)?, probes.at(h0 / 2.0)?, probes.at(h0 / 4.0)?);
    let first = estimate(&a, &b, Some(&c), MIN_ORDER);
    let order = first.order;
    let mut tried = vec![(h0, first)];
    let mut h = h0;
    let mut est = first;
    for _ in 0..MAX_MOVES {
        let ratio =
            (RMSE_SHARE * e / est.rmse.max(1e-12)).min(P99_SHARE * 4.0 * e / est.p99.max(1e-12));
        // Aim a little inside the targets: the estimate is itself uncertain.
        let next = (h * (0.9 * ratio).powf(1.0 / order))
            .clamp(h * MAX_SHRINK, h * MAX_GROWTH)
            .max(h0 * MIN_SHARE);
        let best_met = tried
            .iter()
            .filter(|(_, t)| t.meets(e))
            .map(|(s, _)| *s)
            .fold(0.0, f64::max);
        // Nothing to gain: a step no longer than one already met, or the one just estimated.
        if next <= best_met || (next - h).abs() <= 1e-3 * h {
            break;
        }
        let (a, b) = (probes.at(next)?, probes.at(next / 2.0)?);
        h = next;
        est = estimate(&a, &b, None, order);
        tried.push((h, est));
    }
    let met = tried
        .iter()
        .filter(|(_, t)| t.meets(e))
        .max_by(|x, y| x.0.total_cmp(&y.0));
    let (step, estimate, ok) = match met {
        Some(&(s, t)) => (s, t, true),
        None => {
            let &(s, t) = tried
                .iter()
                .min_by(|x, y| x.0.total_cmp(&y.0))
                .unwrap_or(&(h0, first));
            (s, t, false)
        }
    };
    Ok(Some(Choice {
        step,
        estimate,
        met: ok,
        probes: probes.frames.len(),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(e: f64) -> Scene {
        Scene::from_json(
            &format!(
                r#"{{"volume": {{"synthetic": {{"kind": "sphere", "n": 8}}}},
                    "camera": {{"width": 16, "height": 16}},
                    "render": {{"step": 0.01, "max_steps": 1000, "integral_error": {e},
                                "opacity_correction": {{"reference_step": 0.01}}}}}}"#
            ),
            ".".into(),
        )
        .unwrap()
    }

    /// A flat frame off the "integral" 0.5 by `c h^p`.
    fn model(c: f64, p: f64) -> impl FnMut(&Scene) -> Result<Frame> {
        move |s: &Scene| {
            let v = (0.5 + c * s.render.step.powf(p)) as f32;
            Ok(Frame::filled(
                s.camera.width,
                s.camera.height,
                [v, v, v, 1.0],
            ))
        }
    }

    #[test]
    fn richardson_recovers_the_error_and_the_order() {
        for p in [1.0, 2.0] {
            let mut r = model(3.0, p);
            let s = scene(0.004);
            let est = estimate_scene(&s, &mut r).unwrap();
            let truth = 3.0 * 0.01f64.powf(p);
            assert!((est.order - p).abs() < 1e-2, "order {}", est.order);
            assert!(
                (est.rmse / truth - 1.0).abs() < 1e-3,
                "{} vs {truth}",
                est.rmse
            );
            assert!((est.p99 / truth - 1.0).abs() < 1e-2);
        }
    }

    #[test]
    fn the_choice_meets_the_target_at_about_the_longest_step() {
        // Error 2 h (first order): E = 1/255 with the shares needs h <= 0.7 E / 2 ~ 1.37e-3.
        let e = 1.0 / 255.0;
        let choice = choose(&scene(e), model(2.0, 1.0)).unwrap().unwrap();
        let limit = RMSE_SHARE * e / 2.0;
        assert!(choice.met, "{choice:?}");
        assert!(choice.step <= limit * (1.0 + 1e-9), "{choice:?}");
        assert!(choice.step >= 0.5 * limit, "{choice:?}");
        // Second order, error 50 h^2: the limit is sqrt(0.7 E / 50) ~ 7.5e-3.
        let choice = choose(&scene(e), model(50.0, 2.0)).unwrap().unwrap();
        let limit = (RMSE_SHARE * e / 50.0).sqrt();
        assert!(choice.met && choice.step <= limit * (1.0 + 1e-9) && choice.step >= 0.5 * limit);
        // A scene already far inside grows its step.
        let choice = choose(&scene(e), model(1e-3, 2.0)).unwrap().unwrap();
        assert!(choice.met && choice.step > 0.01, "{choice:?}");
        // None asked: nothing probed.
        assert_eq!(choose(&scene(0.0), |_| unreachable!()).unwrap(), None);
    }

    #[test]
    fn a_stepped_scene_keeps_the_ray_length() {
        let s = stepped(&scene(0.004), 0.0025);
        assert_eq!(s.render.step, 0.0025);
        assert_eq!(s.render.max_steps, 4000);
        assert_eq!(s.render.integral_error, 0.0);
    }
}
