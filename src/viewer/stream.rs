//! The viewer's paged volumes (SPEC §8): a volume that must be paged (decided from its header
//! against the device and the budgets, as `vkvol render` does), or any with `--paged` or
//! `render.lod` other than 0, opens as a level pyramid on a background thread and is drawn
//! through the brick pool by [`crate::render::Streamer`] frames, which never wait on a read.
//!
//! The viewer draws again when a read finishes (the streamer's wake), when bricks are ready
//! past a frame's upload budget, or when the view was coarsened; a complete image of a still
//! view draws nothing more, so it idles at zero CPU as the unpaged viewer does. The overlay's
//! "Streaming" lines are [`figures`].

use std::path::PathBuf;
use std::sync::mpsc::{Receiver, channel};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use egui::{Color32, RichText, Ui};
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoopProxy};

use super::app::{App, UserEvent};
use super::loader::volume_key;
use super::stream_probes::{MAX_PROBE_FRAMES, StreamedProbes};
use crate::error::{Error, Result};
use crate::open::paging_asked;
use crate::policy::integral::{Choice, Probe};
use crate::render::{PAGED_BYTES_PER_PIXEL, PoolBudget, StreamOptions, StreamStats, Streamer};
use crate::scene::{Scene, steps};
use crate::volume::Volume;
use crate::volume::bricks::{BrickSource, MemoryPyramid};
use crate::volume::budget::{self, Budgets};
use crate::volume::pyramid::{Pyramid, PyramidOptions, default_cache_dir};

/// The paging flags of `vkvol view` (those of `vkvol render`).
#[derive(Clone, Debug, Default)]
pub struct PagingOptions {
    /// Page the volume even where it fits whole.
    pub paged: bool,
    /// MiB for the brick pool and its tables (else the environment, else half the device).
    pub gpu_mib: Option<u64>,
    /// MiB of host memory for bricks and levels (else the environment, else half of RAM).
    pub host_mib: Option<u64>,
    /// Where built levels are cached (else the user's cache folder).
    pub cache_dir: Option<PathBuf>,
}

/// What a paged open gives back: the pyramid and why the volume is paged.
type Opening = Result<(Arc<dyn BrickSource>, String)>;

/// The viewer's streaming state.
pub(super) struct Stream {
    wake: Arc<dyn Fn(UserEvent) + Send + Sync>,
    /// An open under way: the volume's key and its result's channel.
    opening: Option<(String, Receiver<Opening>)>,
    /// The first request came before the window (and the device) existed.
    pub deferred: bool,
    /// The paged volume on the GPU: its key and streamer.
    active: Option<(String, Streamer)>,
    /// The last frame read everything it wanted.
    complete: bool,
    /// Print a line per streamed frame (`VKVOL_STREAM_LOG=1`).
    log: bool,
    started: Instant,
    frames: u64,
    /// The budgets in bytes, for the overlay.
    gpu_budget: u64,
    /// Pixels whose ray state (the request words and state of
    /// [`PAGED_BYTES_PER_PIXEL`]) the GPU budget holds beside the pool (0: no paged volume).
    reserved_pixels: u64,
    /// The render size the reservation last capped a frame to, if it did.
    capped: Option<(u32, u32)>,
    /// The view whose refinement restarted (a jittered frame read a brick not resident), and
    /// how many times: past [`MAX_REFINE_RESTARTS`] it is left unrefined, so that a pool
    /// with no room for the jittered samples' bricks cannot keep the viewer busy.
    refine_restarts: Option<(Scene, u32)>,
    /// The still view's probes (`integral_error`'s choice, the settled view's error estimate)
    /// while they stream.
    probes: Option<StreamedProbes>,
    /// The last view `integral_error` chose a step for, and the choice: its frames draw at that
    /// step, and so do those of a view that differs from it in its camera only, while no choice
    /// of their own is made (a moving view keeps the step of the view it moves from).
    choice: Option<(Scene, Choice)>,
}

/// Restarts of one view's refinement before it is left as its streamed frame.
const MAX_REFINE_RESTARTS: u32 = 3;

