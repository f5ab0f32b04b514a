//! Input for the viewer: mouse and keys (real or scripted, through the same functions), the
//! script's progress, the overlay's actions, opening and saving files, and the end of a
//! headless run.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use winit::dpi::PhysicalSize;
use winit::event::{ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::ActiveEventLoop;
use winit::keyboard::Key;

use super::app::App;
use super::camera;
use super::script::{Command, DragButton, Stats, append_line};
use super::sources::SourceKind;
use super::ui::Action;
use crate::error::{Error, Result};
use crate::scene::{Mode, Scene};
use crate::transfer::{Point, TransferFunction};
use crate::volume::synthetic::FieldKind;

/// How long a scripted resize may take before the script fails.
const RESIZE_TIMEOUT: Duration = Duration::from_secs(5);
/// Wheel steps per pixel of a touchpad's pixel delta.
const WHEEL_STEPS_PER_PIXEL: f64 = 1.0 / 40.0;

/// A drag in progress.
#[derive(Clone, Copy, Debug)]
pub struct Drag {
    /// Orbit (left) or pan (right, middle).
    pub button: DragButton,
    /// The cursor's last position.
    pub last: (f64, f64),
}

/// One step of the script queue.
#[derive(Clone, Debug)]
pub enum Step {
    /// A command from the script.
    Command(Command),
    /// The release that ends a scripted drag (after one frame at interactive quality).
    Release,
}

/// What the script waits for before its next step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Wait {
    /// Nothing.
    None,
    /// This many more presented frames.
    Frames(u32),
    /// The view to stop moving (the wheel's settle time is wall-clock time, so a script that
    /// must end on a still frame cannot count frames for it).
    Still,
    /// The window to reach this size.
    Resize {
        /// Width asked for.
        width: u32,
        /// Height asked for.
        height: u32,
        /// When the script gives up.
        deadline: Instant,
    },
    /// Progressive refinement to settle, until this deadline.
    Settled(Instant),
    /// The settled view's error estimate, to append to this file, until this deadline.
    Estimated(Instant),
}

/// What the soak commands ([`super::script`]: `minimize`, `restore`, `stats`) keep.
#[derive(Clone, Debug, Default)]
pub struct Soak {
    /// The window counts as zero-sized (minimized) until the next non-zero `Resized`.
    pub zero_size: bool,
    /// Frames presented.
    pub presented: u64,
    /// Draws that drew nothing because the window was zero-sized.
    pub skipped: u64,
    /// Where the last `stats` line went; the exit line goes there too.
    pub stats_file: Option<PathBuf>,
    /// Where the awaited `estimate` line goes.
    pub estimate_file: Option<PathBuf>,
}

/// Moves `points[index]` to density `d` and opacity `alpha` by the editor's rule: the ends stay
/// at 0 and 1, inner points stay between their neighbours.
fn move_point(points: &mut [Point], index: usize, d: f64, alpha: f64) {
    let last = points.len() - 1;
    points[index].d = match index {
        0 => 0.0,
        i if i == last => 1.0,
        i => d.clamp(points[i - 1].d, points[i + 1].d),
    };
    points[index].rgba[3] = alpha;
}

/// Reads a scene file, or builds the scene for a volume file: its preset from `scenes/` when
/// one is known, else a transfer function from its histogram (a DICOM series also gets its
/// orientation and window, see [`crate::apply_volume_defaults`]); says which on stderr
/// ([`crate::open`]).
///
/// # Errors
/// [`Error::Io`], [`Error::SceneFile`] or [`Error::Scene`] for a bad scene file,
/// [`Error::Volume`] for a volume file that does not load.
pub fn open_scene(path: &Path) -> Result<Scene> {
    if crate::open::is_scene_file(path) {
        return Scene::load(path);
    }
    let opened = crate::open::scene_for_volume(path, None, &crate::open::scenes_dir())?;
    eprintln!("vkvol view: {}: {}", path.display(), opened.how);
    Ok(opened.scene)
}

