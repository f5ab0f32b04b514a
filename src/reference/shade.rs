//! Shaded DVR in f64 (SPEC §4b): Phong on every visible sample with the central-difference
//! gradient of the exact trilinear density, and the optional gradient-opacity ramp. It decides
//! SPEC §4b's open points as `glsl/dvr.comp` does: the ramp scales the TF's alpha before
//! opacity correction; `V` is the reversed ray direction; gradient taps ignore the clip plane.

use glam::DVec3;

use super::{Ray, Reference};

/// SPEC §4b: a gradient shorter than this leaves the sample unlit.
const MIN_GRADIENT: f64 = 1e-6;

impl Reference<'_> {
    /// Central differences of the trilinear density in U with offset `h`.
    pub fn gradient_with(&self, u: DVec3, h: f64) -> DVec3 {
        let f = |v: DVec3| self.field.density(v);
        let diff = |e: DVec3| f(u + h * e) - f(u - h * e);
        DVec3::new(diff(DVec3::X), diff(DVec3::Y), diff(DVec3::Z)) / (2.0 * h)
    }

    /// The sample classified `c` at `u` (distance `t` along `ray`) lit as SPEC §4b says, with
    /// its opacity scaled by the gradient-opacity ramp; `c` itself without `render.shading`.
    pub(super) fn lit(&self, c: [f64; 4], u: DVec3, t: f64, ray: &Ray) -> [f64; 4] {
        let s = self.scene;
        let Some(sh) = &s.render.shading else {
            return c;
        };
        let g = self.gradient_with(u, sh.gradient_h.unwrap_or(s.iso.gradient_h));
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