impl Stream {
    /// Streaming state waking the event loop through `proxy`.
    pub fn new(proxy: Arc<Mutex<EventLoopProxy<UserEvent>>>, started: Instant) -> Stream {
        Stream {
            wake: Arc::new(move |event| {
                // A closed event loop cannot be woken: the viewer is exiting anyway.
                let proxy = proxy.lock().unwrap_or_else(|e| e.into_inner());
                let _ = proxy.send_event(event);
            }),
            opening: None,
            deferred: false,
            active: None,
            complete: false,
            log: std::env::var_os("VKVOL_STREAM_LOG").is_some_and(|v| v == "1"),
            started,
            frames: 0,
            gpu_budget: 0,
            reserved_pixels: 0,
            capped: None,
            refine_restarts: None,
            probes: None,
            choice: None,
        }
    }
}

impl App {
    fn paging_budgets(&self, device_bytes: u64) -> Result<Budgets> {
        let p = &self.options.paging;
        Budgets::resolve(p.gpu_mib, p.host_mib, device_bytes / 2)
    }

    /// Opens the scene's volume paged on a background thread when it must be paged or paging
    /// is asked for; returns whether it did (else the whole-volume loader takes it). Before
    /// the device exists, the request waits for it (`deferred`).
    pub(super) fn request_paged(&mut self) -> bool {
        let Some(r) = self.running.as_ref() else {
            self.stream.deferred = true;
            return true;
        };
        let Ok(desc) = crate::open::paged_desc(&self.scene) else {
            return self.request_paged_from_memory();
        };
        let info = &r.gpu.device().info;
        let (max_dim, device_bytes) = (info.max_image_dimension_3d, info.device_local_bytes);
        let opened = self.paging_budgets(device_bytes).and_then(|budgets| {
            let decision = budget::would_page(&desc, max_dim, &budgets)?;
            let reason = if decision.paged() {
                decision.reasons.join("; ")
            } else if let Some(asked) = paging_asked(&self.scene, self.options.paging.paged) {
                asked.to_string()
            } else {
                return Ok(None);
            };
            Ok(Some((budgets, reason)))
        });
        let (budgets, reason) = match opened {
            Ok(Some(b)) => b,
            Ok(None) => return false,
            Err(e) => {
                self.panel.error = Some(e.to_string());
                return true;
            }
        };
        let cache_dir = self
            .options
            .paging
            .cache_dir
            .clone()
            .or_else(default_cache_dir);
        let scene = self.scene.clone();
        self.open_paged(move || {
            let cache_dir = cache_dir.ok_or_else(|| {
                Error::Viewer(
                    "no cache folder: neither XDG_CACHE_HOME nor HOME is set; give --cache-dir"
                        .into(),
                )
            })?;
            let opened = crate::open::open_paged_source(&scene, budgets.host_bytes)?;
            let options = PyramidOptions {
                cache_dir,
                host_budget: budgets.host_bytes,
            };
            let pyramid =
                Pyramid::open(opened.source, &opened.identity, &options, &mut |_, _, _| {})?;
            Ok((Arc::new(pyramid) as Arc<dyn BrickSource>, reason))
        });
        true
    }

    /// Where paging is asked for (`--paged`, `render.lod`) and the volume's format is read only
    /// whole (PVM, DICOM, a compressed file): loads it whole on a background thread and pages
    /// it from memory, as `vkvol render` does; returns whether it did.
    fn request_paged_from_memory(&mut self) -> bool {
        let Some(reason) = paging_asked(&self.scene, self.options.paging.paged) else {
            return false;
        };
        let scene = self.scene.clone();
        let name = volume_key(&scene).trim_start_matches("file ").to_string();
        self.open_paged(move || {
            let volume = crate::load_scene_volume(&scene)?;
            let pyramid = MemoryPyramid::new(name, Arc::new(volume));
            let reason = format!("{reason}; read whole, paged from memory");
            Ok((Arc::new(pyramid) as Arc<dyn BrickSource>, reason))
        });
        true
    }

