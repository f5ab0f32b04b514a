//! `vkvol render`: one scene (or a volume file) to one image, on the GPU or the CPU reference,
//! optionally timed; with `--turntable N` or `--sweep-clip N` an animation ([`super::animate`]).
//! A volume that must be paged, or is asked to be, renders through the brick pool (`paged`).
//!
//! Everything the user gave is checked before any GPU work: the scene, the flags (errors name
//! the flag), the output's folder and format.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Result, anyhow, bail};

use vkvol::output::{self, ColorSpace, OutputDesc};
use vkvol::policy::integral;
use vkvol::render::{OutputFormat, Pass, Renderer, stride};
use vkvol::scene::jitter::FrameOffset;
use vkvol::scene::{GradientFilter, Mode, Scene, camera};
use vkvol::transfer::presets;
use vkvol::volume::bricks::MemoryPyramid;

use super::animate::{self, Animation};
use super::paging::PagingArgs;
use super::{GpuArgs, check_validation, flag_error, load_scene, warn};

mod paged;

/// Arguments of `vkvol render`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scene file (JSON, see SPEC.md) or a volume file (its preset, else a transfer function
    /// from its histogram). Without one, the built-in default scene.
    scene: Option<PathBuf>,
    /// Output image: `.png`, `.exr` (float); animations `.gif` or a pattern `frames/%03d.png`.
    #[arg(long, short, default_value = "out.png")]
    out: PathBuf,
    /// Render on the CPU reference renderer (f64) instead of the GPU (as `--device reference`;
    /// also where this machine has no Vulkan).
    #[arg(long)]
    reference: bool,
    /// Progressive refinement, headless: the mean of N jittered frames, each reading the
    /// scene's noise (blue noise where it has none) at its own offset.
    #[arg(long, value_name = "N")]
    accumulate: Option<u32>,
    /// Time the pass: N dispatches after a warm-up; prints `gpu_ms_median=<ms> samples=<n>`
    /// (a paged volume: N exact frames, and `passes=<n>`, the most one took).
    #[arg(long, value_name = "N")]
    repeat: Option<usize>,
    /// Override the image width.
    #[arg(long)]
    width: Option<u32>,
    /// Override the image height.
    #[arg(long)]
    height: Option<u32>,
    /// Override the image size, `WxH` (e.g. `800x600`).
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    size: Option<[u32; 2]>,
    /// Orbit the scene's camera around its target by DEG about the up axis (positive: the
    /// camera moves to its right).
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    azimuth: Option<f64>,
    /// Raise the scene's camera by DEG towards the up axis (negative: lower it).
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    elevation: Option<f64>,
    /// Move the camera towards its target: the distance is divided by F (2 = twice as close).
    #[arg(long, value_name = "F", allow_negative_numbers = true)]
    zoom: Option<f64>,
    /// Replace the transfer function by a named preset (see --list-tf).
    #[arg(long, value_name = "NAME")]
    tf: Option<String>,
    /// List the transfer-function presets and exit.
    #[arg(long)]
    list_tf: bool,
    /// Override `iso.gradient_filter` (isosurfaces and shaded DVR): the sampler's weights or
    /// f32 weights from 8 texels.
    #[arg(long, value_enum, value_name = "FILTER")]
    gradient_filter: Option<FilterArg>,
    /// Box-filter the volume by K on each axis (overrides the scene's `volume.load.downsample`).
    #[arg(long, value_name = "K")]
    downsample: Option<u32>,
    /// Apply a study method (plain, corrected, preintegrated, ...-jitter, iso-r0, iso-r4,
    /// iso-exact; preintegrated2 with --reference only) to the scene at its step.
    #[arg(long, value_name = "METHOD")]
    method: Option<String>,
    /// Print the image's estimated error against the integral (SPEC 3c: RMSE and p99 in
    /// 1/255) and how it was estimated (Richardson on probes at steps h, h/2, h/4).
    #[arg(long)]
    estimate_error: bool,
    /// Write the scene actually rendered (after overrides) as JSON; its volume path resolves
    /// from the saved file's folder.
    #[arg(long, value_name = "FILE")]
    save_scene: Option<PathBuf>,
    /// Render N views around the target (one GPU upload): `--out spin.gif` or
    /// `--out frames/%03d.png`.
    #[arg(long, value_name = "N")]
    turntable: Option<usize>,
    /// Render N frames with the clip plane swept through the volume (the scene's plane
    /// normal, or +z when clipping is off).
    #[arg(long, value_name = "N")]
    sweep_clip: Option<usize>,
    /// Animation frame time in milliseconds (GIF).
    #[arg(long, value_name = "MS", default_value_t = 80)]
    frame_ms: u32,
    /// PNG bits per channel: 8 or 16.
    #[arg(long, value_name = "BITS", default_value_t = 8)]
    bits: u8,
    /// Alpha from the accumulated opacity instead of compositing over the background.
    #[arg(long)]
    transparent: bool,
    /// What the PNG declares: `srgb` (an sRGB chunk: shown as the viewer shows it) or
    /// `linear` (gAMA 1.0).
    #[arg(long, value_enum, default_value = "srgb")]
    color_space: ColorArg,
    #[command(flatten)]
    paging: PagingArgs,
}

