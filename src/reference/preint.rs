//! Pre-integrated DVR in f64 (SPEC §4): the ray is cut into segments between consecutive
//! visible points, and each segment adds the TF integrated over it for a density model built
//! from those points.
//!
//! The points are the visible lattice samples, plus the two ends of the ray's visible interval
//! (the box entry and exit, or where the clip plane cuts the ray) wherever the lattice does not
//! land on them: the entry when the first visible sample lies past it (jitter, a clip plane
//! the ray enters by), the exit when the lattice runs past it (not when `max_steps` ends the
//! ray first). So every ray integrates its whole visible interval, and the partial segments
//! at its two ends (SPEC §4) are integrated over their own length: without them a ray drops up
//! to a step at each end and the method is only first order. A segment whose ends are both at
//! or below the threshold adds nothing.
//!
//! Three segment models ([`SegmentModel`]):
//!
//! - `Table`: density linear over the segment, the integral read from the [`PreintTable`]
//!   (bilinear lookup), as `glsl/dvr_preint.comp` does it; a partial segment is the table's
//!   formula evaluated for its own length ([`partial_segment`], no table: a full step's entry
//!   has the self-attenuation of another length). Second order.
//! - `Linear`: the same density model, the integral by RK4 instead of the table: the table's
//!   own error is the difference.
//! - `Quadratic`: second-order pre-integration: the density over a segment is the parabola
//!   through its two ends and the next point (the previous one for the last segment of a run),
//!   the integral by RK4 with exact attenuation. Third order where the density along the ray
//!   is smooth (C³); trilinear data is only C⁰ across voxel-centre planes, which keeps any
//!   model that ignores the grid at second order there. CPU only.

use super::exact::{Medium, integrate};
use super::{Ray, Reference};
use crate::frame::Frame;
use crate::scene::Scene;
use crate::transfer::LUT_SIZE;
use crate::transfer::preint::{PreintTable, partial_segment};
use crate::volume::Volume;

/// How a segment's integral is obtained.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SegmentModel {
    /// Linear density, the integral from a table with `size²` entries (the GPU's method at
    /// `PREINT_SIZE`).
    Table {
        /// Entries per side.
        size: usize,
    },
    /// Linear density, the integral by quadrature (no table).
    Linear,
    /// Quadratic density through three points, the integral by quadrature.
    Quadratic,
}

/// RK4 sub-steps per segment at least; more when the segment crosses many LUT texels.
const MIN_SUBSTEPS: usize = 4;

