//! The winit application: window creation, the event handlers and the frame. Input, scripts
//! and file actions are in [`super::input`].
//!
//! Redraws happen only on a change (input, a finished load, egui asking for one), under
//! `ControlFlow::Wait`; a timer (`WaitUntil`) refines the image after a wheel zoom.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use winit::application::ApplicationHandler;
use winit::dpi::PhysicalSize;
use winit::event::WindowEvent;
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoop, EventLoopProxy};
use winit::window::{Window, WindowId};

use super::ViewerOptions;
use super::input::{Drag, Soak, Step, Wait};
use super::loader::{Loader, volume_key};
use super::present::{Drawn, Gpu, OverlayFrame};
use super::scale::RenderScale;
use super::script::Command;
use super::ui::{self, Panel};
use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::render::stride;
use crate::scene::Scene;
use crate::vk::DeviceDesc;
use crate::volume::Volume;

/// How long after the last wheel step the image stays at interactive quality.
pub(super) const WHEEL_SETTLE: Duration = Duration::from_millis(150);

/// Events from other threads.
#[derive(Clone, Copy, Debug)]
pub(super) enum UserEvent {
    /// A background load finished.
    Loaded,
    /// A streamed brick was read ([`super::stream`]).
    Bricks,
    /// The settled view's error estimate finished ([`super::refine::Estimator`]).
    Estimated,
}

/// The window and everything drawn into it.
///
/// Field order is drop order: the `Gpu` (swapchain, surface, device) goes before the egui
/// state and the window it presents to.
pub(super) struct Running {
    pub gpu: Gpu,
    pub egui: egui_winit::State,
    pub ctx: egui::Context,
    pub window: Arc<Window>,
}

/// The viewer's state.
pub(super) struct App {
    pub options: ViewerOptions,
    pub steps: VecDeque<Step>,
    pub wait: Wait,
    pub scene: Scene,
    /// The scene the camera resets to.
    pub initial: Scene,
    /// The scene of the image in the target, `None` when it must be rendered.
    pub shown: Option<Scene>,
    /// The key of the volume on the GPU.
    pub loaded_key: Option<String>,
    /// Why the shown scene could not be rendered (the old image stays on screen).
    pub failed: Option<String>,
    pub loader: Loader,
    pub panel: Panel,
    pub drag: Option<Drag>,
    pub cursor: (f64, f64),
    pub last_wheel: Option<Instant>,
    pub textures: egui::TexturesDelta,
    pub running: Option<Running>,
    /// Frames still to present before a headless run ends (once ready and the script is done).
    pub frames_left: Option<u32>,
    pub last_present: Option<Instant>,
    /// When egui asked to be drawn again.
    pub egui_repaint_at: Option<Instant>,
    /// Pixels of the window the docked panel takes on the left (0 when it floats or is hidden).
    pub dock_left: u32,
    /// The soak commands' state: frame counts, a simulated zero size, the stats file.
    pub soak: Soak,
    /// Print each presented frame's times to stderr (`VKVOL_VIEW_TIMES=1`): present to present,
    /// and the GPU times of the most recently finished frame.
    pub log_times: bool,
    /// The paged volume's streaming ([`super::stream`]).
    pub stream: super::stream::Stream,
    /// Progressive refinement of the still view ([`super::refine`]).
    pub refine: super::refine::Refinement,
    /// The settled view's error estimate, and the volume it reads.
    pub estimator: super::refine::Estimator,
    pub volume: Option<Arc<Volume>>,
    /// The render scale ([`super::scale`]).
    pub scale: RenderScale,
    /// Render at full scale whatever the view does (a screenshot's frame).
    pub full_scale: bool,
    /// When the viewer started, and whether its first image was presented (logged under
    /// `VKVOL_VIEW_TIMES=1`).
    pub started: Instant,
    pub first_image: bool,
    pub result: Result<()>,
}

