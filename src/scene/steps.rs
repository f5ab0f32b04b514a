//! Scenes at another step, for the probes and frames of `render.integral_error` (SPEC §3c;
//! the choice itself is `policy::integral`'s, which knows no scenes).

use super::{Mode, Scene};

/// Whether `scene` asks for steps against the integral (`render.integral_error > 0` on a DVR
/// or MIP scene). A scene edited past validation (the viewer's pre-integration or adaptive
/// steps box ticked on such a preset) takes what it ticked: not with pre-integration, whose
/// table is built per step, nor with `adaptive_error`.
pub fn integral_applies(scene: &Scene) -> bool {
    let r = &scene.render;
    r.integral_error > 0.0 && r.mode != Mode::Iso && !r.preintegrated && r.adaptive_error == 0.0
}

/// `scene` at `step` on the lattice: `integral_error` off, as long a ray as the scene allows
/// (`max_steps` scaled by the steps' ratio), the rest as it is.
pub fn stepped(scene: &Scene, step: f64) -> Scene {
    let mut s = scene.clone();
    let r = &mut s.render;
    let length = f64::from(r.max_steps) * r.step;
    r.integral_error = 0.0;
    r.step = step;
    r.max_steps = (length / step).ceil().min(f64::from(u32::MAX)) as u32;
    s
}

/// `scene` at `step` and `size` (a probe).
pub fn probe(scene: &Scene, step: f64, size: (u32, u32)) -> Scene {
    let mut s = stepped(scene, step);
    s.camera.width = size.0;
    s.camera.height = size.1;
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stepped_scene_keeps_the_ray_length() {
        let mut scene = Scene::builtin_default();
        scene.render.step = 0.01;
        scene.render.max_steps = 1000;
        scene.render.integral_error = 0.004;
        let s = stepped(&scene, 0.0025);
        assert_eq!(s.render.step, 0.0025);
        assert_eq!(s.render.max_steps, 4000);
        assert_eq!(s.render.integral_error, 0.0);
        let p = probe(&scene, 0.005, (7, 5));
        assert_eq!(
            (p.camera.width, p.camera.height, p.render.step),
            (7, 5, 0.005)
        );
    }
}
