//! Dynamic resolution: the size the viewer renders at, as a divisor of each side of the render
//! area (1, 2, 4 or 8), chosen from the measured cost of recent frames against a frame-time
//! target. The target image is blitted (linearly filtered) onto the whole render area, so a
//! reduced frame still fills it: no frame is left undrawn when the scale changes.
//!
//! - **Moving** (dragging, zooming): the smallest divisor whose predicted time fits the target.
//! - **Still, drawn whole each frame** (an unpaged volume): full scale at once; progressive
//!   refinement ([`super::refine`]) then runs on it, and only at full scale.
//! - **Still, streamed** (a paged volume, [`super::stream`]): a new still view starts at the
//!   divisor that fits (1/8 before any frame was measured, so the first image of a paged
//!   volume comes from the smallest frame), and sharpens by halving the divisor each time a
//!   frame at the current one is complete (read everything it asked for), until a complete frame
//!   at full scale: the exact paged image (or sooner, where a finer scale's predicted time fits
//!   the target). A still view never goes coarser again, so it cannot loop between two scales.
//!   Its reduced frames read the levels the full-scale frame reads (`"auto"`'s bias less
//!   log2 of the divisor, [`lod_bias_for`]): they ask for the bricks the full image needs, at a
//!   fraction of its cost, so the sharpening frames find them resident.
//!
//! The cost model is one figure, nanoseconds per rendered pixel, a running mean (weight 1/2)
//! of the frames drawn: it overestimates small frames (fixed costs spread over few pixels), which
//! errs on the side of the target.

use crate::scene::Scene;

/// The divisors of each side, finest first.
pub const DIVISORS: [u32; 4] = [1, 2, 4, 8];

/// The coarsest divisor.
pub const COARSEST: u32 = 8;

/// The frame-time target by default, in milliseconds (`VKVOL_VIEW_FRAME_MS` sets another).
pub const DEFAULT_TARGET_MS: f64 = 100.0;

/// The render scale's state (see the module's documentation).
#[derive(Clone, Debug)]
pub struct RenderScale {
    /// The divisor of each side of the render area of the frame last decided.
    pub divisor: u32,
    /// The frame-time target, in milliseconds.
    pub target_ms: f64,
    /// Nanoseconds per rendered pixel, from the frames measured so far.
    ns_per_pixel: Option<f64>,
    /// The view (the full-size scene) of the frame last decided, and of the frame last measured.
    decided: Option<Scene>,
    drawn: Option<Scene>,
    /// The frame last measured, at `divisor`, was complete.
    complete: bool,
}

impl Default for RenderScale {
    fn default() -> Self {
        RenderScale::new(DEFAULT_TARGET_MS)
    }
}

/// The `"auto"` bias that makes a frame at `divisor` read the levels of the full-scale frame
/// (SPEC §8: a pixel `divisor` times wider is log2(`divisor`) levels coarser), from `bias`.
pub fn lod_bias_for(bias: i32, divisor: u32) -> i32 {
    (bias - divisor.max(1).trailing_zeros() as i32).max(-64)
}

/// The side `side` divided by `divisor`, rounded up (at least 1).
pub fn scaled(side: u32, divisor: u32) -> u32 {
    side.div_ceil(divisor.max(1)).max(1)
}

impl RenderScale {
    /// Full scale, nothing measured, aiming at `target_ms` per frame.
    pub fn new(target_ms: f64) -> RenderScale {
        RenderScale {
            divisor: 1,
            target_ms,
            ns_per_pixel: None,
            decided: None,
            drawn: None,
            complete: false,
        }
    }

    /// The target from `VKVOL_VIEW_FRAME_MS` (milliseconds, over 0), else the default.
    pub fn from_env() -> RenderScale {
        let target = std::env::var("VKVOL_VIEW_FRAME_MS")
            .ok()
            .and_then(|v| v.trim().parse::<f64>().ok())
            .filter(|t| t.is_finite() && *t > 0.0)
            .unwrap_or(DEFAULT_TARGET_MS);
        RenderScale::new(target)
    }

    /// The predicted milliseconds of a frame of `pixels`, once a frame was measured.
    pub fn predicted_ms(&self, pixels: u64) -> Option<f64> {
        self.ns_per_pixel.map(|c| c * pixels as f64 * 1e-6)
    }

    /// The smallest divisor whose frame of a `width` x `height` area is predicted to fit the
    /// target; the coarsest when none does or nothing was measured yet.
    pub fn fitting(&self, width: u32, height: u32) -> u32 {
        DIVISORS
            .into_iter()
            .find(|&d| {
                let pixels = u64::from(scaled(width, d)) * u64::from(scaled(height, d));
                self.predicted_ms(pixels)
                    .is_some_and(|ms| ms <= self.target_ms)
            })
            .unwrap_or(COARSEST)
    }

    /// Decides the divisor of the next frame of `view` (the full-size scene): `moving` while
    /// the view is dragged or zoomed, `progressive` where a still view is streamed and
    /// sharpens (else a still view is drawn at full scale at once). A still view whose last
    /// frame (drawn while it moved, or still) was complete at a reduced scale sharpens; a view
    /// not drawn yet starts where its cost fits.
    pub fn decide(&mut self, view: &Scene, moving: bool, progressive: bool) -> u32 {
        let (w, h) = (view.camera.width, view.camera.height);
        if moving {
            self.divisor = self.fitting(w, h);
        } else if !progressive {
            self.divisor = 1;
        } else if self.drawn.as_ref() != Some(view) {
            self.complete = false;
            self.divisor = self.fitting(w, h);
        } else if self.complete && self.divisor > 1 {
            self.complete = false;
            self.divisor /= 2;
        } else {
            // Sharper where that fits the target too; never coarser.
            self.divisor = self.divisor.min(self.fitting(w, h));
        }
        if self.decided.as_ref() != Some(view) {
            self.decided = Some(view.clone());
        }
        self.divisor
    }

