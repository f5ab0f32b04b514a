//! The DVR ground truth: the ray integral that the opacity-corrected and pre-integrated methods
//! converge to, by adaptive quadrature with its own error estimate.
//!
//! # The integral
//!
//! The absorption model of [`crate::transfer::preint`]: a TF opacity `α(d)` is meant per
//! `Δref`, so the extinction is `τ(d) = -ln(1 - α(d)) / Δref` and the emission `τ(d) c(d)`
//! (`c` the TF colour; `(d, d, d)` and `α = d` for gray classification; nothing where
//! `d <= threshold`). Along the ray, with optical depth `D(t) = ∫ τ(d(s)) ds` from the entry,
//!
//! ```text
//! C = ∫ τ(d(t)) c(d(t)) exp(-D(t)) dt        A = 1 - exp(-D(t_exit))
//! ```
//!
//! over the visible part of `[t_enter, t_exit]`, `d(t)` the field of SPEC §2 (trilinear; or the
//! analytic field, see [`super::Field`]). As the step goes to 0 the corrected Riemann sum
//! (`α' = 1 - (1 - α)^(Δ/Δref) = 1 - exp(-τ Δ)` per sample) and pre-integration both converge
//! to it. Early termination stops where `A` reaches the threshold.
//!
//! # The quadrature
//!
//! The ray is cut into pieces wherever the integrand may have a kink the quadrature must not
//! straddle: the voxel-centre planes (between them the trilinear field is a cubic in `t`,
//! across them only continuous) and the clip plane (a piece is hidden or not as a whole).
//! Each piece is cut into sub-steps of at most `initial_step`, and each sub-step is integrated
//! by classical Runge-Kutta (4th order) on `(D, C)` in one step and in two half steps; where
//! the two disagree by more than `tolerance` per unit length it is halved and the halves are
//! treated the same way (local refinement: only the sub-steps at a TF kink or a steep peak go
//! deep). The two-half-step results are composited into [`Exact::frame`], the one-step results
//! of the same leaves into [`Exact::coarse`]. Their difference bounds the finer image's error
//! (by a factor of about 16 for smooth pieces, 4 or 8 where a TF kink lies inside a sub-step):
//! [`Exact::error_rmse`] is the truth's error estimate a study states and does not fit below.

use rayon::prelude::*;

use super::{Ray, Reference};
use crate::frame::{self, Frame};
use crate::scene::{Classification, Scene};
use crate::transfer::Lut;
use crate::volume::Volume;

/// The largest TF opacity the model takes: `α = 1` is an infinite extinction.
const MAX_ALPHA: f64 = 1.0 - 1e-12;
/// The shortest sub-step the refinement takes (world units).
const MIN_SUBSTEP: f64 = 1e-6;

/// The extinction and emission of the absorption model.
pub(super) struct Medium<'a> {
    lut: &'a Lut,
    gray: bool,
    threshold: f64,
    /// `1 / Δref`.
    per_reference: f64,
}

impl<'a> Medium<'a> {
    pub(super) fn new(reference: &'a Reference<'a>) -> Self {
        let r = &reference.scene.render;
        Medium {
            lut: &reference.lut,
            gray: r.classification == Classification::Gray,
            threshold: r.threshold,
            per_reference: 1.0 / r.absorption_reference_step(),
        }
    }

    /// `(τ(d), τ(d) c(d))`.
    fn at(&self, d: f64) -> (f64, [f64; 3]) {
        if d <= self.threshold {
            return (0.0, [0.0; 3]);
        }
        let c = if self.gray {
            [d; 4]
        } else {
            self.lut.sample(d)
        };
        let tau = -(-c[3].clamp(0.0, MAX_ALPHA)).ln_1p() * self.per_reference;
        (tau, [tau * c[0], tau * c[1], tau * c[2]])
    }
}

/// One stretch of ray, composited on its own: premultiplied colour and optical depth.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Piece {
    pub color: [f64; 3],
    pub depth: f64,
    /// Whether the optical depth limit was reached inside (early termination).
    pub ended: bool,
}

impl Piece {
    fn differs(&self, other: &Piece) -> f64 {
        let c = (0..3).fold(0.0f64, |m, i| m.max((self.color[i] - other.color[i]).abs()));
        c.max(((-self.depth).exp() - (-other.depth).exp()).abs())
    }
}