fn synthetic_scene(kind: FieldKind) -> Scene {
    let mut scene = Scene::builtin_default();
    if let Some(s) = scene.volume.synthetic.as_mut() {
        s.kind = kind;
    }
    scene
}

impl App {
    /// Mouse and keyboard events (egui saw them first; `consumed` when it used them).
    pub fn input_event(
        &mut self,
        _event_loop: &ActiveEventLoop,
        event: WindowEvent,
        consumed: bool,
    ) {
        match event {
            WindowEvent::MouseInput { state, button, .. } => {
                let button = match button {
                    MouseButton::Left => DragButton::Left,
                    MouseButton::Right => DragButton::Right,
                    MouseButton::Middle => DragButton::Middle,
                    _ => return,
                };
                match state {
                    ElementState::Pressed if !consumed => self.begin_drag(button, self.cursor),
                    ElementState::Released => self.end_drag(),
                    ElementState::Pressed => {}
                }
            }
            WindowEvent::CursorMoved { position, .. } => self.move_cursor((position.x, position.y)),
            WindowEvent::MouseWheel { delta, .. } if !consumed => {
                let steps = match delta {
                    MouseScrollDelta::LineDelta(_, y) => f64::from(y),
                    MouseScrollDelta::PixelDelta(p) => p.y * WHEEL_STEPS_PER_PIXEL,
                };
                self.wheel(steps);
            }
            WindowEvent::KeyboardInput { event, .. }
                if event.state == ElementState::Pressed && !consumed =>
            {
                let wants = self
                    .running
                    .as_ref()
                    .is_some_and(|r| r.ctx.egui_wants_keyboard_input());
                if let (Key::Character(s), false) = (&event.logical_key, wants)
                    && let Some(c) = s.chars().next()
                {
                    self.key(c.to_ascii_lowercase());
                }
            }
            WindowEvent::DroppedFile(path) => self.open(&path),
            _ => {}
        }
    }

    /// The window's new size (the event loop's `Resized`, and the script's `minimize` and
    /// `restore`): zero means minimized, where frames draw nothing.
    pub fn resized(&mut self, size: PhysicalSize<u32>) {
        self.soak.zero_size = size.width == 0 || size.height == 0;
        if !self.soak.zero_size {
            // The next frame's layout may undock the panel; until then keep its room.
            self.scene.camera.width = size.width.saturating_sub(self.dock_left).max(1);
            self.scene.camera.height = size.height;
        }
        self.redraw();
    }

    pub(super) fn redraw(&self) {
        if let Some(r) = &self.running {
            r.window.request_redraw();
        }
    }

    fn begin_drag(&mut self, button: DragButton, at: (f64, f64)) {
        self.cursor = at;
        self.drag = Some(Drag { button, last: at });
    }

    fn move_cursor(&mut self, to: (f64, f64)) {
        self.cursor = to;
        let Some(drag) = self.drag.as_mut() else {
            return;
        };
        let (dx, dy) = (to.0 - drag.last.0, to.1 - drag.last.1);
        drag.last = to;
        let height = f64::from(self.scene.camera.height);
        match drag.button {
            DragButton::Left => camera::orbit(&mut self.scene.camera, dx, dy),
            DragButton::Right | DragButton::Middle => {
                camera::pan(&mut self.scene.camera, dx, dy, height);
            }
        }
        self.redraw();
    }

    fn end_drag(&mut self) {
        if self.drag.take().is_some() {
            // Refine now that the view is still.
            self.redraw();
        }
    }

    fn wheel(&mut self, steps: f64) {
        camera::zoom(&mut self.scene.camera, steps);
        self.last_wheel = Some(Instant::now());
        self.redraw();
    }

    /// A key press: `r` reset camera, `i` isosurface on/off, `m` MIP on/off, `h` overlay.
    pub fn key(&mut self, c: char) {
        let mode = &mut self.scene.render.mode;
        match c {
            'r' => self.scene.camera = self.reset_camera(),
            'i' => {
                *mode = if *mode == Mode::Iso {
                    Mode::Dvr
                } else {
                    Mode::Iso
                }
            }
            'm' => {
                *mode = if *mode == Mode::Mip {
                    Mode::Dvr
                } else {
                    Mode::Mip
                }
            }
            'h' => self.panel.visible = !self.panel.visible,
            _ => return,
        }
        self.redraw();
    }

