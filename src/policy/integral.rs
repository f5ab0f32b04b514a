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
//! First one step for the frame, uniform along every ray. From `render.step`, the estimate at
//! the step gives the step predicted to meet the targets (`E` times [`RMSE_SHARE`], `4 E`
//! times [`P99_SHARE`]) at the fitted order, `h' = h (target / estimate)^(1/p)` bounded to
//! [`MAX_SHRINK`] and [`MAX_GROWTH`] per move; it is estimated in turn (two more probes, `h'`
//! and `h'/2`, at the order already fitted), and so on for at most [`MAX_MOVES`] moves; once a
//! step met the targets and a longer one failed, a prediction outside that bracket is replaced
//! by its geometric middle, and the search ends when the bracket is within [`BRACKET`]. The
//! longest step whose estimate met the targets is verified (below); where none did, the
//! shortest estimated is taken. DVR's steps keep the scene's opacity correction (SPEC §3c
//! asks for it), so every step converges to the same integral.
//!
//! # The verification
//!
//! The search's shares and its bracket cost samples on every scene (the step met is 0.63x-0.9x
//! the longest uniform step that meets the bound, on the test scenes), while its estimate's
//! error is largest where the order fitted at `render.step` is not the order at the step met
//! (sharp bands: 2.01 fitted, about 1 there, so the factor is 1.33 where 2 was due). So the
//! step met, `h_m`, is not the last word: one more probe at `h_c = h_m` times
//! [`VERIFY_GROWTH`] is estimated directly against the finest uniform probe already drawn
//! (step `h_f`, at most `h_m / 2`): the difference's RMSE and p99 times `1 / (1 - h_f / h_c)`,
//! the factor of first order ([`estimate_against`]). That factor is the most cautious for any
//! order of at least 1 (a higher order makes the finer image's own error a smaller share of
//! the difference), and with `h_f / h_c <= 1 / (2√2)` it depends less on the order than
//! Richardson's on a pair. The step taken is where that estimate, scaled down at first order,
//! reaches [`VERIFY_RMSE_SHARE`] of `E` or [`VERIFY_P99_SHARE`] of `4 E`, between `h_m` and
//! `h_c`: at any order of at least 1 the error there is no more than so scaled. The margins
//! are the estimate's (the 99th percentile of the test scenes' 32² probes moves by up to 1.3x
//! between neighbouring steps), not the step's; and the step moves continuously with the
//! estimate, so the GPU's f32 probes and the reference's f64 ones choose alike.
//!
//! # Per-region steps (DVR)
//!
//! One step spends the whole frame's accuracy on its worst region. Where the scene allows it
//! (DVR), the uniform step `h` is then the start of a per-brick choice: SPEC §3b's per-brick
//! strides (`policy::skipping`'s bricks, `adaptive_stride` in `glsl/common.glsl`) over a
//! lattice at `h`, `h/√2` or `h/2` ([`LATTICES`]), each brick taking on its own the longest stride (1, 2, 4 or 8
//! lattice steps) whose bound per lattice step, at the ray's transmittance, is within a
//! threshold `τ` (`scene::steps`). A brick's bound is the TF's slope times the field's change
//! along the ray, plus the jump where the threshold may cut a sample off (under lighting the
//! spread of its contributions alone), so sharp bands and surfaces keep the lattice and smooth, clear or
//! hidden bricks take up to 8 lattice steps a sample. Those bounds are worst cases; against
//! the integral (SPEC §3c allows estimates) they only rank the bricks, and `τ` is searched:
//! `τ = 2^(j - 8) E`, `j` in `0..=`[`MAX_THRESHOLD_POWER`], by bisection, each candidate drawn
//! as a probe and judged by Richardson as the uniform step is: its RMSE and p99 against the
//! extrapolated image `I_{h/2} + (I_{h/2} - I_h) / (2^p - 1)` of the finest pair of uniform
//! probes (for the uniform step itself that is exactly its Richardson estimate). The candidate
//! meeting the targets with the fewest samples is taken where it takes at most [`COST_SHARE`]
//! of the samples of the uniform step (counted on the same per-brick walk at a threshold of
//! nothing, so both counts skip the same empty bricks); else the uniform step.
//!
//! The GPU and the f64 reference decide alike ([`choose`], each on its own probes, which
//! `scene::steps` makes). No scenes here: a probe is its [`Steps`] and the frame drawn.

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