/// Front-to-back accumulation of pieces.
#[derive(Clone, Copy, Debug)]
pub(super) struct Accum {
    pub color: [f64; 3],
    /// Optical depth so far.
    pub depth: f64,
    pub ended: bool,
}

impl Accum {
    pub(super) fn new() -> Self {
        Accum {
            color: [0.0; 3],
            depth: 0.0,
            ended: false,
        }
    }

    pub(super) fn add(&mut self, p: &Piece) {
        let transmit = (-self.depth).exp();
        for (c, v) in self.color.iter_mut().zip(p.color) {
            *c += transmit * v;
        }
        self.depth += p.depth;
        self.ended |= p.ended;
    }

    pub(super) fn alpha(&self) -> f64 {
        -(-self.depth).exp_m1()
    }
}

/// Two consecutive pieces as one.
fn compose(front: &Piece, back: &Piece) -> Piece {
    let transmit = (-front.depth).exp();
    Piece {
        color: std::array::from_fn(|i| front.color[i] + transmit * back.color[i]),
        depth: front.depth + back.depth,
        ended: front.ended || back.ended,
    }
}

/// Integrates one piece of length `len` whose density at fraction `w` in [0, 1] is
/// `density(w)`, by `n` RK4 sub-steps on `D' = τ`, `C' = τ c exp(-D)`; stops where the optical
/// depth reaches `depth_limit` (the rest of the step taken by linear interpolation).
pub(super) fn integrate(
    medium: &Medium<'_>,
    density: &dyn Fn(f64) -> f64,
    len: f64,
    n: usize,
    depth_limit: f64,
) -> Piece {
    let h = len / n as f64;
    let mut piece = Piece::default();
    let mut front = medium.at(density(0.0));
    for i in 0..n {
        let mid = medium.at(density((i as f64 + 0.5) / n as f64));
        let back = medium.at(density((i + 1) as f64 / n as f64));
        let d0 = piece.depth;
        // D's right side depends on t only: its RK4 stages are Simpson's rule.
        let d_half1 = d0 + 0.5 * h * front.0;
        let d_half2 = d0 + 0.5 * h * mid.0;
        let d_full = d0 + h * mid.0;
        let d1 = d0 + h / 6.0 * (front.0 + 4.0 * mid.0 + back.0);
        let (e0, e1, e2, e3) = (
            (-d0).exp(),
            (-d_half1).exp(),
            (-d_half2).exp(),
            (-d_full).exp(),
        );
        let mut step = [0.0; 3];
        for (k, s) in step.iter_mut().enumerate() {
            *s = h / 6.0 * (e0 * front.1[k] + 2.0 * (e1 + e2) * mid.1[k] + e3 * back.1[k]);
        }
        let frac = if d1 >= depth_limit && d1 > d0 {
            ((depth_limit - d0) / (d1 - d0)).clamp(0.0, 1.0)
        } else {
            1.0
        };
        for (c, s) in piece.color.iter_mut().zip(step) {
            *c += frac * s;
        }
        piece.depth = d0 + frac * (d1 - d0);
        if frac < 1.0 || d1 >= depth_limit {
            piece.ended = true;
            return piece;
        }
        front = back;
    }
    piece
}

/// Quadrature settings of the ground truth.
#[derive(Clone, Copy, Debug)]
pub struct ExactDesc {
    /// The first sub-step tried (world units); pieces are refined from there.
    pub initial_step: f64,
    /// Agreement asked of two successive refinements, per unit of ray length.
    pub tolerance: f64,
}

impl Default for ExactDesc {
    fn default() -> Self {
        ExactDesc {
            initial_step: 0.002,
            tolerance: 1e-7,
        }
    }
}

/// The ground-truth image of a DVR scene and its error estimate.
pub struct Exact {
    /// The image from the finer quadrature of every piece.
    pub frame: Frame,
    /// The same from the coarser one (one refinement less).
    pub coarse: Frame,
}

impl Exact {
    /// RMSE (over RGB) between the two quadratures: a bound of [`Exact::frame`]'s own error.
    pub fn error_rmse(&self) -> f64 {
        // The frames are the same size; a non-finite channel makes the estimate infinite.
        frame::compare(&self.coarse, &self.frame, f64::INFINITY).map_or(f64::INFINITY, |d| d.rmse)
    }
}