    /// Pages a volume the loader read whole from memory where it cannot be one texture on this
    /// device within the GPU budget (past the 3D texture limit, or over the budget), as `vkvol
    /// render` does; returns whether it did (else the caller uploads it whole).
    ///
    /// # Errors
    /// The budgets' errors and those of the paged upload.
    pub(super) fn page_loaded(
        &mut self,
        key: String,
        volume: &Arc<Volume>,
        histogram: Vec<u32>,
    ) -> Result<bool> {
        let Some(r) = self.running.as_ref() else {
            return Ok(false);
        };
        let info = &r.gpu.device().info;
        let (max_dim, device_bytes) = (info.max_image_dimension_3d, info.device_local_bytes);
        let budgets = self.paging_budgets(device_bytes)?;
        let reasons =
            budget::device_reasons(volume.dims, volume.gpu_bytes(), max_dim, budgets.gpu_bytes);
        if reasons.is_empty() {
            return Ok(false);
        }
        let name = key.trim_start_matches("file ").to_string();
        let source = Arc::new(MemoryPyramid::new(name, volume.clone()));
        let reason = format!("{}; read whole, paged from memory", reasons.join("; "));
        self.upload_paged(key, Ok((source, reason)))?;
        self.panel.histogram = Some(histogram);
        Ok(true)
    }

    /// Runs `open` on a background thread for the scene's volume, unless it is the one loaded
    /// (then it is shown again); [`App::take_paged`] takes the result.
    fn open_paged(&mut self, open: impl FnOnce() -> Opening + Send + 'static) {
        let key = volume_key(&self.scene);
        if self.loaded_key.as_ref() == Some(&key) {
            self.shown = None;
            return;
        }
        let (tx, rx) = channel();
        let wake = self.stream.wake.clone();
        std::thread::spawn(move || {
            // The receiver is gone only when the viewer closed or another volume was asked for.
            let _ = tx.send(open());
            wake(UserEvent::Loaded);
        });
        self.panel.loading = Some(format!("{} (paged)", key.trim_start_matches("file ")));
        self.stream.opening = Some((key, rx));
    }

    /// Takes a finished paged open: the pool on the GPU within the budget (less the rays'
    /// state for the render area), and its streamer.
    pub(super) fn take_paged(&mut self, event_loop: &ActiveEventLoop) {
        let Some((key, rx)) = self.stream.opening.as_ref() else {
            return;
        };
        let Ok(result) = rx.try_recv() else {
            return;
        };
        let key = key.clone();
        self.stream.opening = None;
        self.panel.loading = None;
        if key != volume_key(&self.scene) {
            return;
        }
        if let Err(e) = self.upload_paged(key, result) {
            self.panel.error = Some(format!("paged loading failed: {e}"));
            if self.headless() {
                self.fail(event_loop, e);
            }
        }
        if let Some(r) = &self.running {
            r.window.request_redraw();
        }
    }

    fn upload_paged(&mut self, key: String, opened: Opening) -> Result<()> {
        let (source, reason) = opened?;
        let (w, h) = self.render_area();
        let Some(device_bytes) = self
            .running
            .as_ref()
            .map(|r| r.gpu.device().info.device_local_bytes)
        else {
            return Ok(());
        };
        let budgets = self.paging_budgets(device_bytes)?;
        let Some(r) = self.running.as_mut() else {
            return Ok(());
        };
        let reserved = ray_state_pixels(budgets.gpu_bytes, w, h);
        let budget = PoolBudget {
            gpu_bytes: budgets
                .gpu_bytes
                .saturating_sub(reserved * PAGED_BYTES_PER_PIXEL),
        };
        self.stream.active = None;
        // The volume held whole before this one is not what the view shows any more.
        self.volume = None;
        r.gpu.upload_paged(source.clone(), budget)?;
        // The full-scale frame's rays, once: every render scale (and a smaller window) reuses
        // them; a window grown past them allocates again, within the reservation.
        r.gpu.reserve_frame_buffers(u64::from(w) * u64::from(h))?;
        let options = StreamOptions::for_host_budget(budgets.host_bytes, source.as_ref());
        let wake = self.stream.wake.clone();
        let streamer = Streamer::new(source, options, Arc::new(move || wake(UserEvent::Bricks)))?;
        eprintln!(
            "vkvol view: paged ({reason}); pool on the GPU at t_ms={:.0}",
            self.stream.started.elapsed().as_secs_f64() * 1e3
        );
        self.stream.gpu_budget = budgets.gpu_bytes;
        self.stream.reserved_pixels = reserved;
        // Another volume's frame costs say nothing of this one's: its first frame is the
        // smallest.
        self.scale = super::scale::RenderScale::new(self.scale.target_ms);
        self.stream.capped = None;
        self.stream.active = Some((key.clone(), streamer));
        self.stream.complete = false;
        self.loaded_key = Some(key);
        self.panel.histogram = None;
        self.panel.error = None;
        self.shown = None;
        Ok(())
    }

