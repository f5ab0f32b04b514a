//! The probes of a still paged view, drawn as streamed frames: those of `render.integral_error`'s
//! choice of step (SPEC §3c, as `vkvol render --paged` chooses it) and of the settled view's
//! error estimate (what `vkvol render --paged --estimate-error` prints). Both searches
//! ([`integral::choose`], [`integral::estimate_at`]) ask for probes one at a time; here they are
//! run again from the start at each redraw over the probes drawn so far, and the first probe
//! not drawn yet is drawn as one streamed frame through the pool (at the view's levels), so
//! that neither ever waits on a read or holds a frame for longer than a probe takes. A probe
//! that reads a brick not yet resident is drawn again once it arrives; a pool that cannot hold
//! the probes' bricks gives up after [`MAX_PROBE_FRAMES`] streamed frames.

use crate::error::{Error, Result};
use crate::policy::integral::{self, Choice, Estimate, Probe, Steps};
use crate::scene::{Scene, steps};

/// Streamed probe frames one view's searches may take before they give up.
pub const MAX_PROBE_FRAMES: u32 = 120;

/// The probes drawn so far for one view.
pub(super) struct StreamedProbes {
    view: Scene,
    /// The complete probes, by the steps they were drawn at.
    drawn: Vec<(Steps, Probe)>,
    /// Streamed probe frames drawn.
    frames: u32,
}