impl Reference<'_> {
    /// The ray's visible interval: `[t_enter, t_exit]` cut by the clip plane's half-space
    /// (one interval: the plane is linear along the ray); `None` where nothing is visible.
    pub(super) fn visible_interval(&self, ray: &Ray) -> Option<(f64, f64)> {
        let (mut v0, mut v1) = (ray.t_enter, ray.t_exit);
        if let Some((normal, d)) = self.clip_plane() {
            // The plane's value along the ray is s0 + t s1; it hides where that is > 0.
            let (s0, s1) = (normal.dot(ray.eye_unit) + d, normal.dot(ray.dir_unit));
            if s1 == 0.0 {
                if s0 > 0.0 {
                    return None;
                }
            } else if s1 > 0.0 {
                v1 = v1.min(-s0 / s1);
            } else {
                v0 = v0.max(-s0 / s1);
            }
        }
        (v0 < v1).then_some((v0, v1))
    }

    /// The points of a ray, `(t, d, on the lattice)` in order: the visible interval's entry
    /// (unless the first visible sample lies on it), the visible lattice samples, its exit
    /// (when the lattice runs past it).
    fn points(&self, ray: &Ray) -> Vec<(f64, f64, bool)> {
        let Some((v0, v1)) = self.visible_interval(ray) else {
            return Vec::new();
        };
        let (first, end) = self.visible_span(ray);
        let lattice: Vec<f64> = (first..end).map(|k| self.lattice_t(ray, k)).collect();
        // The per-sample clip test decides the lattice; the interval's ends, from the plane's
        // formula, only close it (rounding cannot put them inside the samples).
        let v0 = lattice.first().map_or(v0, |&t| v0.min(t));
        let v1 = lattice.last().map_or(v1, |&t| v1.max(t));
        let mut ts = Vec::with_capacity(lattice.len() + 2);
        if lattice.first().is_none_or(|&t| t > v0) {
            ts.push((v0, false));
        }
        ts.extend(lattice.into_iter().map(|t| (t, true)));
        if end < u64::from(self.scene.render.max_steps) {
            ts.push((v1, false));
        }
        ts.into_iter()
            .map(|(t, on)| (t, self.field.density(ray.eye_unit + t * ray.dir_unit), on))
            .collect()
    }

    pub(super) fn dvr_preint(&self, ray: &Ray, table: &PreintTable) -> [f64; 4] {
        let exponent = |len: f64| len / self.scene.render.absorption_reference_step();
        self.dvr_segments(ray, |p, _, full| {
            let (df, db) = (p[0].1, p[1].1);
            if full {
                table.sample(df, db)
            } else {
                partial_segment(&self.lut, df, db, exponent(p[1].0 - p[0].0))
            }
        })
    }

    /// Pre-integration with a density model integrated by quadrature.
    fn dvr_model(&self, ray: &Ray, quadratic: bool) -> [f64; 4] {
        let medium = Medium::new(self);
        self.dvr_segments(ray, |p, third, _| {
            let (t0, d0) = p[0];
            let (t1, d1) = p[1];
            let len = t1 - t0;
            let model: Box<dyn Fn(f64) -> f64> = match third.filter(|_| quadratic) {
                None => Box::new(move |w: f64| d0 + w * (d1 - d0)),
                Some((t2, d2)) => {
                    // Lagrange form through (t0, d0), (t1, d1), (t2, d2), in t - t0.
                    let (x1, x2) = (len, t2 - t0);
                    Box::new(move |w: f64| {
                        let x = w * len;
                        let q = d0 * (x - x1) * (x - x2) / (x1 * x2)
                            + d1 * x * (x - x2) / (x1 * (x1 - x2))
                            + d2 * x * (x - x1) / (x2 * (x2 - x1));
                        q.clamp(0.0, 1.0)
                    })
                }
            };
            let swing = (model(0.5) - d0).abs() + (d1 - model(0.5)).abs();
            let n = ((2.0 * swing * LUT_SIZE as f64).ceil() as usize).max(MIN_SUBSTEPS);
            let piece = integrate(&medium, &*model, len, n, f64::INFINITY);
            [
                piece.color[0],
                piece.color[1],
                piece.color[2],
                -(-piece.depth).exp_m1(),
            ]
        })
    }

    /// Composites the segments of a ray front to back; `segment(ends, third, full)` gives one
    /// segment's premultiplied RGBA from its two ends, a third point where the ray has one
    /// (the next, or the previous for the last segment), and whether it is a full lattice
    /// step (else a partial segment at an end of the visible interval).
    fn dvr_segments(
        &self,
        ray: &Ray,
        segment: impl Fn([(f64, f64); 2], Option<(f64, f64)>, bool) -> [f64; 4],
    ) -> [f64; 4] {
        let r = &self.scene.render;
        let points = self.points(ray);
        let mut color = [0.0; 3];
        let mut alpha = 0.0;
        for (i, w) in points.windows(2).enumerate() {
            let ((ta, da, a_on), (tb, db, b_on)) = (w[0], w[1]);
            if da.max(db) <= r.threshold || tb <= ta {
                continue;
            }
            let td = |p: (f64, f64, bool)| (p.0, p.1);
            let next = points.get(i + 2).copied().map(td);
            let prev = i.checked_sub(1).map(|j| td(points[j]));
            // A full lattice step between two samples, else a partial segment.
            let s = segment([(ta, da), (tb, db)], next.or(prev), a_on && b_on);
            for (c, v) in color.iter_mut().zip(s) {
                *c += (1.0 - alpha) * v;
            }
            alpha += (1.0 - alpha) * s[3];
            if alpha >= r.early_termination {
                break;
            }
        }
        self.output(color, alpha)
    }
}

/// Renders `scene` pre-integrated with `model` (whatever `render.preintegrated` says; the
/// scene's step, jitter and opacity correction apply). `analytic` renders on the analytic
/// field of a synthetic volume instead of its voxels.
pub fn render_preintegrated(
    scene: &Scene,
    volume: &Volume,
    model: SegmentModel,
    analytic: Option<crate::volume::synthetic::FieldKind>,
) -> Frame {
    let mut reference = Reference::new(scene, volume);
    if let Some(kind) = analytic {
        reference = reference.with_analytic_field(kind);
    }
    let r = &scene.render;
    let table = match model {
        SegmentModel::Table { size } => Some(PreintTable::build_sized(
            &reference.lut,
            r.step,
            r.absorption_reference_step(),
            size,
        )),
        _ => None,
    };
    reference.render_with(|ray| match &table {
        Some(t) => reference.dvr_preint(ray, t),
        None => reference.dvr_model(ray, model == SegmentModel::Quadratic),
    })
}