    /// Whether the view is complete (`vkvol view --until-complete`): for a streamed volume,
    /// the frame shown is the scene's at full scale and read every brick it wanted; for a
    /// volume held whole, its image is shown.
    pub(super) fn view_complete(&self) -> bool {
        if !self.streaming() {
            return self.shown.is_some() && self.stream.opening.is_none();
        }
        // The full-scale frame: the scene's size, or its cap within the ray-state reservation.
        let full = self
            .stream
            .capped
            .unwrap_or((self.scene.camera.width, self.scene.camera.height));
        self.stream.complete
            && self.scale.divisor == 1
            && self.shown.as_ref().is_some_and(|s| {
                (s.camera.width, s.camera.height) == full && !self.choosing_steps(s)
            })
    }

    /// Whether `integral_error`'s step for the view `s` is still to be chosen (its probes
    /// stream), so that its frame is not yet the one it will draw.
    fn choosing_steps(&self, s: &Scene) -> bool {
        steps::integral_applies(s)
            && !self.stream.choice.as_ref().is_some_and(|(c, _)| c == s)
            && !self.probes_gave_up(s)
            && self.failed.is_none()
    }

    /// Whether the volume on the GPU is the streamed one.
    pub(super) fn streaming(&self) -> bool {
        self.stream
            .active
            .as_ref()
            .is_some_and(|(k, _)| self.loaded_key.as_ref() == Some(k))
    }

    /// One streamed frame when the view changed or the image is not complete; returns false
    /// where the volume is not streamed (the caller renders as usual).
    pub(super) fn render_streamed(&mut self) -> Result<bool> {
        if !self.streaming() {
            return Ok(false);
        }
        let wanted = self.render_scene();
        if self.shown.as_ref() == Some(&wanted) && self.stream.complete {
            // A complete view, still and at full scale: integral_error's step first (the view
            // is drawn again at it), then refinement, as for a volume held whole.
            let still = !self.interacting() && self.scale.divisor == 1;
            let choosing = still && self.choose_streamed(&wanted)?;
            self.panel.figures.integral = self.integral_line(&wanted);
            if !choosing && self.refines() {
                self.refine_streamed(wanted)?;
            }
            return Ok(true);
        }
        self.refine.clear();
        self.panel.figures.refine = None;
        let began = Instant::now();
        let drawn = self.drawn_scene(&wanted);
        self.panel.figures.integral = self.integral_line(&wanted);
        let (Some(r), Some((_, streamer))) = (self.running.as_mut(), self.stream.active.as_mut())
        else {
            return Ok(true);
        };
        match r.gpu.render_stream(&drawn, streamer) {
            Ok(f) => {
                // The streamed frame is marched and waited for here: its wall time is its cost.
                let ms = began.elapsed().as_secs_f64() * 1e3;
                let (w, h) = (wanted.camera.width, wanted.camera.height);
                self.scale
                    .measured(ms, u64::from(w) * u64::from(h), f.complete);
                self.panel.error = None;
                self.failed = None;
                self.panel.figures.render_size = (w, h);
                self.stream.complete = f.complete;
                self.stream.frames += 1;
                if self.stream.log {
                    let s = &f.stats;
                    eprintln!(
                        "vkvol view: stream frame={} t_ms={:.0} frame_ms={ms:.0} render={w}x{h} \
                         scale={} requested={} queued={} resident={} loaded={} coarsen={} \
                         stalled={} complete={} step={}",
                        self.stream.frames,
                        self.stream.started.elapsed().as_secs_f64() * 1e3,
                        super::scale::RenderScale::describe(self.scale.divisor),
                        s.requested,
                        s.queued,
                        s.resident,
                        s.loaded_total,
                        s.coarsen,
                        s.stalled,
                        f.complete,
                        drawn.render.step
                    );
                }
                let mut stats = f.stats;
                stats.host_budget = stats.host_budget.max(1);
                self.panel.figures.stream = Some((stats, self.stream.gpu_budget));
                // Complete at a reduced scale while still: the next frame sharpens; complete
                // at full scale: the next one refines, where refinement is on.
                let refines = f.complete && self.options.refine && self.scale.divisor == 1;
                if f.again || (self.scale.sharpens_next() && self.drag.is_none()) || refines {
                    r.window.request_redraw();
                }
            }
            Err(e @ Error::Scene { .. }) => {
                eprintln!("vkvol view: {e}");
                self.panel.error = Some(e.to_string());
                self.failed = Some(e.to_string());
                self.stream.complete = true;
            }
            Err(e) => return Err(e),
        }
        self.shown = Some(wanted);
        Ok(true)
    }