/// `--gradient-filter` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum FilterArg {
    /// The sampler: 6 filtered reads (fixed-point weights on most GPUs).
    Hardware,
    /// 8 texel fetches per read, interpolated with f32 weights.
    Exact,
}

/// `--color-space` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum ColorArg {
    /// An sRGB chunk.
    Srgb,
    /// gAMA 1.0.
    Linear,
}

/// Parses `WxH`.
fn parse_size(text: &str) -> Result<[u32; 2], String> {
    let (w, h) = text
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("`{text}` is not WxH, e.g. 800x600"))?;
    let n = |s: &str| {
        s.trim()
            .parse::<u32>()
            .map_err(|_| format!("`{s}` in `{text}` is not a whole number"))
    };
    Ok([n(w)?, n(h)?])
}

/// The most frames `--accumulate` averages.
const MAX_ACCUMULATE: u32 = 4096;

/// Samples per ray above which a render says it is starting (it may take a while).
const SLOW_SAMPLES_PER_RAY: f64 = 2000.0;

/// Prints the presets.
fn list_presets() {
    for p in presets::all() {
        println!("{:<16} {}", p.name, p.description);
    }
}

/// The scene the arguments ask for, before the overrides, and the volume if it was loaded.
fn open_input(args: &Args) -> Result<(Scene, Option<vkvol::volume::Volume>)> {
    let Some(path) = &args.scene else {
        return Ok((Scene::builtin_default(), None));
    };
    let url = vkvol::volume::zarr::is_url(&path.to_string_lossy());
    if !url && !path.exists() {
        bail!("{}: no such file", path.display());
    }
    if !url && vkvol::open::is_scene_file(path) {
        return Ok((load_scene(path)?, None));
    }
    let opened = vkvol::open::scene_for_volume(path, None, &vkvol::open::scenes_dir())?;
    println!("{}: {}", path.display(), opened.how);
    Ok((opened.scene, opened.volume))
}

/// The camera flags: orbit about the target, then zoom.
fn apply_camera(scene: &mut Scene, args: &Args) -> Result<()> {
    if let Some(z) = args.zoom
        && !(z.is_finite() && z > 0.0)
    {
        bail!("--zoom: {z} must be a number above 0");
    }
    for (flag, v) in [("--azimuth", args.azimuth), ("--elevation", args.elevation)] {
        if let Some(v) = v
            && !v.is_finite()
        {
            bail!("{flag}: {v} is not a number of degrees");
        }
    }
    camera::orbit(
        &mut scene.camera,
        args.azimuth.unwrap_or(0.0),
        args.elevation.unwrap_or(0.0),
        args.zoom.unwrap_or(1.0),
    )
    .map_err(|reason| anyhow!("--elevation: {reason}"))
}

