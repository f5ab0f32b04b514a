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
//! and so on for at most [`MAX_MOVES`] moves; once a step met the targets and a longer one
//! failed, a prediction outside that bracket is replaced by its geometric middle, and the
//! search ends when the bracket is within [`BRACKET`]. The longest step whose estimate met the targets
//! is taken; where none did, the shortest estimated. DVR's steps keep the scene's opacity
//! correction (SPEC §3c asks for it), so every step converges to the same integral.
//!
//! The GPU and the f64 reference decide alike ([`choose`], each on its own probes, which
//! `scene::steps` makes). No scenes here: a probe is a step and the frame drawn at it.

use crate::error::Result;
use crate::frame::{Frame, compare};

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
pub const MAX_MOVES: usize = 4;
/// The search stops once the longest step met and the shortest failed are this close.
pub const BRACKET: f64 = 1.2;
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

/// The probe's size for a frame of `width x height`.
pub fn probe_size(width: u32, height: u32) -> (u32, u32) {
    let f = (width.min(height) / PROBE_SIDE).max(1);
    (width.div_ceil(f), height.div_ceil(f))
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

/// Probe frames by step, drawn by `render` and kept.
struct Probes<'a, F> {
    render: &'a mut F,
    frames: Vec<(f64, Frame)>,
}

impl<F: FnMut(f64) -> Result<Frame>> Probes<'_, F> {
    fn at(&mut self, step: f64) -> Result<Frame> {
        if let Some((_, f)) = self.frames.iter().find(|(s, _)| *s == step) {
            return Ok(f.clone());
        }
        let frame = (self.render)(step)?;
        self.frames.push((step, frame.clone()));
        Ok(frame)
    }
}

/// The estimated error of the image at `step`, on probes `render(step)` draws.
///
/// # Errors
/// What `render` returns.
pub fn estimate_at(step: f64, mut render: impl FnMut(f64) -> Result<Frame>) -> Result<Estimate> {
    let mut probes = Probes {
        render: &mut render,
        frames: Vec::new(),
    };
    let (a, b, c) = (
        probes.at(step)?,
        probes.at(step / 2.0)?,
        probes.at(step / 4.0)?,
    );
    Ok(estimate(&a, &b, Some(&c), MIN_ORDER))
}

/// The step for a bound `e` (output units) from the start step `h0` (see the module), on
/// probes `render(step)` draws.
///
/// # Errors
/// What `render` returns.
pub fn choose(e: f64, h0: f64, mut render: impl FnMut(f64) -> Result<Frame>) -> Result<Choice> {
    let mut probes = Probes {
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
        // The longest step met and the shortest failed above it bracket the answer: a
        // prediction outside the bracket is replaced by the bracket's geometric middle.
        let lo = tried
            .iter()
            .filter(|(_, t)| t.meets(e))
            .map(|(s, _)| *s)
            .fold(0.0, f64::max);
        let hi = tried
            .iter()
            .filter(|(s, t)| *s > lo && !t.meets(e))
            .map(|(s, _)| *s)
            .fold(f64::INFINITY, f64::min);
        if hi <= lo * BRACKET {
            break;
        }
        let next = if next > lo && next < hi {
            next
        } else if lo > 0.0 && hi.is_finite() {
            (lo * hi).sqrt()
        } else {
            next
        };
        // Nothing to gain: a step no longer than one already met, or the one just estimated.
        if next <= lo || (next - h).abs() <= 1e-3 * h {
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
    Ok(Choice {
        step,
        estimate,
        met: ok,
        probes: probes.frames.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A flat 16x16 frame off the "integral" 0.5 by `c h^p`.
    fn model(c: f64, p: f64) -> impl FnMut(f64) -> Result<Frame> {
        move |step: f64| {
            let v = (0.5 + c * step.powf(p)) as f32;
            Ok(Frame::filled(16, 16, [v, v, v, 1.0]))
        }
    }

    #[test]
    fn richardson_recovers_the_error_and_the_order() {
        for p in [1.0, 2.0] {
            let est = estimate_at(0.01, model(3.0, p)).unwrap();
            let truth = 3.0 * 0.01f64.powf(p);
            assert!((est.order - p).abs() < 1e-2, "order {}", est.order);
            assert!(
                (est.rmse / truth - 1.0).abs() < 1e-2,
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
        let choice = choose(e, 0.01, model(2.0, 1.0)).unwrap();
        let limit = RMSE_SHARE * e / 2.0;
        assert!(choice.met, "{choice:?}");
        assert!(choice.step <= limit * (1.0 + 1e-9), "{choice:?}");
        assert!(choice.step >= 0.5 * limit, "{choice:?}");
        // Second order, error 50 h^2: the limit is sqrt(0.7 E / 50) ~ 7.5e-3.
        let choice = choose(e, 0.01, model(50.0, 2.0)).unwrap();
        let limit = (RMSE_SHARE * e / 50.0).sqrt();
        assert!(choice.met && choice.step <= limit * (1.0 + 1e-9) && choice.step >= 0.5 * limit);
        // A scene already far inside grows its step.
        let choice = choose(e, 0.01, model(1e-3, 2.0)).unwrap();
        assert!(choice.met && choice.step > 0.01, "{choice:?}");
    }
}