    /// The next frame of the progressive refinement of `wanted`, a complete streamed view
    /// ([`App::refine_frame`] for a paged volume): a jittered streamed frame added to the mean.
    /// A frame whose jittered samples read a brick not resident yet (drawn from a coarser
    /// level) is not the view's: the mean starts again from the complete view once it is read.
    fn refine_streamed(&mut self, wanted: Scene) -> Result<()> {
        let restarts = match &self.stream.refine_restarts {
            Some((s, n)) if *s == wanted => *n,
            _ => 0,
        };
        if restarts >= MAX_REFINE_RESTARTS {
            return Ok(());
        }
        let Some(r) = self.running.as_mut() else {
            return Ok(());
        };
        if self.refine.is_of(&wanted)
            && let Some((index, change)) = r.gpu.accumulated_change()?
        {
            self.refine.measured_frame(index, change);
        }
        let Some(index) = self.refine.next(&wanted) else {
            // Settled: the error estimate, one probe frame a redraw.
            self.estimate_streamed(&wanted)?;
            let mut text = self.refine.describe();
            match self.estimator.describe(&wanted) {
                Some(e) => text = format!("{text}\n{e}"),
                None if self.probes_gave_up(&wanted) => text.push_str(&format!(
                    "\nno error estimate: its probes read bricks the pool did not hold in \
                     {MAX_PROBE_FRAMES} frames"
                )),
                None => text.push_str("\nestimating the error ..."),
            }
            self.panel.figures.refine = Some(text);
            return Ok(());
        };
        let frame = super::refine::frame_scene(&self.drawn_scene(&wanted));
        let (Some(r), Some((_, streamer))) = (self.running.as_mut(), self.stream.active.as_mut())
        else {
            return Ok(());
        };
        match r.gpu.render_stream_accumulated(&frame, streamer, index) {
            Ok(f) if f.complete => {}
            Ok(_) => {
                self.refine.clear();
                self.stream.complete = false;
                self.stream.refine_restarts = Some((wanted, restarts + 1));
                r.window.request_redraw();
            }
            Err(e @ Error::Scene { .. }) => {
                self.panel.error = Some(e.to_string());
                self.failed = Some(e.to_string());
                self.refine.clear();
            }
            Err(e) => return Err(e),
        }
        self.panel.figures.refine = Some(self.refine.describe());
        Ok(())
    }

    /// The still view `wanted`'s probes: those drawn so far, or none for another view.
    fn take_probes(&mut self, wanted: &Scene) -> StreamedProbes {
        match self.stream.probes.take() {
            Some(p) if p.is_of(wanted) => p,
            _ => StreamedProbes::new(wanted),
        }
    }

