//! `vkvol bench`: GPU ms per frame and samples per second for a benchmark set, with and without
//! empty-space skipping side by side, beside the device's sampling ceiling measured in the same
//! run (a pass that only takes the DVR rays' trilinear samples).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use vkvol::render::{Pass, Renderer, Timing, percentile};
use vkvol::scene::{MAX_IMAGE_SIDE, OneOrThree, Scene, SyntheticDesc};
use vkvol::transfer::{Point, TransferFunction};
use vkvol::volume::cache::Cache;
use vkvol::volume::synthetic::FieldKind;

use super::{GpuArgs, check_validation, load_scene};

/// Host memory the bench keeps for volumes shared between its runs.
const BENCH_CACHE_BYTES: u64 = 2 << 30;

/// Arguments of `vkvol bench`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scene files to time. Default: every preset in `scenes/` whose volume file is here (the
    /// real datasets), Marschner-Lobb at 256^3 and a sparse synthetic (a small opaque core in a
    /// 256^3 sphere field).
    scenes: Vec<PathBuf>,
    /// Image sides in pixels (square images), comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [512, 1024])]
    sizes: Vec<u32>,
    /// Timed dispatches per measurement (after 3 warm-up dispatches); the median is reported.
    #[arg(long, default_value_t = 20)]
    repeats: usize,
    /// Only these scenes of the default set (comma-separated names as printed).
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// Also write the table as CSV here.
    #[arg(long)]
    csv: Option<PathBuf>,
}

fn synthetic(kind: FieldKind, n: u32) -> Scene {
    let mut scene = Scene::builtin_default();
    scene.volume.synthetic = Some(SyntheticDesc {
        kind,
        n: OneOrThree::One(n),
        spacing: OneOrThree::One(1.0),
    });
    scene
}