impl Reference<'_> {
    /// Both quadratures of one ray: `(fine, coarse)` output pixels.
    fn exact_ray(&self, ray: &Ray, desc: &ExactDesc) -> ([f64; 4], [f64; 4]) {
        let r = &self.scene.render;
        let medium = Medium::new(self);
        let depth_limit = if r.early_termination >= 1.0 {
            f64::INFINITY
        } else {
            -(-r.early_termination).ln_1p()
        };
        let cuts = self.cuts(ray);
        let (mut fine, mut coarse) = (Accum::new(), Accum::new());
        for w in cuts.windows(2) {
            let (ta, tb) = (w[0], w[1]);
            let len = tb - ta;
            if len <= 0.0 || self.clipped(ray.eye_unit + 0.5 * (ta + tb) * ray.dir_unit) {
                continue;
            }
            let density = |s: f64| {
                self.field
                    .density(ray.eye_unit + (ta + s * len) * ray.dir_unit)
            };
            let n = (len / desc.initial_step).ceil().max(1.0) as usize;
            for i in 0..n {
                let (wa, wb) = (i as f64 / n as f64, (i + 1) as f64 / n as f64);
                let (hi, lo) =
                    self.refine(&medium, &density, (wa, wb), len, desc, depth_limit, &fine);
                fine.add(&hi);
                coarse.add(&lo);
                if fine.ended {
                    break;
                }
            }
            if fine.ended {
                break;
            }
        }
        (
            self.output(fine.color, fine.alpha()),
            self.output(coarse.color, coarse.alpha()),
        )
    }

    /// Integrates the fraction `[wa, wb]` of a piece `len` long: one RK4 step against two half
    /// steps, halving where they disagree by more than `tolerance` per unit length (down to
    /// [`MIN_SUBSTEP`]: a TF kink inside a sub-step then costs only `MIN_SUBSTEP²` terms).
    /// Returns `(fine, coarse)`, `coarse` the one-step results of the leaves.
    #[allow(clippy::too_many_arguments)]
    fn refine(
        &self,
        medium: &Medium<'_>,
        density: &dyn Fn(f64) -> f64,
        (wa, wb): (f64, f64),
        len: f64,
        desc: &ExactDesc,
        depth_limit: f64,
        before: &Accum,
    ) -> (Piece, Piece) {
        let sub = |a: f64, b: f64, n: usize, limit: f64| {
            let f = |w: f64| density(a + w * (b - a));
            integrate(medium, &f, (b - a) * len, n, limit)
        };
        let limit = depth_limit - before.depth;
        let coarse = sub(wa, wb, 1, limit);
        let wm = 0.5 * (wa + wb);
        let fine = sub(wa, wb, 2, limit);
        let h = (wb - wa) * len;
        if fine.differs(&coarse) <= desc.tolerance * h || h <= 2.0 * MIN_SUBSTEP {
            return (fine, coarse);
        }
        let (f1, c1) = self.refine(medium, density, (wa, wm), len, desc, depth_limit, before);
        if f1.ended {
            return (f1, c1);
        }
        let mut after = *before;
        after.add(&f1);
        let (f2, c2) = self.refine(medium, density, (wm, wb), len, desc, depth_limit, &after);
        (compose(&f1, &f2), compose(&c1, &c2))
    }

    /// `t_enter`, every crossing of a voxel-centre plane and of the clip plane, `t_exit`, sorted.
    fn cuts(&self, ray: &Ray) -> Vec<f64> {
        let mut cuts = vec![ray.t_enter, ray.t_exit];
        let n = self.field.dims();
        for (a, &count) in n.iter().enumerate() {
            let dir = ray.dir_unit[a];
            if dir == 0.0 {
                continue;
            }
            let size = f64::from(count);
            // Texel coordinate x(t) = (u(t) + 1) / 2 n - 0.5, linear in t; planes at x = k.
            let x = |t: f64| (ray.eye_unit[a] + t * dir + 1.0) * 0.5 * size - 0.5;
            let (xa, xb) = (x(ray.t_enter), x(ray.t_exit));
            let (lo, hi) = (
                xa.min(xb).ceil().max(0.0),
                xb.max(xa).floor().min(size - 1.0),
            );
            let mut k = lo;
            while k <= hi {
                let u = (k + 0.5) / size * 2.0 - 1.0;
                cuts.push((u - ray.eye_unit[a]) / dir);
                k += 1.0;
            }
        }
        if let Some((normal, dc)) = self.clip_plane() {
            let along = normal.dot(ray.dir_unit);
            if along != 0.0 {
                cuts.push(-(normal.dot(ray.eye_unit) + dc) / along);
            }
        }
        cuts.retain(|t| (ray.t_enter..=ray.t_exit).contains(t));
        cuts.sort_by(f64::total_cmp);
        cuts
    }
}