impl StreamedProbes {
    /// No probes yet for `view`.
    pub fn new(view: &Scene) -> StreamedProbes {
        StreamedProbes {
            view: view.clone(),
            drawn: Vec::new(),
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

    /// `integral_error`'s choice of step for the view (a uniform step: a paged volume has no
    /// whole brick tables for per-brick strides), once its probes are in; `None` while one is
    /// still to be drawn. `draw` draws a probe scene as one streamed frame (`None`: it read a
    /// brick not resident yet).
    ///
    /// # Errors
    /// What `draw` returns.
    pub fn choice(
        &mut self,
        draw: impl FnMut(&Scene) -> Result<Option<Probe>>,
    ) -> Result<Option<Choice>> {
        let r = &self.view.render;
        let (e, h0) = (r.integral_error, r.step);
        self.run(draw, |probe| integral::choose(e, h0, false, probe))
    }

    /// The estimated error of the view's image at `step` (its own, or the one its
    /// `integral_error` chose), once its probes are in; as [`StreamedProbes::choice`].
    ///
    /// # Errors
    /// What `draw` returns.
    pub fn estimate(
        &mut self,
        step: f64,
        draw: impl FnMut(&Scene) -> Result<Option<Probe>>,
    ) -> Result<Option<Estimate>> {
        self.run(draw, |probe| integral::estimate_at(step, probe))
    }

    /// Runs `search` over the probes drawn so far; the first it asks for that is not drawn
    /// yet is drawn by `draw` (at most one a call), and while it is incomplete the search
    /// stops there: `None`. Nothing is drawn once the probes gave up.
    fn run<T>(
        &mut self,
        mut draw: impl FnMut(&Scene) -> Result<Option<Probe>>,
        search: impl FnOnce(&mut dyn FnMut(Steps) -> Result<Probe>) -> Result<T>,
    ) -> Result<Option<T>> {
        let (mut pending, mut drew) = (false, false);
        let mut failed = None;
        let size = integral::probe_size(self.view.camera.width, self.view.camera.height);
        let out = search(&mut |s: Steps| {
            if let Some((_, p)) = self.drawn.iter().find(|(d, _)| *d == s) {
                return Ok(p.clone());
            }
            if !drew && !self.gave_up() {
                drew = true;
                self.frames += 1;
                match draw(&steps::probe(&self.view, s, size)) {
                    Ok(Some(p)) => {
                        self.drawn.push((s, p.clone()));
                        return Ok(p);
                    }
                    Ok(None) => {}
                    Err(e) => failed = Some(e),
                }
            }
            // Stops the search: its result is not taken.
            pending = true;
            Err(Error::Viewer("a probe is still streaming".into()))
        });
        if let Some(e) = failed {
            return Err(e);
        }
        if pending {
            return Ok(None);
        }
        out.map(Some)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::Frame;

    /// A probe whose every pixel is `value` (red), as a probe at `step` of a first-order
    /// method would be: the truth 0.2 plus the step.
    fn probe_at(step: f64) -> Probe {
        let value = (0.2 + step) as f32;
        Probe {
            frame: Frame::filled(2, 2, [value, 0.0, 0.0, 1.0]),
            samples: (1.0 / step) as u64,
        }
    }

    fn view() -> Scene {
        let mut view = Scene::builtin_default();
        view.camera.width = 512;
        view.camera.height = 256;
        view.render.step = 0.01;
        view
    }

    #[test]
    fn the_estimate_takes_the_probes_a_search_of_its_own_would_and_draws_again_what_streamed() {
        let mut p = StreamedProbes::new(&view());
        let mut asked = Vec::new();
        // The first draw of each probe reads a brick not resident yet.
        let mut draw = |s: &Scene| {
            asked.push((s.render.step, s.camera.width, s.camera.height));
            let again = asked.iter().filter(|a| a.0 == s.render.step).count() > 1;
            Ok(again.then(|| probe_at(s.render.step)))
        };
        let mut calls = 0;
        let got = loop {
            calls += 1;
            assert!(calls < 20, "the estimate never completes");
            if let Some(e) = p.estimate(0.01, &mut draw).expect("estimate") {
                break e;
            }
        };
        let steps: Vec<f64> = asked.iter().map(|a| a.0).collect();
        assert_eq!(steps, [0.01, 0.01, 0.005, 0.005, 0.0025, 0.0025]);
        assert!(asked.iter().all(|a| (a.1, a.2) == (256, 128)), "{asked:?}");
        let want = integral::estimate_at(0.01, |s| Ok(probe_at(s.step))).expect("estimate");
        assert_eq!(got, want);
        assert_eq!(calls, 6, "one streamed probe frame a call");
    }

    #[test]
    fn the_choice_is_the_one_its_search_makes_on_the_same_probes() {
        let mut scene = view();
        scene.render.integral_error = 1.0 / 255.0;
        let mut p = StreamedProbes::new(&scene);
        let mut draw = |s: &Scene| Ok(Some(probe_at(s.render.step)));
        let got = loop {
            if let Some(c) = p.choice(&mut draw).expect("choice") {
                break c;
            }
        };
        let want =
            integral::choose(1.0 / 255.0, 0.01, false, |s| Ok(probe_at(s.step))).expect("choice");
        assert_eq!(got.step, want.step);
        assert_eq!(got.estimate, want.estimate);
        assert!(
            got.step < 0.01,
            "a first-order error of 0.01 is over 1/255: {got:?}"
        );
    }

    #[test]
    fn a_pool_that_never_completes_a_probe_gives_up_and_errors_pass_through() {
        let mut p = StreamedProbes::new(&view());
        for _ in 0..MAX_PROBE_FRAMES {
            assert_eq!(p.estimate(0.01, |_| Ok(None)).expect("estimate"), None);
        }
        assert!(p.gave_up());
        let mut drew = false;
        let none = p.estimate(0.01, |_| {
            drew = true;
            Ok(None)
        });
        assert_eq!(none.expect("estimate"), None);
        assert!(!drew, "nothing is drawn once the probes gave up");
        let mut q = StreamedProbes::new(&view());
        let e = q.estimate(0.01, |_| Err(Error::Viewer("lost".into())));
        assert!(e.is_err());
        let mut other = view();
        other.camera.eye[0] += 0.5;
        assert!(q.is_of(&view()) && !q.is_of(&other));
    }
}