fn default_scenes() -> Result<Vec<(String, Scene)>> {
    let mut out = vec![(
        "marschner_lobb_256".to_string(),
        synthetic(FieldKind::MarschnerLobb, 256),
    )];
    // Sparse: only d > 0.85 of the sphere field is visible, a core of radius 0.15 in U.
    let mut sparse = synthetic(FieldKind::Sphere, 256);
    sparse.model.rotation_deg = [0.0; 3];
    sparse.transfer_function = TransferFunction::Points(vec![
        Point {
            d: 0.0,
            rgba: [0.0; 4],
        },
        Point {
            d: 0.85,
            rgba: [0.0; 4],
        },
        Point {
            d: 1.0,
            rgba: [1.0, 0.8, 0.5, 0.6],
        },
    ]);
    out.push(("sparse_core_256".to_string(), sparse));
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let mut presets: Vec<PathBuf> = std::fs::read_dir(&dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    presets.sort();
    for path in presets {
        let scene = Scene::load(&path)?;
        let name = path.file_stem().map(|s| s.to_string_lossy().into_owned());
        // The dataset presets, not the isosurface and study scenes made from the same files.
        let dataset = |n: &str| !n.starts_with("iso_") && !n.starts_with("study_");
        match (scene.volume_path(), name) {
            (Some(volume), Some(name)) if volume.exists() && dataset(&name) => {
                out.push((name, scene));
            }
            (Some(volume), Some(name)) if dataset(&name) => {
                eprintln!("note: skipping {name}: {} not here", volume.display());
            }
            _ => {}
        }
    }
    Ok(out)
}

/// One line of the table.
struct Row {
    name: String,
    size: u32,
    pass: Pass,
    off: Timing,
    on: Timing,
    ceiling: Timing,
}

impl Row {
    fn speedup(&self) -> f64 {
        self.off.median_ms() / self.on.median_ms()
    }

    /// Samples per second without skipping, as a fraction of the ceiling's: how close the
    /// marcher itself comes to what the device can sample.
    fn of_ceiling(&self) -> f64 {
        self.off.samples_per_second() / self.ceiling.samples_per_second()
    }

    /// The naive marcher's samples over the time with skipping, as a fraction of the ceiling:
    /// above 1 where skipping beats the naive bound.
    fn effective_of_ceiling(&self) -> f64 {
        (self.off.samples as f64 / (self.on.median_ms() / 1e3)) / self.ceiling.samples_per_second()
    }
}

/// Runs `vkvol bench`.
pub fn run(gpu: &GpuArgs, args: Args) -> Result<()> {
    if args.repeats < 1 {
        bail!("--repeats: must be at least 1");
    }
    if args.sizes.is_empty() {
        bail!("--sizes: give at least one image side, e.g. --sizes 512,1024");
    }
    if let Some(&bad) = args
        .sizes
        .iter()
        .find(|&&s| !(1..=MAX_IMAGE_SIDE).contains(&s))
    {
        bail!("--sizes: {bad} is outside [1, {MAX_IMAGE_SIDE}] pixels");
    }
    if let Some(path) = &args.csv {
        vkvol::output::check_writable(path)?;
    }
    let scenes = if args.scenes.is_empty() {
        let mut all = default_scenes()?;
        if !args.only.is_empty() {
            let unknown: Vec<&String> = args
                .only
                .iter()
                .filter(|n| !all.iter().any(|(name, _)| name == *n))
                .collect();
            if !unknown.is_empty() {
                let known: Vec<&str> = all.iter().map(|(n, _)| n.as_str()).collect();
                bail!(
                    "--only: no scene named {} in the default set: {}",
                    unknown
                        .iter()
                        .map(|n| format!("`{n}`"))
                        .collect::<Vec<_>>()
                        .join(", "),
                    known.join(", ")
                );
            }
            all.retain(|(name, _)| args.only.contains(name));
        }
        all
    } else {
        if !args.only.is_empty() {
            bail!("--only picks from the default set: not with scene files");
        }
        args.scenes
            .iter()
            .map(|p| Ok((p.display().to_string(), load_scene(p)?)))
            .collect::<Result<Vec<_>>>()?
    };
    let cache = Cache::new(BENCH_CACHE_BYTES);
    let device = gpu.open()?;
    let mut renderer = Renderer::new(&device)?;
    println!("device: {} ({})", device.info.name, device.info.driver);
    println!(
        "median of {} dispatches after 3 warm-up ones, GPU timestamps; skip = empty-space skipping",
        args.repeats
    );
    println!(
        "{:<20} {:>5} {:>4} {:>10} {:>10} {:>7} {:>11} {:>11} {:>9} {:>9} {:>7} {:>8} {:>7}",
        "scene",
        "size",
        "pass",
        "ms_noskip",
        "ms_skip",
        "speedup",
        "samples",
        "samp_skip",
        "Ms/s",
        "ceil_Ms/s",
        "of_ceil",
        "eff_ceil",
        "fps"
    );
    let mut rows = Vec::new();
    for (name, scene) in &scenes {
        let volume = cache.load_scene(scene)?;
        renderer.upload_volume(&volume)?;
        let pass = Pass::for_scene(scene);
        for &size in &args.sizes {
            let mut scene = scene.clone();
            scene.camera.width = size;
            scene.camera.height = size;
            scene.render.empty_space_skipping = false;
            let off = renderer.time_pass(&scene, pass, 3, args.repeats)?;
            let ceiling = renderer.time_pass(&scene, Pass::Ceiling, 3, args.repeats)?;
            scene.render.empty_space_skipping = true;
            let on = renderer.time_pass(&scene, pass, 3, args.repeats)?;
            let row = Row {
                name: name.clone(),
                size,
                pass,
                off,
                on,
                ceiling,
            };
            print_row(&row);
            rows.push(row);
        }
    }
    if let Some(path) = &args.csv {
        vkvol::output::write_atomically(path, csv(&rows).as_bytes())?;
        println!("wrote {}", path.display());
    }
    drop(renderer);
    check_validation(device)
}

fn print_row(r: &Row) {
    println!(
        "{:<20} {:>5} {:>4} {:>10.3} {:>10.3} {:>7.2} {:>11} {:>11} {:>9.1} {:>9.1} {:>7.2} {:>8.2} {:>7.2}",
        r.name,
        r.size,
        r.pass.name(),
        r.off.median_ms(),
        r.on.median_ms(),
        r.speedup(),
        r.off.samples,
        r.on.samples,
        r.off.samples_per_second() / 1e6,
        r.ceiling.samples_per_second() / 1e6,
        r.of_ceiling(),
        r.effective_of_ceiling(),
        1e3 / r.on.median_ms()
    );
}

fn csv(rows: &[Row]) -> String {
    let mut out = String::from(
        "scene,width,height,pass,ms_noskip,ms_noskip_p10,ms_noskip_p90,ms_skip,ms_skip_p10,\
         ms_skip_p90,speedup,samples_noskip,samples_skip,samples_per_s_skip,ceiling_ms,\
         ceiling_samples,ceiling_samples_per_s,fraction_of_ceiling,effective_fraction_of_ceiling\n",
    );
    for r in rows {
        out.push_str(&format!(
            "{},{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{},{},{:.0},{:.4},{},{:.0},{:.4},{:.4}\n",
            r.name,
            r.size,
            r.size,
            r.pass.name(),
            r.off.median_ms(),
            percentile(&r.off.ms, 0.1),
            percentile(&r.off.ms, 0.9),
            r.on.median_ms(),
            percentile(&r.on.ms, 0.1),
            percentile(&r.on.ms, 0.9),
            r.speedup(),
            r.off.samples,
            r.on.samples,
            r.on.samples_per_second(),
            r.ceiling.median_ms(),
            r.ceiling.samples,
            r.ceiling.samples_per_second(),
            r.of_ceiling(),
            r.effective_of_ceiling()
        ));
    }
    out
}
