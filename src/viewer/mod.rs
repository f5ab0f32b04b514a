//! `vkvol view`: the interactive viewer. The only code that touches winit or egui.
//!
//! A winit window (X11), a swapchain on it, and per frame one command buffer submitted once:
//! the renderer's ray march (when the scene changed), its image blitted onto the swapchain
//! image and an egui overlay on top, with two frames in flight ([`present`]); orbit, pan and zoom ([`camera`]);
//! the controls ([`ui`], [`tf_editor`]); background volume loading ([`loader`]); scripted input
//! for tests ([`script`]); progressive refinement of a still view ([`refine`]: the running
//! mean of jittered frames until it settles); dynamic resolution ([`scale`]: the render scale
//! from the measured cost of recent frames, small first for a streamed view). The window redraws only when something changed
//! (`ControlFlow::Wait`) or the mean is still refining, so an idle viewer uses no CPU. `VKVOL_VIEW_TIMES=1` prints each presented frame's times to
//! stderr: present to present (wall clock) and, of the most recently finished frame, the GPU
//! times of the ray march, blit and overlay and the march frame's submit-to-fence time.

mod app;
pub mod camera;
mod input;
pub mod loader;
mod overlay;
pub mod present;
pub mod refine;
mod refining;
pub mod scale;
mod scaling;
pub mod script;
pub mod sources;
mod stream;
mod stream_probes;
pub mod tf_editor;
pub mod ui;

use std::path::PathBuf;

pub use stream::PagingOptions;

use crate::error::{Error, Result};

/// How to run the viewer.
#[derive(Clone, Debug, Default)]
pub struct ViewerOptions {
    /// A scene (`.json`) or volume file to open; `None`: the built-in default scene.
    pub open: Option<PathBuf>,
    /// Present this many frames (after the volume is shown and the script is done), then exit.
    pub frames: Option<u32>,
    /// End the run as soon as the view is complete (see `vkvol view --until-complete`), `frames` being at
    /// most how many frames that may take: the run fails when they are presented first.
    pub until_complete: bool,
    /// On exit, write the storage image (the same pixels `vkvol render` writes) here.
    pub screenshot: Option<PathBuf>,
    /// On exit, write the presented window image (with the overlay, if shown) here.
    pub screenshot_window: Option<PathBuf>,
    /// Scripted input ([`script`]), one command per line.
    pub script: String,
    /// Enable the validation layer and fail if it reports anything.
    pub validation: bool,
    /// The device name filter (as `--device`).
    pub device: Option<String>,
    /// Hide the overlay (key `h` toggles it).
    pub hide_overlay: bool,
    /// The folder the volume selector lists (default: the opened file's folder, else
    /// `../shared/volumes` beside the repository).
    pub volumes_dir: Option<PathBuf>,
    /// The paging flags (`--paged`, the budgets, the cache folder).
    pub paging: PagingOptions,
    /// Progressive refinement of a still view ([`refine`]; `vkvol view --no-refine` turns it
    /// off, and the still view is then the scene's one image, as `vkvol render` draws it).
    pub refine: bool,
}

/// Fails with a clear message when there is no display to open a window on.
///
/// # Errors
/// [`Error::Viewer`] when `DISPLAY` is unset (this build talks X11 only).
pub fn check_display() -> Result<()> {
    let set = |name: &str| std::env::var_os(name).is_some_and(|v| !v.is_empty());
    if set("DISPLAY") {
        return Ok(());
    }
    let hint = if set("WAYLAND_DISPLAY") {
        "a Wayland session without XWayland: this build of the viewer talks X11 only; \
         start XWayland or set DISPLAY"
    } else {
        "DISPLAY is not set; run it on an X display, or headless as \
         `xvfb-run -a vkvol view ...`"
    };
    Err(Error::Viewer(format!(
        "no display to open a window on: {hint}"
    )))
}

/// Runs the viewer until its window closes (or `frames` were presented).
///
/// # Errors
/// [`Error::Viewer`] without a display or for a bad script; device, file and Vulkan errors;
/// [`Error::Validation`] when validation was on and reported anything.
pub fn run(options: ViewerOptions) -> Result<()> {
    check_display()?;
    let commands = script::parse(&options.script)?;
    app::run(options, commands)
}