/// Runs the event loop until the window closes or a headless run ends.
pub(super) fn run(options: ViewerOptions, commands: Vec<Command>) -> Result<()> {
    let started = Instant::now();
    let event_loop = EventLoop::<UserEvent>::with_user_event()
        .build()
        .map_err(|e| Error::Viewer(format!("cannot open the display: {e}")))?;
    event_loop.set_control_flow(ControlFlow::Wait);
    let proxy = Arc::new(Mutex::new(event_loop.create_proxy()));
    let mut app = App::new(options, commands, proxy, started)?;
    let ran = event_loop.run_app(&mut app);
    app.textures.clear();
    ran.map_err(|e| Error::Viewer(format!("event loop: {e}")))?;
    std::mem::replace(&mut app.result, Ok(()))
}

impl App {
    fn new(
        options: ViewerOptions,
        commands: Vec<Command>,
        proxy: Arc<Mutex<EventLoopProxy<UserEvent>>>,
        started: Instant,
    ) -> Result<App> {
        let scene = match &options.open {
            Some(path) => super::input::open_scene(path)?,
            None => Scene::builtin_default(),
        };
        // The folder of the opened volume (a scene's volume file, or the file itself), else
        // the shared volumes beside the repository.
        let volumes_dir = options.volumes_dir.clone().unwrap_or_else(|| {
            let opened = options.open.as_ref().and(scene.volume_path());
            match opened.as_ref().and_then(|p| p.parent()) {
                Some(dir) if !dir.as_os_str().is_empty() && dir.is_dir() => dir.to_path_buf(),
                _ => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/volumes"),
            }
        });
        let scenes_dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenes");
        let mut panel = Panel::new(super::sources::list_sources(&volumes_dir, &scenes_dir));
        panel.visible = !options.hide_overlay;
        panel.selected = super::sources::find(&panel.sources, &scene);
        let stream = super::stream::Stream::new(proxy.clone(), started);
        let estimated = proxy.clone();
        let estimator = super::refine::Estimator::new(move || {
            let proxy = estimated.lock().unwrap_or_else(|e| e.into_inner());
            let _ = proxy.send_event(UserEvent::Estimated);
        });
        let loader = Loader::new(move || {
            // A closed event loop cannot be woken: the viewer is exiting anyway.
            let proxy = proxy.lock().unwrap_or_else(|e| e.into_inner());
            let _ = proxy.send_event(UserEvent::Loaded);
        });
        let mut app = App {
            frames_left: options.frames,
            options,
            steps: commands.into_iter().map(Step::Command).collect(),
            wait: Wait::None,
            initial: scene.clone(),
            scene,
            shown: None,
            loaded_key: None,
            failed: None,
            loader,
            panel,
            drag: None,
            cursor: (0.0, 0.0),
            last_wheel: None,
            textures: egui::TexturesDelta::default(),
            running: None,
            last_present: None,
            egui_repaint_at: None,
            dock_left: 0,
            soak: Soak::default(),
            log_times: std::env::var_os("VKVOL_VIEW_TIMES").is_some_and(|v| v == "1"),
            stream,
            refine: Default::default(),
            estimator,
            volume: None,
            scale: RenderScale::from_env(),
            full_scale: false,
            started,
            first_image: false,
            result: Ok(()),
        };
        app.request_volume();
        Ok(app)
    }

    /// A headless run (a frame count or a script) ends with an error instead of showing it.
    pub fn headless(&self) -> bool {
        self.options.frames.is_some() || !self.steps.is_empty()
    }

    /// Stops with `error` (kept for `run` to return).
    pub fn fail(&mut self, event_loop: &ActiveEventLoop, error: Error) {
        if self.result.is_ok() {
            self.result = Err(error);
        }
        event_loop.exit();
    }

    /// Starts loading the scene's volume unless it is on the GPU already.
    pub fn request_volume(&mut self) {
        if self.request_paged() {
            return;
        }
        let key = volume_key(&self.scene);
        if self.loaded_key.as_ref() == Some(&key) {
            self.shown = None;
            return;
        }
        let label = key
            .rsplit(['/', '\\'])
            .next()
            .unwrap_or(&key)
            .trim_start_matches("file ")
            .to_string();
        self.panel.loading = Some(label.clone());
        self.loader.request(&self.scene, label);
    }

