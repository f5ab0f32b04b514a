//! `vkvol render`: one scene to one PNG, on the GPU or the CPU reference, optionally timed.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

use vkvol::render::{OutputFormat, Pass, Renderer};
use vkvol::scene::{GradientFilter, Scene};

use super::{GpuArgs, check_validation};

/// Arguments of `vkvol render`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scene file (JSON, see SPEC.md). Without one, the built-in default scene.
    scene: Option<PathBuf>,
    /// Output PNG.
    #[arg(long, short, default_value = "out.png")]
    out: PathBuf,
    /// Render on the CPU reference renderer (f64) instead of the GPU.
    #[arg(long)]
    reference: bool,
    /// Time the pass: N dispatches after a warm-up; prints `gpu_ms_median=<ms> samples=<n>`.
    #[arg(long, value_name = "N")]
    repeat: Option<usize>,
    /// Override the image width.
    #[arg(long)]
    width: Option<u32>,
    /// Override the image height.
    #[arg(long)]
    height: Option<u32>,
    /// Override `iso.gradient_filter`: the sampler's weights or f32 weights from 8 texels.
    #[arg(long, value_enum, value_name = "FILTER")]
    gradient_filter: Option<FilterArg>,
    /// Box-filter the volume by K on each axis (overrides the scene's `volume.load.downsample`).
    #[arg(long, value_name = "K")]
    downsample: Option<u32>,
    /// Apply a study method (plain, corrected, preintegrated, ...-jitter, iso-r0, iso-r4,
    /// iso-exact; preintegrated2 with --reference only) to the scene at its step.
    #[arg(long, value_name = "METHOD")]
    method: Option<String>,
    /// Write the scene actually rendered (after overrides) as JSON.
    #[arg(long, value_name = "FILE")]
    save_scene: Option<PathBuf>,
}

/// `--gradient-filter` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum FilterArg {
    /// The sampler: 6 filtered reads (fixed-point weights on most GPUs).
    Hardware,
    /// 8 texel fetches per read, interpolated with f32 weights.
    Exact,
}

/// Runs `vkvol render`.
pub fn run(gpu: &GpuArgs, args: Args) -> Result<()> {
    let mut scene = match &args.scene {
        Some(path) => Scene::load(path)?,
        None => Scene::builtin_default(),
    };
    if let Some(w) = args.width {
        scene.camera.width = w;
    }
    if let Some(h) = args.height {
        scene.camera.height = h;
    }
    if let Some(filter) = args.gradient_filter {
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
    }
    let mut cpu_method = None;
    if let Some(name) = &args.method {
        let method: vkvol::study::method::Method = name.parse()?;
        scene = method.apply(&scene, scene.render.step)?;
        if method.cpu_only() {
            if !args.reference {
                bail!("--method {method} has no GPU pass: add --reference");
            }
            cpu_method = Some(method);
        }
    }
    scene.validate()?;
    if args.repeat == Some(0) {
        bail!("--repeat must be at least 1");
    }
    if let Some(path) = &args.save_scene {
        std::fs::write(path, scene.to_json())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let volume = vkvol::load_scene_volume(&scene)?;
    if args.reference {
        let frame = match cpu_method {
            Some(_) => vkvol::reference::render_preintegrated(
                &scene,
                &volume,
                vkvol::reference::SegmentModel::Quadratic,
                None,
            ),
            None => vkvol::reference::render(&scene, &volume),
        };
        frame.save_png(&args.out, true)?;
        println!("wrote {} (CPU reference)", args.out.display());
        return Ok(());
    }
    let device = gpu.open()?;
    let mut renderer = Renderer::new(&device)?;
    renderer.upload_volume(&volume)?;
    let rendered = renderer.render(&scene, OutputFormat::Rgba8)?;
    rendered.frame.save_png(&args.out, true)?;
    println!(
        "wrote {} ({}x{}, {:.3} ms on {}, {} samples)",
        args.out.display(),
        scene.camera.width,
        scene.camera.height,
        rendered.gpu_ms,
        device.info.name,
        rendered.samples
    );
    if let Some(n) = args.repeat {
        let pass = Pass::for_scene(&scene);
        let timing = renderer.time_pass(&scene, pass, 3, n)?;
        println!(
            "gpu_ms_median={:.4} samples={}",
            timing.median_ms(),
            timing.samples
        );
    }
    check_validation(&device)
}