    fn reset_camera(&self) -> crate::scene::Camera {
        let mut c = self.initial.camera.clone();
        (c.width, c.height) = (self.scene.camera.width, self.scene.camera.height);
        c
    }

    /// Opens a scene or volume file (drag and drop, scripts): a new scene, sized to the window.
    pub fn open(&mut self, path: &Path) {
        match open_scene(path) {
            Ok(mut scene) => {
                (scene.camera.width, scene.camera.height) =
                    (self.scene.camera.width, self.scene.camera.height);
                self.initial = scene.clone();
                self.scene = scene;
                self.panel.selected = None;
                self.request_volume();
            }
            Err(e) => self.panel.error = Some(e.to_string()),
        }
        self.redraw();
    }

    /// Carries out an overlay action.
    ///
    /// # Errors
    /// Vulkan errors of a screenshot or sample count (file errors are shown, not returned).
    pub fn act(&mut self, action: Action) -> Result<()> {
        match action {
            Action::Select(i) => {
                let Some(source) = self.panel.sources.get(i).cloned() else {
                    return Ok(());
                };
                let size = (self.scene.camera.width, self.scene.camera.height);
                match source.kind {
                    SourceKind::Scene(p) => self.open(&p),
                    SourceKind::Volume(p) => {
                        // The settings stay; only the volume changes.
                        self.scene.volume.synthetic = None;
                        self.scene.volume.path = Some(p);
                        self.request_volume();
                    }
                    SourceKind::Synthetic(kind) => {
                        self.scene = synthetic_scene(kind);
                        self.initial = self.scene.clone();
                        self.request_volume();
                    }
                }
                (self.scene.camera.width, self.scene.camera.height) = size;
                self.panel.selected = Some(i);
            }
            Action::SaveScene(p) => {
                if let Err(e) = self.save_scene(&p) {
                    self.panel.error = Some(e.to_string());
                }
            }
            Action::Screenshot(p) => {
                if let Err(e) = self.screenshot(&p) {
                    self.panel.error = Some(e.to_string());
                }
            }
            Action::ResetCamera => self.scene.camera = self.reset_camera(),
            Action::CountSamples => {
                if self.running.is_some() {
                    let n = self.shown_samples()?;
                    let (w, h) = self.panel.figures.render_size;
                    self.panel.figures.samples = Some((n, w, h));
                }
            }
        }
        Ok(())
    }

    /// Writes the current scene as JSON ([`Scene::save`]: the volume path resolves from the
    /// saved file's folder, the write is atomic), so `vkvol render` of the file gives the image
    /// shown.
    ///
    /// # Errors
    /// [`Error::Io`].
    pub fn save_scene(&self, path: &Path) -> Result<()> {
        self.scene.save(path)
    }

    /// Writes the storage image at full quality (rendering it first if the last image was an
    /// interactive one): the same pixels `vkvol render` writes for this scene.
    ///
    /// # Errors
    /// Render, readback and file errors.
    pub fn screenshot(&mut self, path: &Path) -> Result<()> {
        self.drag = None;
        self.last_wheel = None;
        // The screenshot is of the scene at full scale, streamed or not.
        self.full_scale = true;
        let rendered = self.render_if_needed();
        self.full_scale = false;
        rendered?;
        if let Some(e) = &self.failed {
            return Err(Error::Viewer(format!("the scene cannot be rendered: {e}")));
        }
        if self.shown.as_ref() != Some(&self.scene) && !self.shows_capped() {
            return Err(Error::Viewer(
                "no image of the current scene to write (still loading, or a render error)".into(),
            ));
        }
        let r = self
            .running
            .as_mut()
            .ok_or_else(|| Error::Viewer("no window".into()))?;
        let frame = r.gpu.read_target()?;
        frame.save_png(path, true)
    }

