//! Scenes at another step, for the probes and frames of `render.integral_error` (SPEC §3c;
//! the choice itself is `policy::integral`'s, which knows no scenes).
//!
//! Per-region steps against the integral are SPEC §3b's per-brick strides with one change:
//! each brick takes the longest stride (1, 2, 4 or 8 lattice steps) whose bound per lattice
//! step, at the ray's transmittance, is within a threshold the integral's probes chose,
//! instead of spending a ray's budget. The scene drawn is at the chosen lattice step with
//! `adaptive_error` set to that threshold beside its `integral_error` ([`regions`];
//! docs/studies/README.md, "How §3c's steps use §3b's strides"). Both renderers draw such a
//! scene with the per-brick walk always on (`AdaptivePolicy::Always`): the threshold was
//! judged on that walk's probes.

use super::{Mode, Scene};
use crate::policy::integral::Steps;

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

/// Whether `scene` is drawn with per-region steps against the integral: both
/// `integral_error` (the bound it was chosen for) and `adaptive_error` (the per-brick
/// threshold) set, which only [`with_steps`] makes (a scene file may not set both, SPEC §3c).
pub fn regions(scene: &Scene) -> bool {
    let r = &scene.render;
    r.integral_error > 0.0 && r.adaptive_error > 0.0 && r.mode == Mode::Dvr
}

/// Whether `scene` may take per-brick strides against the integral: DVR (MIP's per-brick
/// bounds are not built for strides, SPEC §3b is DVR's).
pub fn regions_apply(scene: &Scene) -> bool {
    scene.render.mode == Mode::Dvr
}

/// `scene` drawn with `steps`: [`stepped`] at its step; with a per-brick threshold, that as
/// `adaptive_error` beside the scene's `integral_error` ([`regions`]).
pub fn with_steps(scene: &Scene, steps: Steps) -> Scene {
    let mut s = stepped(scene, steps.step);
    if steps.threshold > 0.0 {
        s.render.adaptive_error = steps.threshold;
        s.render.integral_error = scene.render.integral_error;
    }
    s
}

/// `scene` drawn with `steps` at `size` (a probe).
pub fn probe(scene: &Scene, steps: Steps, size: (u32, u32)) -> Scene {
    let mut s = with_steps(scene, steps);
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
        let p = probe(&scene, Steps::uniform(0.005), (7, 5));
        assert_eq!(
            (p.camera.width, p.camera.height, p.render.step),
            (7, 5, 0.005)
        );
        let b = with_steps(
            &scene,
            Steps {
                step: 0.005,
                threshold: 0.25,
            },
        );
        assert_eq!((b.render.step, b.render.adaptive_error), (0.005, 0.25));
        assert!(regions(&b) && !integral_applies(&b));
        assert!(!regions(&p) && !integral_applies(&p));
    }
}
