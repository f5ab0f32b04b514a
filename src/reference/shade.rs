//! Shaded DVR in f64 (SPEC §4b): Phong on every visible sample with the central-difference
//! gradient of the exact trilinear density, and the optional gradient-opacity ramp. It decides
//! SPEC §4b's open points as `glsl/dvr.comp` does: the ramp scales the TF's alpha before
//! opacity correction; `V` is the reversed ray direction; gradient taps ignore the clip plane.

use glam::DVec3;

use super::{Ray, Reference};
use crate::volume::Volume;

/// Per voxel (x fastest), central differences of the normalized values with a one-voxel offset,
/// one-sided at the faces, in value units per unit of U: what `glsl/gradients.comp` stores.
pub(super) fn voxel_gradients(volume: &Volume) -> Vec<DVec3> {
    let n = volume.dims;
    let mut out = Vec::with_capacity(n.iter().map(|&d| d as usize).product());
    for z in 0..n[2] {
        for y in 0..n[1] {
            for x in 0..n[0] {
                let i = [x, y, z];
                let mut g = [0.0; 3];
                for a in 0..3 {
                    let (mut lo, mut hi) = (i, i);
                    lo[a] = i[a].saturating_sub(1);
                    hi[a] = (i[a] + 1).min(n[a] - 1);
                    let span = f64::from(hi[a] - lo[a]) * 2.0 / f64::from(n[a]);
                    if span > 0.0 {
                        g[a] = (volume.at(hi[0], hi[1], hi[2]) - volume.at(lo[0], lo[1], lo[2]))
                            / span;
                    }
                }
                out.push(DVec3::from(g));
            }
        }
    }
    out
}

/// SPEC §4b: a gradient shorter than this leaves the sample unlit.
const MIN_GRADIENT: f64 = 1e-6;

impl Reference<'_> {
    /// Central differences of the trilinear density in U with offset `h`.
    pub fn gradient_with(&self, u: DVec3, h: f64) -> DVec3 {
        self.gradient_in(&self.field, u, h)
    }

    /// Central differences of `field`'s density in U with offset `h` (a level's field: SPEC §8
    /// has a sample's gradient taps read the sample's level).
    pub(super) fn gradient_in(&self, field: &super::Field<'_>, u: DVec3, h: f64) -> DVec3 {
        let f = |v: DVec3| field.density(v);
        let diff = |e: DVec3| f(u + h * e) - f(u - h * e);
        DVec3::new(diff(DVec3::X), diff(DVec3::Y), diff(DVec3::Z)) / (2.0 * h)
    }

    /// The precomputed voxel gradients read at `u` with SPEC 2's trilinear rule, taken through
    /// the window's scale (the window's clamp is not applied: a precomputed approximation).
    fn interpolated_gradient(&self, grads: &[DVec3], u: DVec3) -> DVec3 {
        let n = self.dims;
        let mut i0 = [0usize; 3];
        let mut i1 = [0usize; 3];
        let mut w = [0.0; 3];
        for a in 0..3 {
            let x = (u[a] + 1.0) * 0.5 * f64::from(n[a]) - 0.5;
            let f = x.floor();
            w[a] = x - f;
            let max = i64::from(n[a]) - 1;
            i0[a] = (f as i64).clamp(0, max) as usize;
            i1[a] = (f as i64 + 1).clamp(0, max) as usize;
        }
        let (nx, ny) = (n[0] as usize, n[1] as usize);
        let at = |x: usize, y: usize, z: usize| grads[(z * ny + y) * nx + x];
        let lerp = |a: DVec3, b: DVec3, t: f64| a + t * (b - a);
        let c00 = lerp(at(i0[0], i0[1], i0[2]), at(i1[0], i0[1], i0[2]), w[0]);
        let c10 = lerp(at(i0[0], i1[1], i0[2]), at(i1[0], i1[1], i0[2]), w[0]);
        let c01 = lerp(at(i0[0], i0[1], i1[2]), at(i1[0], i0[1], i1[2]), w[0]);
        let c11 = lerp(at(i0[0], i1[1], i1[2]), at(i1[0], i1[1], i1[2]), w[0]);
        let [lo, hi] = self.scene.volume.window;
        lerp(lerp(c00, c10, w[1]), lerp(c01, c11, w[1]), w[2]) / (hi - lo)
    }

    /// The sample classified `c` at `u` (distance `t` along `ray`) lit as SPEC §4b says, with
    /// its opacity scaled by the gradient-opacity ramp; `c` itself without `render.shading`.
    pub(super) fn lit(&self, c: [f64; 4], u: DVec3, t: f64, ray: &Ray) -> [f64; 4] {
        let s = self.scene;
        let Some(sh) = &s.render.shading else {
            return c;
        };
        let g = match &self.voxel_gradients {
            Some(grads) => self.interpolated_gradient(grads, u),
            None => self.gradient_in(
                &self.field_at(t),
                u,
                sh.gradient_h.unwrap_or(s.iso.gradient_h),
            ),
        };
        let g_len = g.length();
        let mut out = c;
        if let Some([lo, hi]) = sh.gradient_opacity {
            out[3] *= ((g_len - lo) / (hi - lo)).clamp(0.0, 1.0);
        }
        if g_len < MIN_GRADIENT {
            return out;
        }
        let v = -ray.dir_world;
        let n = (self.view.normal_from_unit() * -g)
            .try_normalize()
            .unwrap_or(v);
        let l = if s.light.headlight {
            v
        } else {
            let p_world = self.view.eye_world + t * ray.dir_world;
            (DVec3::from(s.light.position) - p_world)
                .try_normalize()
                .unwrap_or(n)
        };
        let refl = -l - 2.0 * n.dot(-l) * n;
        let spec = if sh.shininess == 0.0 {
            1.0
        } else {
            refl.dot(v).max(0.0).powf(sh.shininess)
        };
        let light = &s.light;
        for i in 0..3 {
            out[i] = c[i]
                * (sh.ambient * light.ambient[i]
                    + sh.diffuse * light.diffuse[i] * n.dot(l).max(0.0))
                + sh.specular * light.specular[i] * spec;
        }
        out
    }
}