/// Applies every override flag, then validates; errors name the flag.
fn apply_overrides(scene: &mut Scene, args: &Args) -> Result<()> {
    let size_flag = |key: &str| match (args.size.is_some(), key) {
        (true, _) => "--size",
        (false, "camera.height") => "--height",
        _ => "--width",
    };
    if let Some([w, h]) = args.size {
        scene.camera.width = w;
        scene.camera.height = h;
    }
    if let Some(w) = args.width {
        scene.camera.width = w;
    }
    if let Some(h) = args.height {
        scene.camera.height = h;
    }
    if args.size.is_some() || args.width.is_some() || args.height.is_some() {
        scene.validate().map_err(|e| match e {
            vkvol::Error::Scene { ref key, .. } if key.starts_with("camera.") => {
                let flag = size_flag(key);
                flag_error(flag, e)
            }
            other => other.into(),
        })?;
    }
    apply_camera(scene, args)?;
    if let Some(name) = &args.tf {
        scene.transfer_function = presets::lookup(name).map_err(|e| anyhow!("--tf: {e}"))?;
        if scene.render.classification == vkvol::scene::Classification::Gray {
            warn(
                "--tf: this scene's render.classification is `gray`, which does not use the \
                 transfer function",
            );
        }
    }
    if let Some(filter) = args.gradient_filter {
        let uses_gradients = scene.render.mode == Mode::Iso
            || (scene.render.mode == Mode::Dvr && scene.render.shading.is_some());
        if !uses_gradients {
            warn(&format!(
                "--gradient-filter changes isosurfaces and shaded DVR only (render.mode `iso`, \
                 or render.shading set); this scene is `{}` without shading: ignored",
                scene.render.mode.name()
            ));
        }
        scene.iso.gradient_filter = match filter {
            FilterArg::Hardware => GradientFilter::Hardware,
            FilterArg::Exact => GradientFilter::Exact,
        };
    }
    if let Some(k) = args.downsample {
        scene
            .volume
            .load
            .get_or_insert_with(Default::default)
            .downsample = Some(k);
        scene
            .validate()
            .map_err(|e| flag_error("--downsample", e))?;
        scene
            .load_options()
            .map_err(|e| flag_error("--downsample", e))?;
    }
    if let Some(name) = &args.method {
        let method: vkvol::study::method::Method =
            name.parse().map_err(|e| flag_error("--method", e))?;
        if method.cpu_only() && !args.reference {
            bail!("--method {method} has no GPU pass: add --reference");
        }
        *scene = method
            .apply(scene, scene.render.step)
            .map_err(|e| flag_error("--method", e))?;
    }
    if args.accumulate.is_some() && !scene.render.jitter.is_on() {
        // Frames without jitter are all the same image.
        scene.render.jitter = vkvol::scene::Jitter::BlueNoise;
        println!("--accumulate: the scene has no jitter; its frames use blue noise");
    }
    if args.transparent {
        // Colour is then C alone (premultiplied); the output divides by A where needed.
        scene.background = [0.0; 3];
    }
    scene.validate()?;
    Ok(())
}

/// Checks the output flags before any work; the animation asked for, if any.
fn check_outputs(args: &Args) -> Result<Option<Animation>> {
    if args.repeat == Some(0) {
        bail!("--repeat: must be at least 1");
    }
    if let Some(n) = args.accumulate
        && !(1..=MAX_ACCUMULATE).contains(&n)
    {
        bail!("--accumulate: {n} frames is outside [1, {MAX_ACCUMULATE}]");
    }
    if args.bits != 8 && args.bits != 16 {
        bail!("--bits: {} is not 8 or 16", args.bits);
    }
    let animation = match (args.turntable, args.sweep_clip) {
        (Some(_), Some(_)) => bail!("--turntable and --sweep-clip: choose one"),
        (Some(n), None) => Some(Animation::Turntable(n)),
        (None, Some(n)) => Some(Animation::SweepClip(n)),
        (None, None) => None,
    };
    if let Some(a) = animation {
        if a.frames() < 1 || a.frames() > animate::MAX_FRAMES {
            bail!(
                "{}: {} frames is outside [1, {}]",
                a.flag(),
                a.frames(),
                animate::MAX_FRAMES
            );
        }
        if args.repeat.is_some() || args.accumulate.is_some() {
            bail!(
                "--repeat and --accumulate make one image: not with {}",
                a.flag()
            );
        }
        animate::check_out(&args.out, a)?;
    } else {
        output::check_output(&args.out, false)?;
    }
    let kind = output::image_kind(&output::frame_path(&args.out, 0).unwrap_or(args.out.clone()))?;
    if args.bits == 16 && kind != output::ImageKind::Png {
        bail!("--bits 16: only PNG has 16-bit output (EXR is always 32-bit float)");
    }
    if let Some(path) = &args.save_scene {
        output::check_writable(path)?;
    }
    Ok(animation)
}

