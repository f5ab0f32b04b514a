//! The viewer's side of progressive refinement ([`super::refine`]): the frame step that draws
//! the next frame of the still view's mean, and asks for the settled frame's error estimate.

use std::time::{Duration, Instant};

use winit::event_loop::ActiveEventLoop;

use super::app::App;
use super::input::Wait;
use super::refine::frame_scene;
use super::script::{Command, append_line};
use crate::error::{Error, Result};
use crate::scene::Scene;

/// How long `settle` and `estimate` wait.
const SETTLE_TIMEOUT: Duration = Duration::from_secs(120);

impl App {
    /// Whether this frame refines: refinement is on, the view is still, and it is drawn at
    /// full scale ([`super::scale`]).
    pub(super) fn refines(&self) -> bool {
        self.options.refine && !self.interacting() && self.scale.divisor == 1
    }

    /// Draws the next frame of the refinement of `wanted` (the still view), after taking the
    /// change the previous one made; nothing once the mean has settled. Scene errors are shown
    /// in the overlay, as [`App::render_if_needed`] does.
    ///
    /// # Errors
    /// Device errors.
    pub(super) fn refine_frame(&mut self, wanted: Scene) -> Result<()> {
        let Some(r) = self.running.as_mut() else {
            return Ok(());
        };
        if self.refine.is_of(&wanted)
            && let Some((index, change)) = r.gpu.accumulated_change()?
        {
            self.refine.measured_frame(index, change);
        }
        if self.refine.is_of(&wanted) && self.failed.is_some() {
            return Ok(());
        }
        if let Err(e) = wanted.validate() {
            self.panel.error = Some(e.to_string());
            self.failed = Some(e.to_string());
            self.refine.clear();
            self.shown = Some(wanted);
            return Ok(());
        }
        let Some(index) = self.refine.next(&wanted) else {
            // Settled: the error estimate, once, on its own thread.
            self.estimator.poll();
            if let Some(v) = &self.volume {
                self.estimator.request(&wanted, v);
            }
            let mut text = self.refine.describe();
            match self.estimator.describe(&wanted) {
                Some(e) => text = format!("{text}\n{e}"),
                None if self.estimator.busy() => text.push_str("\nestimating the error ..."),
                None => {}
            }
            self.panel.figures.refine = Some(text);
            return Ok(());
        };
        let frame = frame_scene(&wanted);
        // The first frame counts its samples, as the settled frame does without refinement.
        let count = index == 0 && wanted == self.scene;
        let rendered = r.gpu.render_accumulated(&frame, index, count);
        self.took_render(rendered, &frame, &wanted, count)?;
        self.panel.figures.refine = Some(self.refine.describe());
        self.shown = Some(wanted);
        Ok(())
    }

    /// Asks for the next frame while the mean is still refining (`about_to_wait`), or once
    /// when an `estimated` error arrived (to show it).
    pub(super) fn keep_refining(&self, estimated: bool) {
        if (estimated || self.refine.refining())
            && self.failed.is_none()
            && let Some(r) = &self.running
        {
            r.window.request_redraw();
        }
    }

    /// The script's refinement commands (`refine-cap`, `settle`, `estimate`, `refine-status`).
    ///
    /// # Errors
    /// [`Error::Viewer`] for `settle` and `estimate` without refinement; I/O errors.
    pub(super) fn refine_command(&mut self, command: Command) -> Result<()> {
        let off = |what: &str| {
            Error::Viewer(format!(
                "{what}: progressive refinement is off (add --refine)"
            ))
        };
        match command {
            Command::RefineCap(n) => self.refine.cap = Some(n),
            Command::Settle | Command::Estimate(_) if !self.options.refine => {
                let what = if command == Command::Settle {
                    "settle"
                } else {
                    "estimate"
                };
                return Err(off(what));
            }
            Command::Settle => {
                self.wait = Wait::Settled(Instant::now() + SETTLE_TIMEOUT);
                self.redraw();
            }
            Command::Estimate(path) => {
                self.soak.estimate_file = Some(path);
                self.wait = Wait::Estimated(Instant::now() + SETTLE_TIMEOUT);
                self.redraw();
            }
            Command::RefineStatus(path) => {
                let r = &self.refine;
                let line = serde_json::json!({
                    "frames": r.measured,
                    "submitted": r.frames,
                    "settled": r.settled.map(|s| format!("{s:?}")),
                    "change": r.change,
                    "presented": self.soak.presented,
                });
                append_line(&path, &line.to_string())?;
            }
            _ => {}
        }
        Ok(())
    }

    /// Whether the script still waits for `settle` or `estimate` (it fails past the deadline);
    /// a finished `estimate` writes its line.
    pub(super) fn refine_waiting(&mut self, event_loop: &ActiveEventLoop) -> bool {
        let (done, deadline, what) = match self.wait {
            Wait::Settled(d) => (
                self.refine.settled.is_some() || self.failed.is_some(),
                d,
                "settle: not settled in time",
            ),
            Wait::Estimated(d) => (
                self.estimator.of(&self.scene).is_some(),
                d,
                "estimate: no error estimate in time",
            ),
            _ => return false,
        };
        if matches!(self.wait, Wait::Estimated(_)) && self.probes_gave_up(&self.scene) {
            let e = "estimate: the paged view's probes read bricks the pool could not hold";
            self.fail(event_loop, Error::Viewer(e.into()));
            return true;
        }
        if !done {
            if Instant::now() > deadline {
                let e = format!("{what} ({})", self.refine.describe());
                self.fail(event_loop, Error::Viewer(e));
            }
            return true;
        }
        let estimated = matches!(self.wait, Wait::Estimated(_));
        self.wait = Wait::None;
        if estimated && let Err(e) = self.write_estimate() {
            self.fail(event_loop, e);
            return true;
        }
        false
    }

    /// Appends the settled view's error estimate to the `estimate` command's file.
    fn write_estimate(&mut self) -> Result<()> {
        let (Some(path), Some(e)) = (
            self.soak.estimate_file.take(),
            self.estimator.of(&self.scene),
        ) else {
            return Ok(());
        };
        let line = serde_json::json!({
            "rmse_levels": e.rmse * 255.0,
            "p99_levels": e.p99 * 255.0,
            "order": e.order,
        });
        append_line(&path, &line.to_string())
    }
}