/// The verification draws the step met times this (see the module).
pub const VERIFY_GROWTH: f64 = std::f64::consts::SQRT_2;
/// The step verified has a direct estimate's RMSE of at most this share of `E` ...
pub const VERIFY_RMSE_SHARE: f64 = 0.85;
/// ... and its 99th percentile at most this share of `4 E`.
pub const VERIFY_P99_SHARE: f64 = 0.75;

/// The per-brick thresholds tried are `2^(j - 8) E` for `j` up to this (`16 E` per step lets
/// nearly every non-empty brick take the longest stride; on the test scenes the samples fall
/// steeply within a factor of 4 of the threshold, so the ladder is in factors of 2).
pub const MAX_THRESHOLD_POWER: i32 = 12;
/// The lattices the per-brick strides are tried over, as shares of the uniform step.
pub const LATTICES: [f64; 3] = [1.0, std::f64::consts::FRAC_1_SQRT_2, 0.5];
/// The per-brick choice is taken where it takes at most this share of the uniform step's
/// samples: its walk visits every brick, which costs beside the samples (`policy::skipping`).
pub const COST_SHARE: f64 = 0.8;
/// The threshold that stands for none: the per-brick walk at the lattice, for counting.
const NO_THRESHOLD: f64 = 1e-12;

/// What a probe draws.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Steps {
    /// The lattice step (world units).
    pub step: f64,
    /// The per-brick threshold per lattice step (output units, see the module); `0`: the
    /// lattice itself, uniform along every ray.
    pub threshold: f64,
}

impl Steps {
    /// The lattice at `step`.
    pub fn uniform(step: f64) -> Steps {
        Steps {
            step,
            threshold: 0.0,
        }
    }
}

/// A probe drawn: the frame and the samples it took.
#[derive(Clone, Debug, PartialEq)]
pub struct Probe {
    /// The frame (RGBA32F).
    pub frame: Frame,
    /// The samples its rays took.
    pub samples: u64,
}

/// An image's estimated error against the integral.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// Estimated RMSE over RGB (output units).
    pub rmse: f64,
    /// Estimated 99th percentile of the largest RGB error per pixel.
    pub p99: f64,
    /// The convergence order it assumed (fitted, clamped).
    pub order: f64,
    /// How it was made.
    pub method: Method,
}

/// How an [`Estimate`] was made (see the module).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// Richardson on a pair of probes at steps `h` and `h/2` ([`estimate`]).
    Richardson,
    /// Directly against the finest probe drawn, at first order ([`estimate_against`]; the
    /// verification's).
    Finest,
    /// Against the Richardson extrapolation of the finest pair of probes (the per-brick
    /// choice's judge).
    Extrapolation,
}

impl Estimate {
    /// Whether it meets `e` with the shares' margins.
    pub fn meets(&self, e: f64) -> bool {
        self.rmse <= RMSE_SHARE * e && self.p99 <= P99_SHARE * 4.0 * e
    }

    /// The figures in 1/255 and how they were obtained, for people.
    pub fn describe(&self, probe: (u32, u32)) -> String {
        let how = match self.method {
            Method::Richardson => "Richardson on {w}x{h} probes at steps h, h/2, h/4",
            Method::Finest => {
                "against the finest of the {w}x{h} probes, scaled at first order, after \
                 Richardson on probes at steps h, h/2, h/4"
            }
            Method::Extrapolation => {
                "against the Richardson extrapolation of the finest pair of the {w}x{h} probes"
            }
        };
        let how = how
            .replace("{w}", &probe.0.to_string())
            .replace("{h}", &probe.1.to_string());
        format!(
            "RMSE {:.2}/255, p99 {:.2}/255 ({how}; order {:.2})",
            self.rmse * 255.0,
            self.p99 * 255.0,
            self.order
        )
    }
}