    /// The samples the shown image took (drawing it once more with counts where its frame
    /// stored none).
    ///
    /// # Errors
    /// [`Error::Viewer`] without a window; as [`super::present::Gpu::read_samples`].
    fn shown_samples(&mut self) -> Result<u64> {
        let r = self
            .running
            .as_mut()
            .ok_or_else(|| Error::Viewer("no window".into()))?;
        r.gpu
            .read_samples(self.shown.as_ref().unwrap_or(&self.scene))
    }

    /// Whether the script may go on: the first volume is shown (or failed) and nothing loads.
    fn ready(&self) -> bool {
        self.loader.pending.is_none() && (self.shown.is_some() || self.panel.error.is_some())
    }

    /// Counts a presented frame for the script and for a headless run's end.
    pub fn presented(&mut self) {
        self.soak.presented += 1;
        self.count_frame();
    }

    /// A draw that drew nothing: counted like a presented frame when the window is
    /// zero-sized, so `frames N` goes on while minimized.
    pub fn skipped(&mut self) {
        if self.soak.zero_size {
            self.soak.skipped += 1;
            self.count_frame();
        }
    }

    /// After the device is gone: the last stats line, to the file the script last named.
    pub fn stats_at_exit(&mut self) {
        let Some(path) = self.soak.stats_file.clone() else {
            return;
        };
        let counts = (self.soak.presented, self.soak.skipped);
        if let Err(e) = Stats::now("exit", counts, None).append(&path)
            && self.result.is_ok()
        {
            self.result = Err(e);
        }
    }

    fn count_frame(&mut self) {
        if !self.ready() {
            return;
        }
        match &mut self.wait {
            Wait::Frames(n) => {
                *n = n.saturating_sub(1);
                if *n == 0 {
                    self.wait = Wait::None;
                }
                self.redraw();
            }
            Wait::None if self.steps.is_empty() => {
                if let Some(n) = self.frames_left.as_mut() {
                    *n = n.saturating_sub(1);
                    self.redraw();
                }
            }
            _ => {}
        }
    }

    /// Runs script steps until one has to wait; ends a headless run when all is done.
    pub fn step_script(&mut self, event_loop: &ActiveEventLoop) {
        if self.running.is_none() || !self.ready() || event_loop.exiting() {
            return;
        }
        loop {
            match self.wait {
                Wait::Frames(_) => return,
                Wait::Resize {
                    width,
                    height,
                    deadline,
                } => {
                    if self.window_size() == (width, height)
                        && (self.scene.camera.width, self.scene.camera.height) == self.render_area()
                    {
                        self.wait = Wait::Frames(1);
                        self.redraw();
                        return;
                    }
                    if Instant::now() > deadline {
                        let (w, h) = self.window_size();
                        let e =
                            format!("the window did not resize to {width}x{height} (is {w}x{h})");
                        self.fail(event_loop, Error::Viewer(e));
                    }
                    return;
                }
                Wait::Still => {
                    // about_to_wait wakes the loop when the wheel settles.
                    if !self.interacting() {
                        self.wait = Wait::Frames(1);
                        self.redraw();
                    }
                    return;
                }
                Wait::Settled(_) | Wait::Estimated(_) => {
                    if self.refine_waiting(event_loop) {
                        return;
                    }
                }
                Wait::None => {}
            }
            if !self.ready() {
                return;
            }
            let Some(step) = self.steps.pop_front() else {
                break;
            };
            if let Err(e) = self.run_step(step) {
                self.fail(event_loop, e);
                return;
            }
        }
        if self.options.until_complete && self.frames_left.is_some() && self.view_complete() {
            self.finish(event_loop);
        } else if self.frames_left == Some(0) {
            if self.options.until_complete {
                let n = self.options.frames.unwrap_or(0);
                let e = format!(
                    "the view was not complete after {n} frames (--until-complete {n}): raise it"
                );
                self.fail(event_loop, Error::Viewer(e));
                return;
            }
            self.finish(event_loop);
        } else if self.frames_left.is_some() {
            self.redraw();
        }
    }