    /// Runs `search` over `wanted`'s probes, drawing the next one as a streamed frame
    /// ([`StreamedProbes`]), and asks for the next redraw while it is not done. Scene errors
    /// (a scene a probe cannot draw) are shown in the overlay, as `None`.
    ///
    /// # Errors
    /// Device errors.
    fn probe_streamed<T>(
        &mut self,
        wanted: &Scene,
        search: impl FnOnce(
            &mut StreamedProbes,
            &mut dyn FnMut(&Scene) -> Result<Option<Probe>>,
        ) -> Result<Option<T>>,
    ) -> Result<Option<T>> {
        let mut probes = self.take_probes(wanted);
        let (Some(r), Some((_, streamer))) = (self.running.as_mut(), self.stream.active.as_mut())
        else {
            self.stream.probes = Some(probes);
            return Ok(None);
        };
        let height = wanted.camera.height;
        let out = search(&mut probes, &mut |probe| {
            r.gpu.stream_probe(probe, height, streamer)
        });
        if matches!(out, Ok(None)) && !probes.gave_up() {
            r.window.request_redraw();
        }
        self.stream.probes = Some(probes);
        match out {
            Err(e @ Error::Scene { .. }) => {
                self.panel.error = Some(e.to_string());
                self.failed = Some(e.to_string());
                Ok(None)
            }
            out => out,
        }
    }

    /// The next streamed probe of `integral_error`'s choice for the complete, still view
    /// `wanted`, until it is made (SPEC §3c's uniform step, as `vkvol render --paged` makes
    /// it); true while it draws probes, or once it chose a step other than the one the view
    /// was drawn at (which is then drawn again).
    ///
    /// # Errors
    /// Device errors.
    fn choose_streamed(&mut self, wanted: &Scene) -> Result<bool> {
        if !steps::integral_applies(wanted)
            || self
                .stream
                .choice
                .as_ref()
                .is_some_and(|(s, _)| s == wanted)
        {
            return Ok(false);
        }
        let drawn_at = self.drawn_scene(wanted).render.step;
        let Some(choice) = self.probe_streamed(wanted, |p, draw| p.choice(draw))? else {
            return Ok(
                self.stream.probes.as_ref().is_some_and(|p| !p.gave_up()) && self.failed.is_none()
            );
        };
        self.stream.choice = Some((wanted.clone(), choice));
        if choice.step == drawn_at {
            return Ok(false);
        }
        self.stream.complete = false;
        if let Some(r) = &self.running {
            r.window.request_redraw();
        }
        Ok(true)
    }

    /// The scene a streamed frame of `wanted` draws: at `integral_error`'s chosen step where
    /// one was made for it, or for the view it moves from; else `wanted` (whose paged form
    /// draws `render.step`, and says so, until the choice is made).
    pub(super) fn drawn_scene(&self, wanted: &Scene) -> Scene {
        match &self.stream.choice {
            Some((s, c))
                if steps::integral_applies(wanted)
                    && (s == wanted || crate::render::same_but_camera(s, wanted)) =>
            {
                steps::stepped(wanted, c.step)
            }
            _ => wanted.clone(),
        }
    }

    /// The overlay's line on `integral_error`'s step for the paged view `wanted`, where it asks
    /// for one.
    fn integral_line(&self, wanted: &Scene) -> Option<String> {
        if !steps::integral_applies(wanted) {
            return None;
        }
        let r = &wanted.render;
        let e = r.integral_error * 255.0;
        Some(match &self.stream.choice {
            Some((s, c)) if s == wanted => {
                format!("{}, on paged probes", c.describe(r.integral_error, r.step))
            }
            Some((s, c)) if crate::render::same_but_camera(s, wanted) => format!(
                "{}, the last view's (chosen again once still)",
                c.describe(r.integral_error, r.step)
            ),
            _ if self.probes_gave_up(wanted) => format!(
                "integral_error {e:.2}/255: no step chosen (its probes read bricks the pool did \
                 not hold in {MAX_PROBE_FRAMES} frames); drawn at render.step"
            ),
            _ => format!(
                "integral_error {e:.2}/255: choosing the step on paged probes once the view is \
                 complete and still; drawn at render.step until then"
            ),
        })
    }