/// What [`choose`] took.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Choice {
    /// The step (world units): uniform, or the lattice the per-brick strides walk.
    pub step: f64,
    /// The per-brick threshold (`0`: the uniform step; see the module).
    pub threshold: f64,
    /// Samples of the chosen steps' probe, and of the uniform step's on the same walk (both
    /// `0` where no per-brick choice was tried).
    pub samples: (u64, u64),
    /// Its estimated error.
    pub estimate: Estimate,
    /// Whether the estimate met the targets (else the shortest step estimated).
    pub met: bool,
    /// Probes rendered.
    pub probes: usize,
}

impl Choice {
    /// What was chosen for a bound `integral_error` from `render.step`, as `vkvol render`
    /// prints it and the viewer's overlay shows it.
    pub fn describe(&self, integral_error: f64, render_step: f64) -> String {
        let steps = if self.threshold > 0.0 {
            format!(
                "per-brick strides of 1-8 lattice steps over step {:.6} ({:.3}x render.step), \
                 threshold {:.2e} per step ({:.0}% of the uniform step's samples on the probe)",
                self.step,
                self.step / render_step,
                self.threshold,
                100.0 * self.samples.0 as f64 / self.samples.1.max(1) as f64
            )
        } else {
            format!(
                "step {:.6} ({:.3}x render.step)",
                self.step,
                self.step / render_step
            )
        };
        format!(
            "integral_error {:.2}/255: {steps}, {} probes{}",
            integral_error * 255.0,
            self.probes,
            if self.met {
                ""
            } else {
                "; no step estimated met the bound, the shortest tried is taken"
            }
        )
    }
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
        method: Method::Richardson,
    }
}

/// The direct estimate of `coarse`'s error (step `h`) against `fine` (step `h_f < h`), at
/// first order (the most cautious: see the module): `|I_h - I_f| / (1 - h_f / h)`.
pub fn estimate_against(coarse: &Frame, fine: &Frame, ratio: f64) -> Estimate {
    let d = compare(coarse, fine, f64::INFINITY).unwrap_or_default();
    let factor = 1.0 / (1.0 - ratio.powf(MIN_ORDER));
    Estimate {
        rmse: factor * d.rmse,
        p99: factor * d.p99,
        order: MIN_ORDER,
        method: Method::Finest,
    }
}

/// The Richardson extrapolation of the images at steps `h` (`coarse`) and `h/2` (`half`) at
/// `order`: `half + (half - coarse) / (2^p - 1)`, an estimate of the integral itself.
pub fn extrapolate(coarse: &Frame, half: &Frame, order: f64) -> Frame {
    let k = 1.0 / (2f64.powf(order) - 1.0);
    let mut out = half.clone();
    for (o, c) in out.pixels.iter_mut().zip(&coarse.pixels) {
        for i in 0..4 {
            o[i] = (f64::from(o[i]) + (f64::from(o[i]) - f64::from(c[i])) * k) as f32;
        }
    }
    out
}

/// Probes by their steps, drawn by `render` and kept.
struct Probes<'a, F> {
    render: &'a mut F,
    drawn: Vec<(Steps, Probe)>,
}

impl<F: FnMut(Steps) -> Result<Probe>> Probes<'_, F> {
    fn draw(&mut self, steps: Steps) -> Result<Probe> {
        if let Some((_, p)) = self.drawn.iter().find(|(s, _)| *s == steps) {
            return Ok(p.clone());
        }
        let probe = (self.render)(steps)?;
        self.drawn.push((steps, probe.clone()));
        Ok(probe)
    }

    /// The frame of the lattice at `step`.
    fn at(&mut self, step: f64) -> Result<Frame> {
        Ok(self.draw(Steps::uniform(step))?.frame)
    }
}

