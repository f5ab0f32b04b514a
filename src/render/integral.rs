//! Steps against the integral on the GPU (SPEC §3c): the renderer draws the probes that
//! [`policy::integral`](crate::policy::integral) asks for, in its probe target, and keeps the
//! choice for the last scene it was made for. Owns nothing but that choice.

use super::dispatch::{Finish, no_target, same_but_camera};
use super::paged_frame::no_paged;
use super::params::FLAG_COUNT;
use super::skipping::AdaptivePolicy;
use super::{OutputFormat, PagedMode, Pass, Renderer};
use crate::error::Result;
use crate::policy::integral::{self, Choice, Estimate, Probe, Steps};
use crate::scene::{Scene, steps};

/// Passes a paged probe may take to complete (each loads what the last one missed; a probe reads
/// the bricks of a frame at its level choice, far fewer than a pool of them).
const PROBE_PASSES: u32 = 10_000;

impl Renderer {
    /// The step `scene`'s `render.integral_error` takes, on probes this renderer draws (once
    /// per scene and camera; while the view moves, once per scene); `None` where it asks for
    /// none.
    ///
    /// # Errors
    /// As [`Renderer::render`].
    pub fn integral_choice(&mut self, scene: &Scene) -> Result<Option<Choice>> {
        if !steps::integral_applies(scene) {
            return Ok(None);
        }
        // A moving view keeps the choice of the scene it moves from.
        if let Some((last, choice)) = &self.integral_choice
            && (last == scene || (self.view_moving && same_but_camera(last, scene)))
        {
            return Ok(Some(*choice));
        }
        let pass = Pass::for_scene(scene);
        let size = integral::probe_size(scene.camera.width, scene.camera.height);
        let r = &scene.render;
        let bricks = steps::regions_apply(scene);
        let choice = integral::choose(r.integral_error, r.step, bricks, |s| {
            self.probe(&steps::probe(scene, s, size), pass)
        })?;
        self.integral_choice = Some((scene.clone(), choice));
        Ok(Some(choice))
    }

    /// The last choice `render.integral_error` made here, and the scene it was made for.
    pub fn last_integral_choice(&self) -> Option<(&Scene, Choice)> {
        self.integral_choice.as_ref().map(|(s, c)| (s, *c))
    }

    /// The step `scene`'s `render.integral_error` takes over the paged volume: SPEC §3c's
    /// uniform step, chosen by the same search on probes drawn through the pool (exact paged
    /// images of the levels the scene's frame reads), once per scene and paged volume; `None` where it
    /// asks for none. No per-brick strides: they walk the whole volume's brick tables, which a
    /// paged volume does not have.
    ///
    /// # Errors
    /// As [`Renderer::render_paged`]; without a paged volume, `Error::Scene`.
    pub fn paged_integral_choice(&mut self, scene: &Scene) -> Result<Option<Choice>> {
        if !steps::integral_applies(scene) {
            return Ok(None);
        }
        let paged = self.paged.as_ref().ok_or_else(no_paged)?;
        if let Some((last, choice)) = &paged.integral
            && last == scene
        {
            return Ok(Some(*choice));
        }
        let size = integral::probe_size(scene.camera.width, scene.camera.height);
        let r = &scene.render;
        let choice = integral::choose(r.integral_error, r.step, false, |s| {
            self.paged_probe(&steps::probe(scene, s, size), scene.camera.height)
        })?;
        if let Some(paged) = self.paged.as_mut() {
            paged.integral = Some((scene.clone(), choice));
        }
        Ok(Some(choice))
    }

    /// One probe of the paged volume: the exact image of `scene` in the probe target, at the
    /// levels of the frame `frame_height` pixels high that it probes.
    fn paged_probe(&mut self, scene: &Scene, frame_height: u32) -> Result<Probe> {
        let out = self.as_paged_probe(frame_height, |r| {
            r.render_paged(
                scene,
                OutputFormat::Rgba32f,
                PagedMode::Exact {
                    max_passes: PROBE_PASSES,
                },
            )
        })?;
        Ok(Probe {
            frame: out.rendered.frame,
            samples: out.rendered.samples,
        })
    }

    /// Runs `f` drawing into the probe target at the levels of a frame `frame_height` pixels
    /// high (a paged probe), then restores the target.
    pub(super) fn as_paged_probe<T>(
        &mut self,
        frame_height: u32,
        f: impl FnOnce(&mut Renderer) -> T,
    ) -> T {
        self.swap_probe_target();
        self.probe_lod_height = Some(frame_height);
        let out = f(self);
        self.probe_lod_height = None;
        self.swap_probe_target();
        out
    }

    /// The estimated error against the integral of `scene`'s image at its own step, or at the
    /// step `integral_error` chose (`policy::integral::estimate_at`, on this renderer's
    /// probes).
    ///
    /// # Errors
    /// As [`Renderer::render`].
    pub fn estimate_error(&mut self, scene: &Scene) -> Result<Estimate> {
        if let Some(choice) = self.integral_choice(scene)? {
            return Ok(choice.estimate);
        }
        let pass = Pass::for_scene(scene);
        let size = integral::probe_size(scene.camera.width, scene.camera.height);
        integral::estimate_at(scene.render.step, |s| {
            self.probe(&steps::probe(scene, s, size), pass)
        })
    }

    /// [`Renderer::estimate_error`] over the paged volume: the same Richardson estimate, on
    /// probes drawn through the pool (or the estimate `integral_error`'s choice made there).
    ///
    /// # Errors
    /// As [`Renderer::render_paged`]; without a paged volume, `Error::Scene`.
    pub fn paged_estimate_error(&mut self, scene: &Scene) -> Result<Estimate> {
        if let Some(choice) = self.paged_integral_choice(scene)? {
            return Ok(choice.estimate);
        }
        let size = integral::probe_size(scene.camera.width, scene.camera.height);
        integral::estimate_at(scene.render.step, |s| {
            self.paged_probe(&steps::probe(scene, s, size), scene.camera.height)
        })
    }

    /// The scene a frame of `scene` draws where it asks for steps against the integral: the
    /// chosen lattice, with the chosen per-brick threshold (drawn with the per-brick walk on,
    /// [`Renderer::per_brick`]).
    pub(super) fn integral_scene(&mut self, scene: &Scene) -> Result<Option<Scene>> {
        Ok(self.integral_choice(scene)?.map(|c| {
            steps::with_steps(
                scene,
                Steps {
                    step: c.step,
                    threshold: c.threshold,
                },
            )
        }))
    }

    /// Runs `f` with the per-brick walk on wherever a DVR scene sets `adaptive_error` (SPEC
    /// §3b's scheme itself, as `integral_error`'s probes judged it), then restores the policy.
    pub(super) fn per_brick<T>(&mut self, f: impl FnOnce(&mut Renderer) -> T) -> T {
        let policy = std::mem::replace(&mut self.adaptive_policy, AdaptivePolicy::Always);
        let out = f(self);
        self.adaptive_policy = policy;
        out
    }

    /// One probe: `scene` with `pass` in the probe target, read back as RGBA32F with its
    /// sample count.
    fn probe(&mut self, scene: &Scene, pass: Pass) -> Result<Probe> {
        self.swap_probe_target();
        let probe = self.per_brick(|r| {
            let prepared = r.prepare(scene, pass, OutputFormat::Rgba32f, FLAG_COUNT)?;
            r.run(&prepared, Finish::ReadBack)?;
            let target = r.target.as_ref().ok_or_else(no_target)?;
            Ok(Probe {
                frame: target.frame()?,
                samples: target.samples()?,
            })
        });
        self.swap_probe_target();
        probe
    }
}