    /// The next streamed probe of the settled view `wanted`'s error estimate, until it is in
    /// or gave up: the estimate of its image at the step it is drawn at, or the one
    /// `integral_error`'s choice made.
    ///
    /// # Errors
    /// Device errors.
    fn estimate_streamed(&mut self, wanted: &Scene) -> Result<()> {
        if self.estimator.of(wanted).is_some() {
            return Ok(());
        }
        if let Some((s, c)) = &self.stream.choice
            && s == wanted
        {
            let e = c.estimate;
            self.estimator
                .set(wanted, e, "paged probes, integral_error's choice");
            return Ok(());
        }
        let step = self.drawn_scene(wanted).render.step;
        if let Some(e) = self.probe_streamed(wanted, |p, draw| p.estimate(step, draw))? {
            self.estimator.set(wanted, e, "paged probes");
        }
        Ok(())
    }

    /// Whether the probes of the paged view `scene` gave up (they read bricks the pool did not
    /// hold in [`MAX_PROBE_FRAMES`] frames).
    pub(super) fn probes_gave_up(&self, scene: &Scene) -> bool {
        self.stream
            .probes
            .as_ref()
            .is_some_and(|p| p.is_of(scene) && p.gave_up())
    }

    /// Caps the streamed frame `s` to the pixels whose ray state the GPU budget holds (a window
    /// made larger than the one the volume opened in), keeping its aspect; the overlay and
    /// stderr say so. The blit scales it onto the render area.
    pub(super) fn fit_ray_state(&mut self, s: &mut Scene) {
        let (w, h) = (s.camera.width, s.camera.height);
        let max = self.stream.reserved_pixels;
        let Some((cw, ch)) = capped_size(w, h, max) else {
            self.stream.capped = None;
            self.panel.figures.ray_state_cap = None;
            return;
        };
        s.camera.width = cw;
        s.camera.height = ch;
        let state_mib = |px: u64| px as f64 * PAGED_BYTES_PER_PIXEL as f64 / f64::from(1 << 20);
        let text = format!(
            "a {w}x{h} frame needs {:.1} MiB of ray state, the GPU budget holds {:.1} MiB \
             beside the pool: drawn at {cw}x{ch} and scaled up (a larger --gpu-budget, or \
             opening the volume in this window, draws it whole)",
            state_mib(u64::from(w) * u64::from(h)),
            state_mib(max)
        );
        if self.stream.capped != Some((cw, ch)) {
            eprintln!("vkvol view: {text}");
        }
        self.stream.capped = Some((cw, ch));
        self.panel.figures.ray_state_cap = Some(text);
    }

    /// Whether the image shown is the scene's streamed frame at full scale, capped to the
    /// ray-state reservation ([`App::fit_ray_state`]): what a screenshot of it writes.
    pub(super) fn shows_capped(&self) -> bool {
        let (Some((cw, ch)), Some(shown)) = (self.stream.capped, self.shown.as_ref()) else {
            return false;
        };
        let mut s = self.scene.clone();
        s.camera.width = cw;
        s.camera.height = ch;
        *shown == s
    }

    /// A read finished: draw again (the frame uploads it).
    pub(super) fn bricks_arrived(&mut self) {
        if self.streaming()
            && let Some(r) = &self.running
        {
            r.window.request_redraw();
        }
    }

    /// `flow`, or sooner when the streamed counts change on their own (a read becoming
    /// stalled, a failed brick due again).
    pub(super) fn stream_flow(&mut self, flow: ControlFlow) -> ControlFlow {
        let Some(at) = self
            .stream
            .active
            .as_ref()
            .filter(|_| self.streaming())
            .and_then(|(_, s)| s.next_change())
        else {
            return flow;
        };
        if Instant::now() >= at {
            self.stream.complete = false;
            if let Some(r) = &self.running {
                r.window.request_redraw();
            }
            return flow;
        }
        match flow {
            ControlFlow::WaitUntil(t) if t <= at => flow,
            _ => ControlFlow::WaitUntil(at),
        }
    }
}

/// The pixels of ray state a paged view reserves beside the pool in a GPU budget of
/// `gpu_bytes`, opened in a `w` x `h` render area: the area, or a sixteenth of the budget if
/// that is more (room for a larger window; what it holds past that is capped, see
/// [`capped_size`]).
pub fn ray_state_pixels(gpu_bytes: u64, w: u32, h: u32) -> u64 {
    let area = u64::from(w) * u64::from(h);
    area.max(gpu_bytes / 16 / PAGED_BYTES_PER_PIXEL).max(1)
}