/// The estimated error of the image at `step`, on probes `render(step)` draws.
///
/// # Errors
/// What `render` returns.
pub fn estimate_at(step: f64, mut render: impl FnMut(Steps) -> Result<Probe>) -> Result<Estimate> {
    let mut probes = Probes {
        render: &mut render,
        drawn: Vec::new(),
    };
    let (a, b, c) = (
        probes.at(step)?,
        probes.at(step / 2.0)?,
        probes.at(step / 4.0)?,
    );
    Ok(estimate(&a, &b, Some(&c), MIN_ORDER))
}

/// The steps for a bound `e` (output units) from the start step `h0` (see the module), on
/// probes `render(steps)` draws; per-brick strides are tried where `bricks` (DVR).
///
/// # Errors
/// What `render` returns.
pub fn choose(
    e: f64,
    h0: f64,
    bricks: bool,
    mut render: impl FnMut(Steps) -> Result<Probe>,
) -> Result<Choice> {
    let mut probes = Probes {
        render: &mut render,
        drawn: Vec::new(),
    };
    let uniform = choose_uniform(e, h0, &mut probes)?;
    if !bricks || !uniform.met {
        return Ok(Choice {
            probes: probes.drawn.len(),
            ..uniform
        });
    }
    let regions = choose_regions(e, &uniform, &mut probes)?;
    Ok(Choice {
        probes: probes.drawn.len(),
        ..regions.unwrap_or(uniform)
    })
}

/// The per-brick choice over the uniform step `uniform` (see the module), `None` where none
/// meets the targets at [`COST_SHARE`] of its samples.
fn choose_regions<F: FnMut(Steps) -> Result<Probe>>(
    e: f64,
    uniform: &Choice,
    probes: &mut Probes<'_, F>,
) -> Result<Option<Choice>> {
    // The integral's estimate: the finest pair of uniform probes, extrapolated.
    let finest = probes
        .drawn
        .iter()
        .filter(|(s, _)| s.threshold == 0.0)
        .map(|(s, _)| s.step)
        .filter(|&h| {
            probes
                .drawn
                .iter()
                .any(|(s, _)| s.threshold == 0.0 && s.step == h / 2.0)
        })
        .fold(f64::INFINITY, f64::min);
    if !finest.is_finite() {
        return Ok(None);
    }
    let order = uniform.estimate.order;
    let truth = extrapolate(&probes.at(finest)?, &probes.at(finest / 2.0)?, order);
    let judge = |p: &Probe| {
        let d = compare(&p.frame, &truth, f64::INFINITY).unwrap_or_default();
        Estimate {
            rmse: d.rmse,
            p99: d.p99,
            order,
            method: Method::Extrapolation,
        }
    };
    let h = uniform.step;
    let base = probes
        .draw(Steps {
            step: h,
            threshold: NO_THRESHOLD,
        })?
        .samples;
    let mut best: Option<Choice> = None;
    for lattice in LATTICES.map(|share| h * share) {
        // The largest threshold power that meets the targets lies in [lo, hi), or there is none.
        let (mut lo, mut hi) = (0, MAX_THRESHOLD_POWER + 1);
        let mut met: Option<(Steps, Estimate, u64)> = None;
        while lo < hi {
            let mid = (lo + hi) / 2;
            let steps = Steps {
                step: lattice,
                threshold: 2f64.powi(mid - 8) * e,
            };
            let probe = probes.draw(steps)?;
            let est = judge(&probe);
            if est.meets(e) {
                met = Some((steps, est, probe.samples));
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        if let Some((steps, estimate, samples)) = met
            && best.is_none_or(|b| samples < b.samples.0)
        {
            best = Some(Choice {
                step: steps.step,
                threshold: steps.threshold,
                samples: (samples, base),
                estimate,
                met: true,
                probes: 0,
            });
        }
    }
    Ok(best.filter(|b| b.samples.0 as f64 <= COST_SHARE * base as f64))
}

/// The uniform step (see the module) on `probes`.
fn choose_uniform<F: FnMut(Steps) -> Result<Probe>>(
    e: f64,
    h0: f64,
    probes: &mut Probes<'_, F>,
) -> Result<Choice> {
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
        Some(&(s, t)) => {
            let (s, t) = verify(e, s, t, probes)?;
            (s, t, true)
        }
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
        threshold: 0.0,
        samples: (0, 0),
        estimate,
        met: ok,
        probes: probes.drawn.len(),
    })
}