    /// The window's size in pixels.
    pub fn window_size(&self) -> (u32, u32) {
        if self.soak.zero_size {
            return (0, 0);
        }
        self.running
            .as_ref()
            .map_or((self.scene.camera.width, self.scene.camera.height), |r| {
                let s = r.window.inner_size();
                (s.width, s.height)
            })
    }

    /// The render area's size in pixels: the window right of the docked panel.
    pub fn render_area(&self) -> (u32, u32) {
        let (w, h) = self.window_size();
        (w.saturating_sub(self.dock_left).max(1), h.max(1))
    }

    /// The layout rule: the panel docks on the left (the render area is the window right of
    /// it, and the camera's image size, so its aspect, follows the area) when that leaves the
    /// render area at least [`ui::MIN_AREA_POINTS`] wide; in a narrower window it floats over
    /// the render, and H hides it. Sizes are physical pixels: points times egui's scale.
    fn update_layout(&mut self, pixels_per_point: f32) {
        let (w, _) = self.window_size();
        let panel = (self.panel.width_points * pixels_per_point).ceil().max(0.0) as u32;
        let min_area = (ui::MIN_AREA_POINTS * pixels_per_point).ceil() as u32;
        self.dock_left = if panel > 0 && w.saturating_sub(panel) >= min_area {
            panel
        } else {
            0
        };
        let (aw, ah) = self.render_area();
        if (self.scene.camera.width, self.scene.camera.height) != (aw, ah) {
            self.scene.camera.width = aw;
            self.scene.camera.height = ah;
        }
    }

    /// Dragging, or zooming within the last [`WHEEL_SETTLE`].
    pub fn interacting(&self) -> bool {
        self.drag.is_some() || self.last_wheel.is_some_and(|t| t.elapsed() < WHEEL_SETTLE)
    }

    /// Takes a finished load: uploads it if it is still the scene's volume.
    fn take_loaded(&mut self, event_loop: &ActiveEventLoop) {
        let Some(done) = self.loader.poll() else {
            return;
        };
        self.panel.loading = None;
        match done.result {
            Ok((volume, histogram)) if done.key == volume_key(&self.scene) => {
                // One that cannot be one texture here pages from memory; else it goes up whole.
                let taken = match self.page_loaded(done.key.clone(), &volume, histogram.clone()) {
                    Ok(true) => Ok(()),
                    Ok(false) => self.upload_whole(done.key, volume, histogram),
                    Err(e) => Err(e),
                };
                if let Err(e) = taken {
                    self.panel.error = Some(format!("upload: {e}"));
                    if self.headless() {
                        self.fail(event_loop, e);
                    }
                    return;
                }
            }
            Ok(_) => {}
            Err(e) => {
                self.panel.error = Some(format!("loading failed: {e}"));
                if self.headless() {
                    self.fail(event_loop, e);
                }
            }
        }
        if let Some(r) = &self.running {
            r.window.request_redraw();
        }
    }

    /// Puts the loaded `volume` (the volume of `key`) on the GPU as one texture.
    fn upload_whole(
        &mut self,
        key: String,
        volume: Arc<Volume>,
        histogram: Vec<u32>,
    ) -> Result<()> {
        let Some(r) = self.running.as_mut() else {
            return Ok(());
        };
        r.gpu.upload_volume(&volume)?;
        self.loaded_key = Some(key);
        self.volume = Some(volume);
        self.panel.histogram = Some(histogram);
        self.panel.error = None;
        self.shown = None;
        Ok(())
    }

    /// Renders the target if the scene (or its interactive quality) changed. Scene errors are
    /// shown in the overlay; others end the viewer.
    pub fn render_if_needed(&mut self) -> Result<()> {
        if self.loaded_key.as_deref() != Some(volume_key(&self.scene).as_str()) {
            return Ok(());
        }
        if self.render_streamed()? {
            return Ok(());
        }
        let wanted = self.render_scene();
        if self.refines() {
            return self.refine_frame(wanted);
        }
        self.refine.clear();
        self.panel.figures.refine = None;
        if self.shown.as_ref() == Some(&wanted) {
            return Ok(());
        }
        let Some(r) = self.running.as_mut() else {
            return Ok(());
        };
        if let Err(e) = wanted.validate() {
            self.panel.error = Some(e.to_string());
            self.failed = Some(e.to_string());
            self.shown = Some(wanted);
            return Ok(());
        }
        // Counted once the image settles, not every frame: the frame copies the counts and
        // `Gpu::samples` has them once it finished.
        let count = wanted == self.scene;
        let rendered = r.gpu.render(&wanted, count);
        self.took_render(rendered, &wanted, &wanted, count)?;
        self.shown = Some(wanted);
        Ok(())
    }