/// A `w` x `h` frame shrunk to at most `max` pixels with its aspect, or `None` when it fits.
pub fn capped_size(w: u32, h: u32, max: u64) -> Option<(u32, u32)> {
    let pixels = u64::from(w) * u64::from(h);
    if max == 0 || pixels <= max {
        return None;
    }
    let k = (max as f64 / pixels as f64).sqrt();
    let mut cw = ((f64::from(w) * k).floor() as u32).max(1);
    let mut ch = ((f64::from(h) * k).floor() as u32).max(1);
    // The square root's rounding: at most a step or two.
    while u64::from(cw) * u64::from(ch) > max && cw.max(ch) > 1 {
        if cw >= ch {
            cw -= 1;
        } else {
            ch -= 1;
        }
    }
    Some((cw, ch))
}

fn mib(bytes: u64) -> String {
    format!("{:.0} MiB", bytes as f64 / f64::from(1 << 20))
}

fn levels(bits: u32) -> String {
    let list: Vec<String> = (0..32)
        .filter(|l| bits & (1 << l) != 0)
        .map(|l| l.to_string())
        .collect();
    if list.is_empty() {
        "-".into()
    } else {
        list.join(",")
    }
}

/// The overlay's streaming lines: bricks resident, requested and loaded per second, the levels
/// in view, GPU and host memory against the budgets, stalled and failed reads, coarsening.
pub fn figures(ui: &mut Ui, stats: &StreamStats, gpu_budget: u64) {
    ui.label(format!(
        "bricks: {} of {} resident ({} pinned), {} requested, {} queued, {:.0}/s loaded",
        stats.resident,
        stats.slots,
        stats.pinned,
        stats.requested,
        stats.queued,
        stats.loaded_per_second
    ));
    ui.label(format!(
        "levels read {}, asked {}",
        levels(stats.levels_read),
        levels(stats.levels_asked)
    ));
    ui.label(format!(
        "GPU {} of {}, host bricks {} (peak {}) of {}",
        mib(stats.gpu_bytes),
        mib(gpu_budget),
        mib(stats.host_bytes),
        mib(stats.host_peak),
        mib(stats.host_budget)
    ));
    if !stats.drawn_as.is_empty() {
        ui.label(
            RichText::new(format!("paged: drawn with {}", stats.drawn_as.join(", ")))
                .color(Color32::YELLOW),
        );
    }
    if stats.stalled > 0 || stats.failed > 0 {
        let text = format!(
            "stalled bricks: {} ({} failed{}), drawn from coarser levels",
            stats.stalled,
            stats.failed,
            stats
                .error
                .as_ref()
                .map_or(String::new(), |e| format!(": {e}"))
        );
        ui.label(RichText::new(text).color(Color32::YELLOW));
    }
    if stats.coarsen > 0 {
        ui.label(
            RichText::new(format!(
                "coarsened by {} level(s): {} bricks in view, more than the pool holds",
                stats.coarsen, stats.working_set
            ))
            .color(Color32::YELLOW),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ray_state_is_reserved_for_the_area_or_a_sixteenth_of_the_budget() {
        // 512 MiB: a sixteenth holds 419430 pixels, more than 512 x 512.
        assert_eq!(ray_state_pixels(512 << 20, 512, 512), 419_430);
        assert_eq!(ray_state_pixels(3 << 20, 160, 120), 160 * 120);
    }

    #[test]
    fn a_frame_past_the_reservation_is_capped_with_its_aspect() {
        assert_eq!(capped_size(160, 120, 160 * 120), None);
        assert_eq!(capped_size(320, 240, 160 * 120), Some((160, 120)));
        let (w, h) = capped_size(1000, 333, 12345).expect("capped");
        assert!(u64::from(w) * u64::from(h) <= 12345);
        assert!((f64::from(w) / f64::from(h) - 1000.0 / 333.0).abs() < 0.05);
        assert_eq!(capped_size(5, 5, 1), Some((1, 1)));
    }
}