/// Runs `vkvol render`.
pub fn run(gpu: &GpuArgs, args: Args) -> Result<()> {
    if args.list_tf {
        list_presets();
        return Ok(());
    }
    let animation = check_outputs(&args)?;
    args.paging.check()?;
    let (mut scene, loaded) = open_input(&args)?;
    apply_overrides(&mut scene, &args)?;
    let desc = OutputDesc {
        bits16: args.bits == 16,
        transparent: args.transparent,
        color_space: match args.color_space {
            ColorArg::Srgb => ColorSpace::Srgb,
            ColorArg::Linear => ColorSpace::Linear,
        },
    };
    if let Some(path) = &args.save_scene {
        scene.save(path)?;
    }
    // The GPU where there is one; the CPU reference when asked (`--reference`, `--device
    // reference`) or where this machine has no Vulkan (said in one line).
    let device = match args.reference {
        true => None,
        false => gpu.open_or_reference()?,
    };
    if device.is_none() && args.repeat.is_some() {
        bail!("--repeat times GPU dispatches: it needs a Vulkan device");
    }
    // Paging is decided from the volume's header, before any voxel is generated or read.
    let paged = match &device {
        Some(device) if loaded.is_none() => paged::source(device, &scene, &args.paging)?,
        Some(_) => None,
        None => {
            if loaded.is_none() {
                paged::refuse_unholdable(&scene, &args.paging)?;
            }
            None
        }
    };
    if let Some((source, reason)) = paged {
        // The paged render owns the device from here (it checks validation as it drops it).
        let device = device.ok_or_else(|| anyhow!("a paged volume needs a Vulkan device"))?;
        return paged::render(device, &scene, source, &args, &desc, &reason, animation);
    }
    let volume = match loaded {
        Some(v) if args.downsample.is_none() => v,
        _ => vkvol::load_scene_volume(&scene)?,
    };
    announce_slow(&scene, volume.extent());
    // A format read only whole pages from memory (`--paged`, `render.lod`, or past the device).
    let reason = match &device {
        Some(device) => args.paging.reason(&scene, &volume, &device.info)?,
        None => None,
    };
    if let Some(reason) = reason {
        let device = device.ok_or_else(|| anyhow!("a paged volume needs a Vulkan device"))?;
        let name = args
            .scene
            .as_ref()
            .map_or("the built-in scene's volume".into(), |p| {
                p.display().to_string()
            });
        let source = Arc::new(MemoryPyramid::new(name, Arc::new(volume)));
        return paged::render(device, &scene, source, &args, &desc, &reason, animation);
    }
    if let Some(a) = animation {
        return animate::run(device, &scene, &volume, a, &args.out, &desc, args.frame_ms);
    }
    let Some(device) = device else {
        let cpu_method = match &args.method {
            Some(name) => Some(name.parse::<vkvol::study::method::Method>()?),
            None => None,
        }
        .filter(|m| m.cpu_only());
        let frame = match (cpu_method, args.accumulate) {
            (Some(_), _) => vkvol::reference::render_preintegrated(
                &scene,
                &volume,
                vkvol::reference::SegmentModel::Quadratic,
                None,
            ),
            (None, Some(n)) => vkvol::reference::render_accumulated(&scene, &volume, n),
            (None, None) => vkvol::reference::render(&scene, &volume),
        };
        output::save_frame(&frame, &args.out, &desc)?;
        println!("wrote {} (CPU reference)", args.out.display());
        let choice = vkvol::reference::integral_choice(&scene, &volume);
        if let Some(c) = choice {
            println!("{}", integral_line(&scene, &c));
        }
        if args.estimate_error {
            let e = match choice {
                Some(c) => c.estimate,
                None => vkvol::reference::estimate_error(&scene, &volume),
            };
            println!("{}", estimate_line(&scene, &e));
        }
        return Ok(());
    };
    let format = output_format(&desc, &args)?;
    let mut renderer = Renderer::new(&device)?;
    renderer.upload_volume(&volume)?;
    let rendered = match args.accumulate {
        Some(n) => accumulate(&mut renderer, &scene, n)?,
        None => renderer.render(&scene, format)?,
    };
    output::save_frame(&rendered.frame, &args.out, &desc)?;
    println!(
        "wrote {} ({}x{}, {:.3} ms on {}, {} samples)",
        args.out.display(),
        scene.camera.width,
        scene.camera.height,
        rendered.gpu_ms,
        device.info.name,
        rendered.samples
    );
    if let Some(n) = args.accumulate {
        println!("the mean of {n} frames (time and samples: their sums)");
    }
    if stride::applies(&scene) {
        println!(
            "adaptive steps (adaptive_error {}): {}",
            scene.render.adaptive_error,
            renderer.adaptive_steps(&scene)?.describe()
        );
    }
    if let Some(c) = renderer.integral_choice(&scene)? {
        println!("{}", integral_line(&scene, &c));
    }
    if args.estimate_error {
        let e = renderer.estimate_error(&scene)?;
        println!("{}", estimate_line(&scene, &e));
    }
    if let Some(n) = args.repeat {
        let pass = Pass::for_scene(&scene);
        let timing = renderer.time_pass(&scene, pass, 3, n)?;
        println!(
            "gpu_ms_median={:.4} samples={}",
            timing.median_ms(),
            timing.samples
        );
    }
    drop(renderer);
    check_validation(device)
}