/// The verification (see the module): from the step met, `met` (whose estimate `est` met
/// the targets), the step the direct estimate at `met` times [`VERIFY_GROWTH`] puts within the
/// verification's shares at first order, between the two.
fn verify<F: FnMut(Steps) -> Result<Probe>>(
    e: f64,
    met: f64,
    est: Estimate,
    probes: &mut Probes<'_, F>,
) -> Result<(f64, Estimate)> {
    let finest = probes
        .drawn
        .iter()
        .filter(|(s, _)| s.threshold == 0.0)
        .map(|(s, _)| s.step)
        .fold(f64::INFINITY, f64::min);
    let fine = probes.at(finest)?;
    let longest = met * VERIFY_GROWTH;
    let t = estimate_against(&probes.at(longest)?, &fine, finest / longest);
    let ratio = (VERIFY_RMSE_SHARE * e / t.rmse.max(1e-12))
        .min(VERIFY_P99_SHARE * 4.0 * e / t.p99.max(1e-12));
    // A step in between is not drawn: at any order of at least 1 its error is at most the
    // longest's scaled by the steps' ratio, and the step varies continuously with the
    // estimate, so two renderers whose estimates differ by a little choose alike.
    let h = (longest * ratio).min(longest);
    if h <= met {
        return Ok((met, est));
    }
    let scale = h / longest;
    Ok((
        h,
        Estimate {
            rmse: t.rmse * scale,
            p99: t.p99 * scale,
            ..t
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A flat 16x16 frame off the "integral" 0.5 by `c h^p`.
    fn model(c: f64, p: f64) -> impl FnMut(Steps) -> Result<Probe> {
        move |s: Steps| {
            let v = (0.5 + c * s.step.powf(p)) as f32;
            Ok(Probe {
                frame: Frame::filled(16, 16, [v, v, v, 1.0]),
                samples: (1.0 / s.step) as u64,
            })
        }
    }

    /// As [`model`], the per-brick strides adding `k t` to the error at threshold `t` and
    /// taking `1 / (1 + t / e)` of the lattice's samples; the steps drawn are logged.
    fn regions(
        c: f64,
        p: f64,
        k: f64,
        log: &mut Vec<Steps>,
    ) -> impl FnMut(Steps) -> Result<Probe> + '_ {
        let e = 1.0 / 255.0;
        move |s: Steps| {
            log.push(s);
            let v = (0.5 + c * s.step.powf(p) + k * s.threshold) as f32;
            let saved = if s.threshold > 0.0 {
                1.0 + s.threshold / e
            } else {
                1.0
            };
            Ok(Probe {
                frame: Frame::filled(16, 16, [v, v, v, 1.0]),
                samples: (1e6 / s.step / saved) as u64,
            })
        }
    }

    #[test]
    fn per_brick_strides_are_taken_at_the_largest_threshold_that_meets_the_targets() {
        let e = 1.0 / 255.0;
        // Second order, error 50 h^2; strides add 0.1 of error per unit of threshold:
        // thresholds 2^(j - 8) E add 2^(j - 8) 3.9e-4 (j = 12: 6.3e-3, over the target).
        let mut log = Vec::new();
        let choice = choose(e, 0.01, true, regions(50.0, 2.0, 0.1, &mut log)).unwrap();
        let uniform = choose(e, 0.01, false, model(50.0, 2.0)).unwrap();
        assert!(choice.met && choice.threshold > 0.0, "{choice:?}");
        assert!(
            choice.estimate.rmse <= RMSE_SHARE * e,
            "{:?}",
            choice.estimate
        );
        // The uniform step's error is 50 h^2 <= 0.7 E; what is left for the strides is
        // 0.7 E - 50 h^2, and the next threshold up (2x) must not have fitted.
        let left = RMSE_SHARE * e - 50.0 * choice.step.powi(2);
        assert!(0.1 * choice.threshold <= left + 1e-9, "{choice:?}");
        assert!(0.1 * 2.0 * choice.threshold > left);
        assert!(choice.samples.0 as f64 <= COST_SHARE * choice.samples.1 as f64);
        assert!(
            LATTICES
                .iter()
                .any(|&share| choice.step == uniform.step * share)
        );
        // The uniform search's probes are all drawn before the first per-brick one.
        let first = log.iter().position(|s| s.threshold > 0.0).unwrap();
        assert!(log[first..].iter().all(|s| s.threshold > 0.0));
        // Strides that err by a lot at any threshold leave the uniform step.
        let choice = choose(e, 0.01, true, regions(50.0, 2.0, 1e4, &mut Vec::new())).unwrap();
        assert_eq!((choice.threshold, choice.step), (0.0, uniform.step));
        // Without bricks (MIP), no per-brick probe is drawn.
        let mut log = Vec::new();
        let choice = choose(e, 0.01, false, regions(50.0, 2.0, 0.1, &mut log)).unwrap();
        assert_eq!(choice.threshold, 0.0);
        assert!(log.iter().all(|s| s.threshold == 0.0));
    }

    #[test]
    fn the_extrapolation_removes_the_leading_error_term() {
        let at = |h: f64| {
            let v = (0.5 + 3.0 * h * h) as f32;
            Frame::filled(2, 2, [v, v, v, 1.0])
        };
        let r = extrapolate(&at(0.02), &at(0.01), 2.0);
        assert!((f64::from(r.pixels[0][0]) - 0.5).abs() < 1e-6);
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
        // Error 2 h (first order): E = 1/255 with the verification's share needs
        // h <= 0.85 E / 2 ~ 1.67e-3, and the direct estimate is exact at first order, so the
        // step verified is longer than the search's own limit 0.7 E / 2 ~ 1.37e-3.
        let e = 1.0 / 255.0;
        let choice = choose(e, 0.01, false, model(2.0, 1.0)).unwrap();
        let limit = VERIFY_RMSE_SHARE * e / 2.0;
        assert!(choice.met, "{choice:?}");
        assert!(choice.step <= limit * (1.0 + 1e-9), "{choice:?}");
        assert!(choice.step > RMSE_SHARE * e / 2.0, "{choice:?}");
        assert!((choice.estimate.rmse / (2.0 * choice.step) - 1.0).abs() < 1e-3);
        // Second order, error 50 h^2: the first-order factor overestimates
        // (`50 h (h + h_f)`), so the step stays within sqrt(0.85 E / 50) ~ 8.2e-3.
        let choice = choose(e, 0.01, false, model(50.0, 2.0)).unwrap();
        let limit = (VERIFY_RMSE_SHARE * e / 50.0).sqrt();
        assert!(choice.met && choice.step <= limit * (1.0 + 1e-9) && choice.step >= 0.5 * limit);
        // A scene already far inside grows its step.
        let choice = choose(e, 0.01, false, model(1e-3, 2.0)).unwrap();
        assert!(choice.met && choice.step > 0.01, "{choice:?}");
    }
}