    fn run_step(&mut self, step: Step) -> Result<()> {
        match step {
            Step::Release => {
                self.end_drag();
                self.wait = Wait::Frames(1);
            }
            Step::Command(Command::Drag { from, to, button }) => {
                self.begin_drag(button, from);
                self.move_cursor(to);
                self.steps.push_front(Step::Release);
                self.wait = Wait::Frames(1);
            }
            Step::Command(Command::Wheel(n)) => {
                self.wheel(n);
                self.wait = Wait::Frames(1);
            }
            Step::Command(Command::Key(c)) => {
                self.key(c);
                self.wait = Wait::Frames(1);
            }
            Step::Command(Command::Resize(width, height)) => {
                if let Some(r) = &self.running {
                    let _ = r
                        .window
                        .request_inner_size(PhysicalSize::new(width, height));
                }
                self.wait = Wait::Resize {
                    width,
                    height,
                    deadline: Instant::now() + RESIZE_TIMEOUT,
                };
            }
            Step::Command(Command::Frames(n)) => {
                self.wait = if n == 0 { Wait::None } else { Wait::Frames(n) };
                self.redraw();
            }
            Step::Command(Command::Still) => self.wait = Wait::Still,
            Step::Command(Command::Screenshot(p)) => self.screenshot(&p)?,
            Step::Command(Command::Save(p)) => self.save_scene(&p)?,
            Step::Command(Command::Open(p)) => {
                self.open(&p);
                if let Some(e) = self.panel.error.clone() {
                    return Err(Error::Viewer(e));
                }
            }
            Step::Command(Command::Minimize) => {
                if let Some(r) = &self.running {
                    r.window.set_minimized(true);
                }
                self.resized(PhysicalSize::new(0, 0));
                self.wait = Wait::Frames(1);
            }
            Step::Command(Command::Restore) => {
                let size = self.running.as_ref().map(|r| {
                    r.window.set_minimized(false);
                    r.window.inner_size()
                });
                if let Some(size) = size {
                    self.resized(size);
                }
                self.wait = Wait::Frames(1);
            }
            Step::Command(Command::TfPoint { index, d, alpha }) => {
                let TransferFunction::Points(points) = &mut self.scene.transfer_function else {
                    return Err(Error::Viewer(
                        "tf: the transfer function has intervals, not points".into(),
                    ));
                };
                if index >= points.len() {
                    let n = points.len();
                    return Err(Error::Viewer(format!("tf: no point {index} (it has {n})")));
                }
                move_point(points, index, d, alpha);
                self.redraw();
                self.wait = Wait::Frames(1);
            }
            Step::Command(Command::Samples(path)) => {
                append_line(&path, &self.shown_samples()?.to_string())?;
            }
            Step::Command(
                c @ (Command::RefineCap(_)
                | Command::Settle
                | Command::Estimate(_)
                | Command::RefineStatus(_)),
            ) => self.refine_command(c)?,
            Step::Command(Command::Stats(path, label)) => {
                let device = self.running.as_ref().map(|r| r.gpu.device().as_ref());
                let counts = (self.soak.presented, self.soak.skipped);
                Stats::now(&label, counts, device).append(&path)?;
                self.soak.stats_file = Some(path);
            }
        }
        Ok(())
    }

    /// Ends a headless run: one last full-quality frame (captured when asked), the
    /// screenshots, exit.
    fn finish(&mut self, event_loop: &ActiveEventLoop) {
        self.drag = None;
        self.last_wheel = None;
        let capture = self.options.screenshot_window.is_some();
        let window_image = self.frame(event_loop, capture);
        if event_loop.exiting() {
            return;
        }
        let done = (|| -> Result<()> {
            if let Some(path) = self.options.screenshot_window.clone() {
                let frame = window_image.ok_or_else(|| {
                    Error::Viewer("the window image could not be read back".into())
                })?;
                frame.save_png(&path, true)?;
            }
            if let Some(path) = self.options.screenshot.clone() {
                self.screenshot(&path)?;
            }
            Ok(())
        })();
        match done {
            Ok(()) => event_loop.exit(),
            Err(e) => self.fail(event_loop, e),
        }
    }
}