    /// Full scale for the still `view` from now on (a screenshot's frame).
    pub fn full(&mut self, view: &Scene) {
        self.decided = Some(view.clone());
        self.complete = false;
        self.divisor = 1;
    }

    /// Whether the last frame was complete at a reduced scale: the next frame of a still view
    /// sharpens (the caller asks for it).
    pub fn sharpens_next(&self) -> bool {
        self.complete && self.divisor > 1
    }

    /// Takes a frame of `pixels` that took `ms`, and whether it was complete (read all it
    /// asked for; always true for a frame drawn whole).
    pub fn measured(&mut self, ms: f64, pixels: u64, complete: bool) {
        if pixels > 0 && ms.is_finite() && ms >= 0.0 {
            let ns = ms * 1e6 / pixels as f64;
            self.ns_per_pixel = Some(self.ns_per_pixel.map_or(ns, |c| 0.5 * c + 0.5 * ns));
        }
        self.complete = complete;
        if self.drawn != self.decided {
            self.drawn = self.decided.clone();
        }
    }

    /// The overlay's and the log's name of the divisor: `1`, `1/2`, `1/4`, `1/8`.
    pub fn describe(divisor: u32) -> String {
        if divisor <= 1 {
            "1".into()
        } else {
            format!("1/{divisor}")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view(w: u32, h: u32) -> Scene {
        let mut s = Scene::default();
        s.camera.width = w;
        s.camera.height = h;
        s
    }

    #[test]
    fn a_streamed_still_view_starts_coarsest_and_sharpens_on_each_complete_frame() {
        let mut s = RenderScale::new(100.0);
        let v = view(512, 512);
        assert_eq!(
            s.decide(&v, false, true),
            8,
            "nothing measured: the smallest frame"
        );
        // 64 x 64 in 40 ms: 9.8 us a pixel, so 1/4 (16384 px, 160 ms) would not fit.
        s.measured(40.0, 64 * 64, false);
        assert_eq!(s.decide(&v, false, true), 8, "not complete: stays");
        assert!(!s.sharpens_next());
        s.measured(40.0, 64 * 64, true);
        assert!(s.sharpens_next());
        assert_eq!(
            s.decide(&v, false, true),
            4,
            "complete: sharpens past the target"
        );
        s.measured(400.0, 128 * 128, true);
        assert_eq!(s.decide(&v, false, true), 2);
        s.measured(900.0, 256 * 256, false);
        assert_eq!(
            s.decide(&v, false, true),
            2,
            "a slow frame never coarsens a still view"
        );
        s.measured(900.0, 256 * 256, true);
        assert_eq!(s.decide(&v, false, true), 1);
        s.measured(2000.0, 512 * 512, true);
        assert!(!s.sharpens_next(), "full scale: done");
        assert_eq!(s.decide(&v, false, true), 1);
    }

    #[test]
    fn moving_fits_the_target_and_a_still_unstreamed_view_is_full_scale() {
        let mut s = RenderScale::new(100.0);
        let v = view(512, 512);
        // 1 us a pixel: 262 ms at full scale, 65 ms at 1/2.
        s.measured(262.144, 512 * 512, true);
        assert_eq!(s.decide(&v, true, false), 2);
        s.measured(10.0, 512 * 512, true);
        assert_eq!(
            s.decide(&v, true, true),
            2,
            "the running mean: 136 ms at full scale"
        );
        s.measured(10.0, 512 * 512, true);
        assert_eq!(
            s.decide(&v, true, true),
            1,
            "cheap frames move at full scale"
        );
        assert_eq!(s.decide(&v, false, false), 1);
        // A still streamed view not drawn yet starts where its cost fits.
        s.measured(50_000.0, 512 * 512, false);
        assert_eq!(s.decide(&view(512, 511), false, true), 8);
    }

    #[test]
    fn a_streamed_view_complete_while_it_moved_sharpens_once_still() {
        let mut s = RenderScale::new(100.0);
        let v = view(512, 512);
        s.measured(1000.0, 512 * 512, true);
        assert_eq!(s.decide(&v, true, true), 4, "3.8 us a pixel: 62 ms at 1/4");
        s.measured(60.0, 128 * 128, true);
        // Released: the same view, complete at 1/4, is not drawn again at 1/4.
        assert_eq!(s.decide(&v, false, true), 2);
        assert_eq!(s.decide(&v, false, true), 2, "until a frame is measured");
        s.measured(300.0, 256 * 256, false);
        assert_eq!(s.decide(&v, false, true), 2);
        s.measured(100.0, 256 * 256, true);
        assert_eq!(s.decide(&v, false, true), 1);
    }

    #[test]
    fn scaled_sides_round_up_and_never_vanish() {
        assert_eq!(scaled(512, 8), 64);
        assert_eq!(scaled(513, 8), 65);
        assert_eq!(scaled(3, 8), 1);
        assert_eq!(RenderScale::describe(1), "1");
        assert_eq!(RenderScale::describe(4), "1/4");
        assert_eq!(lod_bias_for(0, 8), -3);
        assert_eq!(lod_bias_for(1, 2), 0);
        assert_eq!(lod_bias_for(-63, 4), -64);
    }
}
