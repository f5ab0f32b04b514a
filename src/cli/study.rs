//! `vkvol study`: a step-length sweep of one scene over several methods, with CSV, charts,
//! images and a summary written to a folder.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};

use vkvol::render::Renderer;
use vkvol::study::method::Method;
use vkvol::study::sweep::{self, SweepDesc};
use vkvol::study::{caps, charts, report};

use super::{GpuArgs, check_validation, flag_error, load_scene, progress};

/// Arguments of `vkvol study`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scene file (JSON, see SPEC.md).
    scene: PathBuf,
    /// Steps as MIN:MAX:COUNT, spaced evenly in log scale.
    #[arg(long, default_value = "0.002:0.05:7")]
    steps: String,
    /// Comma-separated methods: plain, corrected, preintegrated, preintegrated2 (CPU only),
    /// plain-jitter, corrected-jitter, preintegrated-jitter, integral-1 and integral-4
    /// (`render.integral_error` 1/255 and 4/255 from each step; DVR scenes), accumulate-N
    /// (the mean of N blue-noise jittered corrected frames, N in 1..=1024, timed as N
    /// frames; DVR scenes); iso-r0, iso-r4, iso-exact (iso).
    #[arg(long, default_value = "plain,corrected,preintegrated")]
    methods: String,
    /// Output folder (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Image side in pixels (square), overriding the scene's camera size.
    #[arg(long)]
    size: Option<u32>,
    /// Timed dispatches per run (after one warm-up).
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// The ground truth's step (DVR: its first quadrature sub-step) is the smallest step
    /// divided by this (at least 8).
    #[arg(long, default_value_t = 8.0)]
    truth_divisor: f64,
}

/// Parses `MIN:MAX:COUNT`.
fn parse_steps(text: &str) -> Result<Vec<f64>> {
    let parts: Vec<&str> = text.split(':').collect();
    let [min, max, count] = parts.as_slice() else {
        bail!("--steps {text}: expected MIN:MAX:COUNT, e.g. 0.002:0.05:7");
    };
    let min: f64 = min
        .trim()
        .parse()
        .with_context(|| format!("--steps MIN `{min}`"))?;
    let max: f64 = max
        .trim()
        .parse()
        .with_context(|| format!("--steps MAX `{max}`"))?;
    let count: usize = count
        .trim()
        .parse()
        .with_context(|| format!("--steps COUNT `{count}`"))?;
    sweep::log_steps(min, max, count).map_err(|e| flag_error("--steps", e))
}

/// The file name of a run's image.
fn image_name(method: Method, step: f64) -> String {
    format!("{method}_step{step:.5}.png")
}

/// Runs `vkvol study`.
pub fn run(gpu: &GpuArgs, args: Args) -> Result<()> {
    let mut scene = load_scene(&args.scene)?;
    if let Some(n) = args.size {
        scene.camera.width = n;
        scene.camera.height = n;
        scene.validate().map_err(|e| flag_error("--size", e))?;
    }
    let steps = parse_steps(&args.steps)?;
    let methods = Method::parse_list(&args.methods).map_err(|e| flag_error("--methods", e))?;
    for m in &methods {
        // Fails early, with the method's name, when a method does not fit the scene.
        m.apply(&scene, steps[0]).map_err(|e| match e {
            vkvol::Error::Scene { ref key, .. } if key == "render.mode" => {
                flag_error("--methods", e)
            }
            other => other.into(),
        })?;
    }
    if args.truth_divisor < 8.0 {
        bail!("--truth-divisor {} is below 8", args.truth_divisor);
    }
    let images = args.out.join("images");
    std::fs::create_dir_all(&images).with_context(|| format!("creating {}", images.display()))?;
    let name = args
        .scene
        .file_stem()
        .map_or("scene".into(), |s| s.to_string_lossy().into_owned());

    let volume = vkvol::load_scene_volume(&scene)?;
    eprintln!(
        "ground truth: CPU reference, step {:.6} ({}x{})...",
        steps[0] / args.truth_divisor,
        scene.camera.width,
        scene.camera.height
    );
    let truth = sweep::ground_truth(&scene, &volume, steps[0], args.truth_divisor)?;
    match truth.error {
        Some(e) => eprintln!(
            "ground truth took {:.1} s, estimated error (RMSE) {e:.1e}",
            truth.seconds
        ),
        None => eprintln!("ground truth took {:.1} s", truth.seconds),
    }
    truth
        .frame
        .save_png(&images.join("ground_truth.png"), true)?;

    let device = gpu.open()?;
    let mut renderer = Renderer::new(&device)?;
    renderer.upload_volume(&volume)?;
    let desc = SweepDesc {
        steps,
        methods: methods.clone(),
        warmup: 1,
        repeats: args.repeats,
        truth_divisor: args.truth_divisor,
    };
    let runs = sweep::run(
        &mut renderer,
        &scene,
        &volume,
        &desc,
        &truth.frame,
        &mut progress(Instant::now()),
    )?;
    if let Some(ms) = renderer.preint_build_ms() {
        eprintln!("pre-integration table: built on the CPU in {ms:.1} ms (last build)");
    }
    for r in &runs {
        r.frame
            .save_png(&images.join(image_name(r.method, r.step)), true)?;
    }
    let floors = if scene.render.mode == vkvol::scene::Mode::Dvr {
        eprintln!("floors: CPU reference of each GPU method at the smallest step...");
        sweep::floors(&runs, &scene, &volume)?
    } else {
        Vec::new()
    };
    let orders = report::fit_orders(&runs, &methods, truth.error.unwrap_or(0.0), &floors);
    let boundaries = caps::boundaries(&scene, &volume);
    let orders = Orders {
        caps: (
            caps::note(boundaries),
            orders
                .iter()
                .map(|o| caps::order_cap(o, boundaries))
                .collect(),
        ),
        fits: orders,
    };
    write_outputs(
        &args.out, &name, &runs, &methods, &truth, &renderer, &orders,
    )?;
    drop(renderer);
    check_validation(device)
}

/// The fitted orders and what caps each (a note, then one sentence per fit).
struct Orders {
    fits: Vec<report::OrderFit>,
    caps: (String, Vec<String>),
}

fn write_outputs(
    out: &Path,
    name: &str,
    runs: &[sweep::Run],
    methods: &[Method],
    truth: &sweep::GroundTruth,
    renderer: &Renderer,
    orders: &Orders,
) -> Result<()> {
    report::write(&out.join("study.csv"), &report::csv(runs))?;
    if let Err(why) = charts::font_status() {
        eprintln!("warning: {why}");
    }
    charts::write_all(
        out,
        &charts::ChartDesc {
            runs,
            methods,
            title: name,
            orders: &orders.fits,
            truth_error: truth.error,
        },
    )?;
    let device = renderer.device();
    let device_name = format!("{} ({})", device.info.name, device.info.driver);
    let first = runs
        .first()
        .map_or((0, 0), |r| (r.frame.width, r.frame.height));
    let summary = report::summary(
        runs,
        &report::SummaryDesc {
            scene: name,
            device: &device_name,
            size: first,
            truth,
            methods,
            preint_build_ms: renderer.preint_build_ms(),
            orders: &orders.fits,
            caps: Some(orders.caps.clone()),
        },
    );
    report::write(&out.join("summary.md"), &summary)?;
    println!(
        "wrote {}: study.csv, summary.md, psnr_vs_step, rmse_vs_step and rmse_vs_time (.png, .svg), images/",
        out.display()
    );
    Ok(())
}
