//! The settled paged view's error estimate against the integral: what `vkvol render
//! --estimate-error` prints for a paged volume (Richardson on probes at steps h, h/2 and h/4,
//! drawn through the pool at the view's levels). The viewer draws the probes as streamed
//! frames, one a redraw, so that the estimate never waits on a read and never holds a frame
//! for longer than a probe takes. A probe that reads a brick not yet resident is drawn again
//! once it arrives; a pool that cannot hold the probes' bricks gives up after
//! [`MAX_PROBE_FRAMES`] streamed frames.

use crate::frame::Frame;
use crate::policy::integral::{self, Estimate, Probe, Steps};
use crate::scene::{Scene, steps};

/// Streamed probe frames one view's estimate may take before it gives up.
pub const MAX_PROBE_FRAMES: u32 = 60;

/// The probes drawn so far for one view.
pub(super) struct StreamedEstimate {
    view: Scene,
    /// The complete probes, in [`integral::estimate_steps`]' order.
    probes: Vec<Frame>,
    /// Streamed probe frames drawn.
    frames: u32,
}

impl StreamedEstimate {
    /// No probes yet for `view`.
    pub fn new(view: &Scene) -> StreamedEstimate {
        StreamedEstimate {
            view: view.clone(),
            probes: Vec::new(),
            frames: 0,
        }
    }

    /// Whether these are `view`'s probes.
    pub fn is_of(&self, view: &Scene) -> bool {
        self.view == *view
    }

    /// Whether the pool did not let the probes complete in [`MAX_PROBE_FRAMES`] frames.
    pub fn gave_up(&self) -> bool {
        self.frames >= MAX_PROBE_FRAMES
    }

    /// The scene of the next probe to draw (the view at its step, size and levels), or `None`
    /// once every probe is drawn or the estimate gave up.
    pub fn next_probe(&self) -> Option<Scene> {
        let step = integral::estimate_steps(self.view.render.step)
            .get(self.probes.len())
            .copied()?;
        if self.gave_up() {
            return None;
        }
        let c = &self.view.camera;
        let size = integral::probe_size(c.width, c.height);
        Some(steps::probe(&self.view, Steps::uniform(step), size))
    }

    /// Takes one streamed frame of the next probe (`Some` where it read every brick it
    /// wanted); returns the estimate once the last probe is in.
    pub fn took(&mut self, probe: Option<Probe>) -> Option<Estimate> {
        self.frames += 1;
        self.probes.extend(probe.map(|p| p.frame));
        match self.probes.as_slice() {
            [h, half, quarter] => Some(integral::estimate_from([h, half, quarter])),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn probe(value: f32) -> Option<Probe> {
        Some(Probe {
            frame: Frame::filled(2, 2, [value, 0.0, 0.0, 1.0]),
            samples: 1,
        })
    }

    #[test]
    fn probes_follow_the_estimate_steps_and_incomplete_ones_are_drawn_again() {
        let mut view = Scene::builtin_default();
        view.camera.width = 512;
        view.camera.height = 256;
        view.render.step = 0.01;
        let mut e = StreamedEstimate::new(&view);
        let first = e.next_probe().expect("a probe");
        assert_eq!(first.render.step, 0.01);
        assert_eq!((first.camera.width, first.camera.height), (256, 128));
        assert_eq!(e.took(None), None, "an incomplete probe is drawn again");
        assert_eq!(e.next_probe().expect("again").render.step, 0.01);
        assert_eq!(e.took(probe(0.5)), None);
        assert_eq!(e.next_probe().expect("half").render.step, 0.005);
        assert_eq!(e.took(probe(0.3)), None);
        assert_eq!(e.next_probe().expect("quarter").render.step, 0.0025);
        // What `vkvol render --estimate-error` computes from the same three frames.
        let got = e.took(probe(0.2)).expect("the estimate");
        let want = integral::estimate_from([
            &probe(0.5).unwrap().frame,
            &probe(0.3).unwrap().frame,
            &probe(0.2).unwrap().frame,
        ]);
        assert_eq!(got, want);
        assert!(got.rmse > 0.0);
        assert_eq!(e.next_probe(), None, "all three drawn");
    }

    #[test]
    fn a_pool_that_never_completes_a_probe_gives_up() {
        let view = Scene::builtin_default();
        let mut e = StreamedEstimate::new(&view);
        for _ in 0..MAX_PROBE_FRAMES {
            assert!(e.next_probe().is_some());
            assert_eq!(e.took(None), None);
        }
        assert!(e.gave_up());
        assert_eq!(e.next_probe(), None);
        let mut other = view.clone();
        other.camera.eye[0] += 0.5;
        assert!(e.is_of(&view) && !e.is_of(&other));
    }
}