    /// Takes what a render of `frame` (drawn for `wanted`, which may be cheaper than the scene
    /// while interacting) gave: its figures, or a scene error in the panel; other errors go up.
    pub(super) fn took_render(
        &mut self,
        rendered: Result<()>,
        frame: &Scene,
        wanted: &Scene,
        count: bool,
    ) -> Result<()> {
        match rendered {
            Ok(()) => {
                self.panel.error = None;
                self.failed = None;
                self.panel.figures.render_size = (wanted.camera.width, wanted.camera.height);
                let Some(r) = self.running.as_mut() else {
                    return Ok(());
                };
                // A frame that asks for adaptive steps decided them while it was prepared.
                self.panel.figures.adaptive = stride::applies(frame)
                    .then(|| r.gpu.adaptive_steps().map(|(_, steps)| steps))
                    .flatten();
                // And one that asks for steps against the integral chose them then.
                let render = &frame.render;
                self.panel.figures.integral = crate::scene::steps::integral_applies(frame)
                    .then(|| r.gpu.integral_choice())
                    .flatten()
                    .map(|(_, c)| c.describe(render.integral_error, render.step));
                if count {
                    r.gpu.samples = None;
                }
                Ok(())
            }
            Err(e @ Error::Scene { .. }) => {
                eprintln!("vkvol view: {e}");
                self.panel.error = Some(e.to_string());
                self.failed = Some(e.to_string());
                Ok(())
            }
            Err(e) => Err(e),
        }
    }

    /// One frame: the overlay's UI, a render if needed, the blit and present. With `capture`,
    /// returns the presented image.
    pub fn frame(&mut self, event_loop: &ActiveEventLoop, capture: bool) -> Option<Frame> {
        match self.try_frame(capture) {
            Ok(f) => f,
            Err(e) => {
                self.fail(event_loop, e);
                None
            }
        }
    }

