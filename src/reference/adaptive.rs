//! Adaptive DVR in f64 (SPEC §3b), the scheme `glsl/dvr.comp` runs with `ADAPTIVE`: the ray
//! walks the bricks of the occupancy grid; an empty brick is skipped; in any other the samples
//! stay on the lattice but only every m-th is taken, m = 8, 4, 2 or 1 the longest stride whose
//! error bound fits in what is left of the ray's budget `E` (`adaptive_stride` in
//! `glsl/common.glsl` has the bound; `policy::skipping` builds the bricks' variation and slope);
//! each sample's opacity is corrected for the lattice steps it stands for (the last of a brick
//! may stand for fewer than m). Lattice indices are assigned to bricks by the sample's position,
//! as the shader does in f32. Per-region steps (SPEC §3c) at the longest stride run on through
//! the bricks that take it, as the shader's `next_run` does (the samples keep their stride
//! across the faces; the strides are those of one brick at a time).

use glam::DVec3;

use super::{Ray, Reference};
use crate::policy::skipping::{BRICK_SIDE, BUDGET_PER_ERROR, BrickGrid, EMPTY, stride_cost};
use crate::scene::steps;

/// The bound per lattice step of one sample standing for `m` (`stride_cost` of one sample,
/// over `m`), in f32 as the shader.
fn per_step(info: [f32; 2], m: u64) -> f64 {
    let fm = m as f32;
    let per_sample = ((fm - 1.0) * info[0]).min(info[1] * fm * (fm - 1.0) * 0.5);
    f64::from(per_sample) / f64::from(fm)
}

/// The longest stride an adaptive sample may take, in lattice steps (as the shader).
const MAX_STRIDE: u64 = 8;

/// The most non-empty bricks one run of per-region steps spans (the shader's `RUN_BRICKS`).
const RUN_BRICKS: u32 = 64;

/// The grid and the per-brick info an adaptive render walks.
pub(super) struct Bricks {
    pub(super) grid: BrickGrid,
    pub(super) info: Vec<[f32; 2]>,
}

impl Reference<'_> {
    /// The brick holding `u` and the distance at which the ray leaves it.
    fn brick_at(&self, bricks: &Bricks, ray: &Ray, t: f64) -> (usize, f64) {
        let n = self.dims.map(f64::from);
        let side = f64::from(BRICK_SIDE);
        let g = bricks.grid.dims;
        let u = ray.eye_unit + t * ray.dir_unit;
        let mut index = [0usize; 3];
        let mut t_out = f64::INFINITY;
        for a in 0..3 {
            let x = ((u[a] + 1.0) * 0.5) * n[a] - 0.5;
            let last = i64::from(g[a]) - 1;
            let b = ((x / side).floor() as i64).clamp(0, last);
            index[a] = b as usize;
            let lo = if b == 0 {
                -1.0
            } else {
                2.0 * (b as f64 * side + 0.5) / n[a] - 1.0
            };
            let hi = if b == last {
                1.0
            } else {
                2.0 * ((b + 1) as f64 * side + 0.5) / n[a] - 1.0
            };
            let d = ray.dir_unit[a];
            if d != 0.0 {
                let face = if d > 0.0 { hi } else { lo };
                t_out = t_out.min((face - ray.eye_unit[a]) / d);
            }
        }
        let (gx, gy) = (g[0] as usize, g[1] as usize);
        (index[0] + gx * (index[1] + gy * index[2]), t_out)
    }

    /// SPEC §3b's stride for the `n` lattice samples of a brick with `info`, at transmittance
    /// `transmittance`, within the budget left (`spent` grows by what the stride costs).
    fn stride(&self, info: [f32; 2], n: u64, transmittance: f64, spent: &mut f64) -> u64 {
        let e = self.scene.render.adaptive_error * BUDGET_PER_ERROR;
        let mut m = MAX_STRIDE;
        if steps::regions(self.scene) {
            // Per-region steps against the integral (SPEC §3c): each brick on its own, the
            // longest stride whose bound per lattice step is within the threshold `e`.
            while m > 1 && per_step(info, m) * transmittance > e {
                m /= 2;
            }
            return m;
        }
        while m > 1 {
            let cost = stride_cost(info, m, n) * transmittance;
            if *spent + cost <= e {
                *spent += cost;
                return m;
            }
            m /= 2;
        }
        1
    }

    /// One adaptive DVR pixel.
    pub(super) fn dvr_adaptive(&self, ray: &Ray, bricks: &Bricks) -> [f64; 4] {
        let r = &self.scene.render;
        let (first, end) = self.visible_span(ray);
        let exponent = r.step / r.absorption_reference_step();
        let mut color = [0.0; 3];
        let mut alpha = 0.0;
        let mut spent = 0.0;
        let mut k = first;
        let mut samples = 0;
        let regions = steps::regions(self.scene);
        while k < end {
            let (b, brick_end) = self.brick_at(bricks, ray, self.lattice_t(ray, k));
            let past = self
                .lattice_k_at_or_after(ray, brick_end)
                .clamp(0.0, end as f64) as u64;
            let past = past.max(k + 1).min(end);
            let info = bricks.info[b];
            if info == EMPTY {
                k = past;
                continue;
            }
            let m = self.stride(info, past - k, 1.0 - alpha, &mut spent);
            // Per-region steps at the longest stride run on through the bricks that take it
            // at the transmittance on entering the run (as `next_run`).
            let mut past = past;
            let mut run = 1;
            while regions && m == MAX_STRIDE && past < end && run < RUN_BRICKS {
                let (b, brick_end) = self.brick_at(bricks, ray, self.lattice_t(ray, past));
                let next = self
                    .lattice_k_at_or_after(ray, brick_end)
                    .clamp(0.0, end as f64) as u64;
                let next = next.max(past + 1).min(end);
                let info = bricks.info[b];
                if info == EMPTY || self.stride(info, next - past, 1.0 - alpha, &mut spent) != m {
                    break;
                }
                past = next;
                run += 1;
            }
            while k < past {
                let t = self.lattice_t(ray, k);
                let u: DVec3 = ray.eye_unit + t * ray.dir_unit;
                let d = self.field.density(u);
                let len = m.min(past - k);
                k += m;
                samples += 1;
                if d <= r.threshold {
                    continue;
                }
                let c = self.lit(self.classify(d), u, t, ray);
                let a = if r.opacity_correction.is_some() || len > 1 {
                    1.0 - (1.0 - c[3]).max(0.0).powf(exponent * len as f64)
                } else {
                    c[3]
                };
                for i in 0..3 {
                    color[i] += (1.0 - alpha) * c[i] * a;
                }
                alpha += (1.0 - alpha) * a;
                if alpha >= r.early_termination {
                    self.count(samples);
                    return self.output(color, alpha);
                }
            }
            k = past;
        }
        self.count(samples);
        self.output(color, alpha)
    }
}