/// The output image's format: 32-bit float for 16-bit PNGs and OpenEXR, else 8-bit.
fn output_format(desc: &OutputDesc, args: &Args) -> Result<OutputFormat> {
    Ok(
        if desc.bits16 || output::image_kind(&args.out)? == output::ImageKind::Exr {
            OutputFormat::Rgba32f
        } else {
            OutputFormat::Rgba8
        },
    )
}

/// `render.integral_error`'s line: what it chose ([`integral::Choice::describe`]).
fn integral_line(scene: &Scene, c: &integral::Choice) -> String {
    c.describe(scene.render.integral_error, scene.render.step)
}

/// The `--estimate-error` line.
fn estimate_line(scene: &Scene, e: &integral::Estimate) -> String {
    let probe = integral::probe_size(scene.camera.width, scene.camera.height);
    format!(
        "estimated error against the integral: {}",
        e.describe(probe)
    )
}

/// The mean of `n` frames of `scene`, frame `i` reading its noise at [`FrameOffset::frame`]:
/// accumulated in f64 from float frames; its time and samples are the sums over the frames.
fn accumulate(renderer: &mut Renderer, scene: &Scene, n: u32) -> Result<vkvol::render::Rendered> {
    accumulate_frames(n, |offset| {
        Ok(renderer.at_frame_offset(offset, |r| r.render(scene, OutputFormat::Rgba32f))?)
    })
}

/// The mean of the `n` float frames `draw` renders, each given its noise's offset, with the
/// sums of their times and samples; prints how the running mean converges towards the last.
fn accumulate_frames(
    n: u32,
    mut draw: impl FnMut(FrameOffset) -> Result<vkvol::render::Rendered>,
) -> Result<vkvol::render::Rendered> {
    let mut sum = vkvol::frame::Accumulation::default();
    let (mut gpu_ms, mut samples, mut flags) = (0.0, 0, 0);
    // The running mean at each power of two, to say how it converges towards the last.
    let mut means = Vec::new();
    for i in 0..n {
        let one = draw(FrameOffset::frame(i))?;
        sum.add(&one.frame);
        gpu_ms += one.gpu_ms;
        samples += one.samples;
        flags = one.flags;
        if sum.count().is_power_of_two() && sum.count() < n {
            means.push((sum.count(), gpu_ms, sum.mean()));
        }
    }
    let last = sum.mean();
    for (k, ms, mean) in &means {
        if let Some(d) = vkvol::frame::compare(mean, &last, 1.0) {
            println!(
                "accumulate frames={k} gpu_ms={ms:.1} rmse_to_mean_of_{n}={:.6} ({:.2} levels)",
                d.rmse,
                d.rmse * 255.0
            );
        }
    }
    Ok(vkvol::render::Rendered {
        frame: last,
        gpu_ms,
        samples,
        flags,
    })
}

/// Says on stderr that a render starts when its rays are long (a tiny step): one dispatch has
/// no progress to show, but the user should know it is working.
fn announce_slow(scene: &Scene, extent: [f64; 3]) {
    let diagonal = 2.0 * scene.model.scale * extent.iter().map(|e| e * e).sum::<f64>().sqrt();
    let per_ray = (diagonal / scene.render.step).min(f64::from(scene.render.max_steps));
    if per_ray > SLOW_SAMPLES_PER_RAY {
        eprintln!(
            "rendering {}x{} at step {} (up to {:.0} samples per ray)...",
            scene.camera.width, scene.camera.height, scene.render.step, per_ray
        );
    }
}