    fn try_frame(&mut self, capture: bool) -> Result<Option<Frame>> {
        if self.panel.light_follows_camera {
            self.scene.light.position = self.scene.camera.eye;
        }
        let Some(r) = self.running.as_mut() else {
            return Ok(None);
        };
        let raw_input = r.egui.take_egui_input(&r.window);
        let (scene, panel) = (&mut self.scene, &mut self.panel);
        let mut actions = Vec::new();
        let out = r
            .ctx
            .run_ui(raw_input, |root| actions = ui::draw(root, scene, panel));
        r.egui
            .handle_platform_output(&r.window, out.platform_output);
        let primitives = r.ctx.tessellate(out.shapes, out.pixels_per_point);
        self.textures.append(out.textures_delta);
        let repaint = out
            .viewport_output
            .get(&egui::ViewportId::ROOT)
            .map(|v| v.repaint_delay);
        for action in actions {
            self.act(action)?;
        }
        self.update_layout(out.pixels_per_point);
        self.render_if_needed()?;
        let size = self.window_size();
        let left = self.dock_left;
        let bg = self.scene.background;
        let background = [bg[0] as f32, bg[1] as f32, bg[2] as f32, 1.0];
        let visible = self.panel.visible;
        let (streaming, area) = (self.streaming(), self.render_area());
        let Some(r) = self.running.as_mut() else {
            return Ok(None);
        };
        let overlay = visible.then_some(OverlayFrame {
            primitives: &primitives,
            pixels_per_point: out.pixels_per_point,
            textures: &mut self.textures,
        });
        let (drawn, captured) = r.gpu.draw(size, left, background, overlay, capture)?;
        let times = r.gpu.times;
        let has_image = r.gpu.has_image();
        let figures = &mut self.panel.figures;
        if times.march_ms.is_some() {
            figures.march_ms = times.march_ms;
            figures.march_wall_ms = times.march_frame_fence_ms;
        }
        // A frame drawn whole (unpaged) costs its march; a streamed frame was measured as it
        // was drawn (`render_streamed`).
        if let (Some(ms), false) = (times.march_ms, streaming) {
            let (w, h) = figures.render_size;
            self.scale.measured(ms, u64::from(w) * u64::from(h), true);
        }
        figures.scale = Some((self.scale.divisor, area, self.scale.target_ms));
        figures.frame_ms = [times.blit_ms, times.overlay_ms]
            .into_iter()
            .map_while(|t| t)
            .collect();
        if let Some(n) = r.gpu.samples.take() {
            let (w, h) = figures.render_size;
            figures.samples = Some((n, w, h));
        }
        match drawn {
            Drawn::Presented => {
                let now = Instant::now();
                if let Some(t) = self.last_present {
                    let wall_ms = now.duration_since(t).as_secs_f64() * 1e3;
                    if self.log_times {
                        let ms = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.1}"));
                        let (w, h) = self.panel.figures.render_size;
                        eprintln!(
                            "vkvol view: frame present_to_present_ms={wall_ms:.1} \
                             march_gpu_ms={} march_submit_to_fence_ms={} blit_gpu_ms={} \
                             overlay_gpu_ms={} render={w}x{h} scale={}",
                            ms(times.march_ms),
                            ms(times.march_frame_fence_ms),
                            ms(times.blit_ms),
                            ms(times.overlay_ms),
                            RenderScale::describe(self.scale.divisor),
                        );
                    }
                    let fps = 1.0 / now.duration_since(t).as_secs_f64().max(1e-6);
                    let f = &mut self.panel.figures.fps;
                    *f = if *f == 0.0 { fps } else { 0.8 * *f + 0.2 * fps };
                }
                self.last_present = Some(now);
                if has_image && !self.first_image {
                    self.first_image = true;
                    if self.log_times {
                        let (w, h) = self.panel.figures.render_size;
                        eprintln!(
                            "vkvol view: first image t_ms={:.0} render={w}x{h} scale={}",
                            self.started.elapsed().as_secs_f64() * 1e3,
                            RenderScale::describe(self.scale.divisor),
                        );
                    }
                }
                self.presented();
            }
            Drawn::Retry => r.window.request_redraw(),
            Drawn::Skipped => self.skipped(),
        }
        // egui wants another frame (an animation now, a tooltip after a delay).
        self.egui_repaint_at = repaint
            .filter(|d| *d < Duration::from_secs(3600))
            .map(|d| Instant::now() + d);
        Ok(captured)
    }

    fn create_window(&mut self, event_loop: &ActiveEventLoop) -> Result<()> {
        // Room for the docked panel beside the scene's image, so the render keeps its size.
        let panel = if self.panel.visible {
            ui::PANEL_POINTS.ceil() as u32
        } else {
            0
        };
        let attributes = Window::default_attributes()
            .with_title("vkvol")
            .with_inner_size(PhysicalSize::new(
                self.scene.camera.width + panel,
                self.scene.camera.height,
            ));
        let window = event_loop
            .create_window(attributes)
            .map_err(|e| Error::Viewer(format!("cannot create a window: {e}")))?;
        let window = Arc::new(window);
        let size = window.inner_size();
        let desc = DeviceDesc {
            validation: self.options.validation,
            name: self.options.device.clone(),
            ..Default::default()
        };
        // SAFETY: `Running` declares the window after the Gpu, so the window outlives it.
        let gpu = unsafe { Gpu::new(window.as_ref(), (size.width, size.height), &desc) }?;
        let ctx = egui::Context::default();
        let egui = egui_winit::State::new(
            ctx.clone(),
            egui::ViewportId::ROOT,
            &window,
            Some(window.scale_factor() as f32),
            None,
            None,
        );
        let scale = window.scale_factor();
        if panel > 0 && scale != 1.0 {
            // HiDPI: the panel is PANEL_POINTS points of `scale` pixels each.
            let wanted =
                self.scene.camera.width + (f64::from(ui::PANEL_POINTS) * scale).ceil() as u32;
            let _ = window.request_inner_size(PhysicalSize::new(wanted, size.height));
        }
        if size.width > 0 && size.height > 0 {
            self.scene.camera.width = size.width.saturating_sub(panel).max(1);
            self.scene.camera.height = size.height;
        }
        self.dock_left = panel;
        self.running = Some(Running {
            gpu,
            egui,
            ctx,
            window,
        });
        Ok(())
    }
}