/// Renders the DVR ground truth of `scene` (its step, jitter, pre-integration and `max_steps`
/// do not matter: the integral has none).
pub fn render_exact(scene: &Scene, volume: &Volume, desc: &ExactDesc) -> Exact {
    render_exact_with(&Reference::new(scene, volume), desc)
}

/// [`render_exact`] for a prepared reference (e.g. one on the analytic field).
pub fn render_exact_with(reference: &Reference<'_>, desc: &ExactDesc) -> Exact {
    let (w, h) = (reference.view.width, reference.view.height);
    let pixels: Vec<[[f32; 4]; 2]> = (0..h)
        .into_par_iter()
        .flat_map_iter(|py| (0..w).map(move |px| (px, py)))
        .map(|(px, py)| match reference.ray(px, py) {
            None => [reference.background().map(|v| v as f32); 2],
            Some(ray) => {
                let (f, c) = reference.exact_ray(&ray, desc);
                [f.map(|v| v as f32), c.map(|v| v as f32)]
            }
        })
        .collect();
    let frame = |which: usize| Frame {
        width: w,
        height: h,
        pixels: pixels.iter().map(|p| p[which]).collect(),
    };
    Exact {
        frame: frame(0),
        coarse: frame(1),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transfer::{Point, TransferFunction};

    fn medium(lut: &Lut) -> Medium<'_> {
        Medium {
            lut,
            gray: false,
            threshold: 0.0,
            per_reference: 1.0 / 0.01,
        }
    }

    #[test]
    fn a_homogeneous_piece_has_the_closed_form() {
        // Constant density: C = c (1 - exp(-τ L)) and D = τ L, whatever the sub-steps.
        let lut = TransferFunction::Points(vec![
            Point {
                d: 0.0,
                rgba: [0.2, 0.5, 0.9, 0.3],
            },
            Point {
                d: 1.0,
                rgba: [0.2, 0.5, 0.9, 0.3],
            },
        ])
        .bake();
        let m = medium(&lut);
        let len = 0.05;
        let tau = -(0.7f64).ln() / 0.01;
        for (n, tol) in [(1, 1e-2), (4, 1e-4), (16, 1e-6)] {
            let p = integrate(&m, &|_| 0.5, len, n, f64::INFINITY);
            assert!((p.depth - tau * len).abs() < 1e-12, "{n}: {}", p.depth);
            let a = 1.0 - (-tau * len).exp();
            for (c, want) in p.color.iter().zip([0.2, 0.5, 0.9]) {
                // RK4 on exp(-D) with D exact (τ L = 1.8 here): fourth order in τ L / n.
                assert!((c - want * a).abs() < tol * a, "{n}: {c} vs {}", want * a);
            }
        }
    }

    #[test]
    fn a_ramp_converges_at_fourth_order_and_stops_at_the_depth_limit() {
        // A TF without kinks over the ramp's densities: the integrand is smooth.
        let lut = TransferFunction::Points(vec![
            Point {
                d: 0.0,
                rgba: [0.1, 0.2, 0.9, 0.1],
            },
            Point {
                d: 1.0,
                rgba: [1.0, 0.6, 0.1, 0.6],
            },
        ])
        .bake();
        let m = medium(&lut);
        let ramp = |w: f64| 0.2 + 0.6 * w;
        let exact = integrate(&m, &ramp, 0.1, 4096, f64::INFINITY);
        let err = |n: usize| {
            let p = integrate(&m, &ramp, 0.1, n, f64::INFINITY);
            p.differs(&exact)
        };
        // Halving the sub-step shrinks the error about 16x (12x at least).
        let (e1, e2) = (err(4), err(8));
        assert!(e2 < e1 / 12.0, "{e1:.2e} -> {e2:.2e}");
        // Early termination: the depth stops at the limit and the piece says so.
        let p = integrate(&m, &ramp, 0.1, 64, 0.5 * exact.depth);
        assert!(p.ended && (p.depth - 0.5 * exact.depth).abs() < 1e-12);
    }
}
