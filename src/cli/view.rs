//! `vkvol view`: the interactive viewer, and its headless mode for tests (`--frames`,
//! `--screenshot`, `--script`).

use std::path::PathBuf;

use anyhow::{Context, Result, anyhow, bail};

use vkvol::viewer::{self, ViewerOptions};

use super::{GpuArgs, INSTALL_VULKAN};

/// Arguments of `vkvol view`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A scene (.json) or a volume file. Without one, the built-in default scene.
    file: Option<PathBuf>,
    /// Present N frames (after the volume is shown and the script has run), then exit.
    #[arg(long, value_name = "N")]
    frames: Option<u32>,
    /// Present until the view is complete (a streamed volume: every brick its full-scale frame
    /// reads is resident, at full scale; a volume held whole: its image shown), then exit; fail
    /// if it is not after N frames (after the volume is shown and the script has run).
    #[arg(long, value_name = "N", conflicts_with = "frames")]
    until_complete: Option<u32>,
    /// On exit, write the rendered image (the pixels `vkvol render` gives) as PNG.
    #[arg(long, value_name = "PNG")]
    screenshot: Option<PathBuf>,
    /// On exit, write the window as presented (with the overlay unless hidden) as PNG.
    #[arg(long, value_name = "PNG")]
    screenshot_window: Option<PathBuf>,
    /// Scripted input, one command per line (drag, wheel, key, resize, frames, screenshot,
    /// save, open).
    #[arg(long, value_name = "FILE")]
    script: Option<PathBuf>,
    /// One scripted command, e.g. `--input "drag 100 100 150 120"` (repeatable; after
    /// --script).
    #[arg(long, value_name = "COMMAND")]
    input: Vec<String>,
    /// Start with the overlay hidden (key h toggles it).
    #[arg(long)]
    no_overlay: bool,
    /// The folder the volume selector lists (default: the opened file's folder, else
    /// ../shared/volumes beside the repository).
    #[arg(long, value_name = "DIR")]
    volumes: Option<PathBuf>,
    #[command(flatten)]
    paging: super::paging::PagingArgs,
    /// Progressive refinement: a still view keeps drawing jittered frames and shows their mean
    /// until it settles (the default in interactive use; headless runs, with --frames,
    /// --screenshot, --script or --input, draw the scene's one image unless this is given).
    #[arg(long, conflicts_with = "no_refine")]
    refine: bool,
    /// No progressive refinement, even in interactive use.
    #[arg(long)]
    no_refine: bool,
}

/// Runs `vkvol view`.
pub fn run(gpu: &GpuArgs, args: Args) -> Result<()> {
    if gpu.wants_reference() {
        bail!(
            "--device reference: the viewer needs Vulkan (`vkvol render --device reference` \
             draws on the CPU)"
        );
    }
    args.paging.check()?;
    let mut script = match &args.script {
        Some(path) => std::fs::read_to_string(path)
            .with_context(|| format!("reading the script {}", path.display()))?,
        None => String::new(),
    };
    for line in &args.input {
        script.push('\n');
        script.push_str(line);
    }
    let headless =
        args.frames.is_some() || args.until_complete.is_some() || args.screenshot.is_some();
    let refine = args.refine || !(args.no_refine || headless || !script.trim().is_empty());
    let frames = match (args.frames.or(args.until_complete), headless) {
        (Some(n), _) => Some(n),
        // A screenshot without a frame count: one frame is enough.
        (None, true) => Some(1),
        (None, false) => None,
    };
    viewer::run(ViewerOptions {
        open: args.file,
        frames,
        until_complete: args.until_complete.is_some(),
        screenshot: args.screenshot,
        screenshot_window: args.screenshot_window,
        script,
        validation: gpu.validate,
        device: gpu.device.clone(),
        hide_overlay: args.no_overlay,
        volumes_dir: args.volumes,
        paging: viewer::PagingOptions {
            paged: args.paging.paged,
            gpu_mib: args.paging.gpu_budget,
            host_mib: args.paging.host_budget,
            cache_dir: args.paging.cache_dir,
        },
        refine,
    })
    .map_err(|e| match e.means_no_vulkan() && gpu.device.is_none() {
        true => anyhow!(
            "the viewer needs Vulkan ({e}); install it with `{INSTALL_VULKAN}` \
             (`vkvol render` draws without it, on the CPU)"
        ),
        false => e.into(),
    })
}