/// `flow`, or waiting until `at` if that comes sooner.
fn earliest(flow: ControlFlow, at: Instant) -> ControlFlow {
    match flow {
        ControlFlow::WaitUntil(t) if t <= at => flow,
        _ => ControlFlow::WaitUntil(at),
    }
}

impl ApplicationHandler<UserEvent> for App {
    fn resumed(&mut self, event_loop: &ActiveEventLoop) {
        if self.running.is_some() {
            return;
        }
        if let Err(e) = self.create_window(event_loop) {
            self.fail(event_loop, e);
            return;
        }
        if std::mem::take(&mut self.stream.deferred) {
            self.request_volume();
        }
        self.take_loaded(event_loop);
        if let Some(r) = &self.running {
            r.window.request_redraw();
        }
    }

    fn user_event(&mut self, event_loop: &ActiveEventLoop, event: UserEvent) {
        match event {
            UserEvent::Loaded => {
                self.take_paged(event_loop);
                self.take_loaded(event_loop);
            }
            UserEvent::Bricks => self.bricks_arrived(),
            UserEvent::Estimated => self.keep_refining(true),
        }
    }

    fn window_event(&mut self, event_loop: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        let Some(r) = self.running.as_mut() else {
            return;
        };
        let response = r.egui.on_window_event(&r.window, &event);
        // egui asks for a repaint after every redraw too; its own repaint requests come back
        // through the frame's repaint delay instead, so an idle window stays idle.
        if response.repaint && !matches!(event, WindowEvent::RedrawRequested) {
            r.window.request_redraw();
        }
        match event {
            WindowEvent::CloseRequested => event_loop.exit(),
            WindowEvent::RedrawRequested => {
                self.frame(event_loop, false);
            }
            WindowEvent::Resized(size) => self.resized(size),
            other => self.input_event(event_loop, other, response.consumed),
        }
    }

    fn about_to_wait(&mut self, event_loop: &ActiveEventLoop) {
        self.step_script(event_loop);
        self.keep_refining(false);
        let mut flow = ControlFlow::Wait;
        if let Some(t) = self.last_wheel {
            let settle = t + WHEEL_SETTLE;
            if Instant::now() >= settle {
                // Zooming stopped: refine.
                self.last_wheel = None;
                if let Some(r) = &self.running {
                    r.window.request_redraw();
                }
            } else {
                flow = ControlFlow::WaitUntil(settle);
            }
        }
        if let Some(at) = self.egui_repaint_at {
            if Instant::now() >= at {
                self.egui_repaint_at = None;
                if let Some(r) = &self.running {
                    r.window.request_redraw();
                }
            } else {
                flow = earliest(flow, at);
            }
        }
        if let Wait::Resize { deadline, .. } = self.wait {
            flow = earliest(flow, deadline.min(Instant::now() + WHEEL_SETTLE));
        }
        let flow = self.stream_flow(flow);
        event_loop.set_control_flow(flow);
    }

    fn exiting(&mut self, _event_loop: &ActiveEventLoop) {
        let Some(r) = self.running.take() else {
            return;
        };
        // Everything else that holds the device goes first; `finish` then destroys the root and
        // returns what the layer said, including objects still alive at vkDestroyDevice (and
        // says so if something still held the device).
        let device = r.gpu.device().clone();
        drop(r);
        let messages = device.finish();
        // The census after the device root is gone: what is left then was leaked.
        self.stats_at_exit();
        if !messages.is_empty() && self.result.is_ok() {
            for m in &messages {
                eprintln!("validation: {m}");
            }
            self.result = Err(Error::Validation(messages));
        }
    }
}
