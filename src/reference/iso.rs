//! The isosurface pass in f64 (SPEC §6): first accepted sample, bisection, central-difference
//! gradient with exact trilinear weights, Phong in world space.
//!
//! It decides SPEC §6's open points as `glsl/iso.comp` does (the shader's header comment has
//! the reasons): a hit is a sample that is not clipped, has `d > threshold` and, with `tf`,
//! `LUT(d).a >= min_alpha`; bisection runs on that predicate between the previous march sample
//! (or the box entry) and the candidate and keeps the accepted end; the colour uses the refined
//! hit's density; gradient samples ignore the clip plane; `V` is the reversed ray direction.

use glam::DVec3;

use super::{Ray, Reference};
use crate::scene::Classification;

/// LUT alpha may land an ulp under an entry equal to `min_alpha` on the GPU: the same 2^-16 of
/// slack as the shader.
const ALPHA_SLACK: f64 = 1.0 / 65536.0;
/// SPEC §6: a gradient shorter than this has no direction; the normal faces the camera.
const MIN_GRADIENT: f64 = 1e-6;
/// Halvings at most (the scene check caps `iso.refine_steps` at 32 too).
const MAX_REFINE: u32 = 32;

/// Where a ray meets the isosurface.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// World distance from the eye along the ray.
    pub t: f64,
    /// The hit point in U.
    pub u: DVec3,
    /// The density there (what the LUT colour uses).
    pub density: f64,
    /// The gradient in U by central differences.
    pub gradient_unit: DVec3,
    /// The unit world normal `normalize(M^-T (-g))`, or `-dir_world` for a vanishing gradient.
    pub normal: DVec3,
}

impl Reference<'_> {
    /// The isosurface hit of pixel `(px, py)`'s ray, or `None` when it hits nothing.
    pub fn hit(&self, px: u32, py: u32) -> Option<Hit> {
        self.iso_hit(&self.ray(px, py)?)
    }

    /// SPEC §6's hit predicate for a density (the clip plane is checked by the caller).
    fn accepted(&self, d: f64) -> bool {
        let s = self.scene;
        d > s.render.threshold
            && (s.render.classification != Classification::Tf
                || self.lut.sample(d)[3] >= s.iso.min_alpha - ALPHA_SLACK)
    }

    /// The density at `ray(t)` when that sample is accepted.
    fn accepted_at(&self, ray: &Ray, t: f64) -> Option<f64> {
        let u = ray.eye_unit + t * ray.dir_unit;
        if self.clipped(u) {
            return None;
        }
        let d = self.field_at(t).density(u);
        self.accepted(d).then_some(d)
    }

    /// The march, the bisection and the gradient for one ray.
    pub fn iso_hit(&self, ray: &Ray) -> Option<Hit> {
        let r = &self.scene.render;
        let mut t_prev = ray.t_enter;
        let mut found = None;
        for k in 0..r.max_steps {
            let t = self.lattice_t(ray, u64::from(k));
            if t >= ray.t_exit {
                break;
            }
            if let Some(d) = self.accepted_at(ray, t) {
                found = Some((t, d));
                break;
            }
            t_prev = t;
        }
        let (mut t_hit, mut d_hit) = found?;
        let mut t_lo = t_prev;
        for _ in 0..self.scene.iso.refine_steps.min(MAX_REFINE) {
            let t_mid = 0.5 * (t_lo + t_hit);
            match self.accepted_at(ray, t_mid) {
                Some(d) => (t_hit, d_hit) = (t_mid, d),
                None => t_lo = t_mid,
            }
        }
        let u = ray.eye_unit + t_hit * ray.dir_unit;
        // SPEC §8: the gradient taps read the hit's level.
        let g = self.gradient_in(&self.field_at(t_hit), u, self.scene.iso.gradient_h);
        let toward_eye = -ray.dir_world;
        let normal = if g.length() < MIN_GRADIENT {
            toward_eye
        } else {
            (self.view.normal_from_unit() * -g)
                .try_normalize()
                .unwrap_or(toward_eye)
        };
        Some(Hit {
            t: t_hit,
            u,
            density: d_hit,
            gradient_unit: g,
            normal,
        })
    }

    /// Central differences of the trilinear density in U with offset `iso.gradient_h`.
    pub fn gradient(&self, u: DVec3) -> DVec3 {
        self.gradient_with(u, self.scene.iso.gradient_h)
    }

    /// One iso pixel: Phong (or the normals view) on a hit, the background otherwise.
    pub(super) fn iso(&self, ray: &Ray) -> [f64; 4] {
        let Some(hit) = self.iso_hit(ray) else {
            return self.background();
        };
        let s = self.scene;
        let n = hit.normal;
        let rgb = if s.iso.show_normals {
            n * 0.5 + 0.5
        } else {
            let p_world = self.view.eye_world + hit.t * ray.dir_world;
            let l = (DVec3::from(s.light.position) - p_world)
                .try_normalize()
                .unwrap_or(n);
            // V = normalize(eye - p) is the reversed ray direction, also at t = 0.
            let v = -ray.dir_world;
            let refl = -l - 2.0 * n.dot(-l) * n;
            let base = match s.render.classification {
                Classification::Tf => {
                    let c = self.lut.sample(hit.density);
                    DVec3::new(c[0], c[1], c[2])
                }
                Classification::Gray => {
                    DVec3::new(s.render.color[0], s.render.color[1], s.render.color[2])
                }
            };
            let (m, light) = (&s.iso.material, &s.light);
            let c3 = DVec3::from;
            let spec = if m.shininess == 0.0 {
                1.0
            } else {
                refl.dot(v).max(0.0).powf(m.shininess)
            };
            c3(m.ambient) * c3(light.ambient) * base
                + c3(m.diffuse) * c3(light.diffuse) * base * n.dot(l).max(0.0)
                + c3(m.specular) * c3(light.specular) * spec
        };
        let ch = |x: f64| x.clamp(0.0, 1.0);
        [ch(rgb.x), ch(rgb.y), ch(rgb.z), 1.0]
    }
}
