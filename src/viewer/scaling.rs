//! The viewer's side of dynamic resolution ([`super::scale`]): the scene each frame renders,
//! at the render scale the controller decides.

use super::app::App;
use super::scale::{lod_bias_for, scaled};
use crate::scene::Scene;

impl App {
    /// The scene to render now: the full scene at the render scale ([`super::scale`]: reduced
    /// while moving, and while a streamed still view sharpens; full scale where the window
    /// cannot show a smaller image, or for a screenshot), within the ray state the GPU budget
    /// holds for a streamed view, and with the doubled step while moving if asked.
    pub(super) fn render_scene(&mut self) -> Scene {
        let mut s = self.scene.clone();
        let moving = self.interacting();
        let can_scale = self.panel.dynamic_resolution
            && self.running.as_ref().is_some_and(|r| r.gpu.can_scale());
        let divisor = if self.full_scale {
            self.scale.full(&s);
            1
        } else if can_scale {
            let streaming = self.streaming();
            self.scale.decide(&s, moving, streaming)
        } else {
            self.scale.decide(&s, false, false)
        };
        s.camera.width = scaled(s.camera.width, divisor);
        s.camera.height = scaled(s.camera.height, divisor);
        if self.streaming() {
            if !moving
                && divisor > 1
                && matches!(s.render.lod_policy(), crate::policy::lod::Lod::Auto { .. })
            {
                // A still streamed view sharpening: its reduced frames fetch the bricks of the
                // full-scale frame ([`super::scale`]).
                s.render.lod_bias = lod_bias_for(s.render.lod_bias, divisor);
            }
            self.fit_ray_state(&mut s);
        }
        if moving && self.panel.interactive_double_step {
            s.render.step = (s.render.step * 2.0).min(10.0);
        }
        s
    }
}
