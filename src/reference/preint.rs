//! Pre-integrated DVR in f64 (SPEC §4): the ray is cut into segments between consecutive
//! visible points, and each segment adds the TF integrated over it for a density model built
//! from those points.
//!
//! The points are the lattice samples, plus the entry point when the first sample lies past it
//! (jitter) and the exit point when the ray leaves the box: without the last two, every ray
//! drops up to a step of its length and the method is only first order. A clipped sample ends
//! the run of segments (the stretch up to the clip plane is not integrated: clipped scenes keep
//! a first-order term); a segment whose ends are both at or below the threshold adds nothing.
//!
//! Three segment models ([`SegmentModel`]):
//!
//! - `Table`: density linear over the segment, the integral read from the [`PreintTable`]
//!   (bilinear lookup), as `glsl/dvr_preint.comp` does it; a partial segment (entry, exit)
//!   takes the table's entry with its optical depth scaled by its length (exact for a linear
//!   density ramp) and the table's colour per unit opacity (exact for constant density; the
//!   error is third order in the step per ray). Second order.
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
use crate::transfer::preint::PreintTable;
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
    /// The visible points of a ray: `(t, d)`, `None` where a clipped sample breaks the run.
    fn points(&self, ray: &Ray) -> (Vec<Option<(f64, f64)>>, bool) {
        let r = &self.scene.render;
        let mut points = Vec::new();
        let at = |t: f64| {
            let u = ray.eye_unit + t * ray.dir_unit;
            (!self.clipped(u)).then(|| (t, self.field.density(u)))
        };
        if ray.jitter > 0.0 {
            points.push(at(ray.t_enter));
        }
        let mut at_exit = false;
        for k in 0..r.max_steps {
            let t = self.lattice_t(ray, u64::from(k));
            if t >= ray.t_exit {
                at_exit = true;
                break;
            }
            points.push(at(t));
        }
        if at_exit {
            points.push(at(ray.t_exit));
        }
        (points, at_exit)
    }

    pub(super) fn dvr_preint(&self, ray: &Ray, table: &PreintTable) -> [f64; 4] {
        self.dvr_segments(ray, |p, _| {
            let (df, db) = (p[0].1, p[1].1);
            table.sample_partial(df, db, (p[1].0 - p[0].0) / table.step)
        })
    }

    /// Pre-integration with a density model integrated by quadrature.
    fn dvr_model(&self, ray: &Ray, quadratic: bool) -> [f64; 4] {
        let medium = Medium::new(self);
        self.dvr_segments(ray, |p, third| {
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

    /// Composites the segments of a ray front to back; `segment(ends, third)` gives one
    /// segment's premultiplied RGBA from its two ends and, where the run has one, a third
    /// point (the next, or the previous for the last segment).
    fn dvr_segments(
        &self,
        ray: &Ray,
        segment: impl Fn([(f64, f64); 2], Option<(f64, f64)>) -> [f64; 4],
    ) -> [f64; 4] {
        let r = &self.scene.render;
        let (points, _) = self.points(ray);
        let mut color = [0.0; 3];
        let mut alpha = 0.0;
        for (i, w) in points.windows(2).enumerate() {
            let (Some(a), Some(b)) = (w[0], w[1]) else {
                continue;
            };
            if a.1.max(b.1) <= r.threshold || b.0 <= a.0 {
                continue;
            }
            let next = points.get(i + 2).copied().flatten();
            let prev = i.checked_sub(1).and_then(|j| points[j]);
            let s = segment([a, b], next.or(prev));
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
