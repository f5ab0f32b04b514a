//! `vkvol bench`: GPU ms per frame and samples per second for benchmark scenes, beside the
//! device's sampling ceiling measured in the same run.

use std::path::PathBuf;

use anyhow::{Context, Result};

use vkvol::render::{Pass, Renderer, Timing, percentile};
use vkvol::scene::{OneOrThree, Scene, SyntheticDesc};
use vkvol::volume::synthetic::FieldKind;

use super::{GpuArgs, check_validation};

/// Arguments of `vkvol bench`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scene files to time (default: Marschner-Lobb at 256^3, and Engine.pvm when the shared
    /// volumes folder is at ../shared/volumes or VKVOL_VOLUMES).
    scenes: Vec<PathBuf>,
    /// Image side in pixels (square images).
    #[arg(long, default_value_t = 512)]
    size: u32,
    /// Timed dispatches per pass (after 3 warm-up dispatches).
    #[arg(long, default_value_t = 20)]
    repeats: usize,
    /// Also write the table as CSV here.
    #[arg(long)]
    csv: Option<PathBuf>,
}

fn default_scenes() -> Vec<(String, Scene)> {
    let mut ml = Scene::builtin_default();
    ml.volume.synthetic = Some(SyntheticDesc {
        kind: FieldKind::MarschnerLobb,
        n: OneOrThree::One(256),
        spacing: OneOrThree::One(1.0),
    });
    let mut out = vec![("marschner_lobb_256".to_string(), ml)];
    let dir = std::env::var("VKVOL_VOLUMES")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from("../shared/volumes"));
    let engine = dir.join("Engine.pvm");
    if engine.exists() {
        let mut scene = Scene::builtin_default();
        scene.volume.synthetic = None;
        scene.volume.path = Some(engine);
        scene.model.rotation_deg = [0.0; 3];
        out.push(("Engine.pvm".to_string(), scene));
    } else {
        eprintln!(
            "note: {} not found; timing the synthetic volume only",
            engine.display()
        );
    }
    out
}

/// Runs `vkvol bench`.
pub fn run(gpu: &GpuArgs, args: Args) -> Result<()> {
    let mut scenes = if args.scenes.is_empty() {
        default_scenes()
    } else {
        args.scenes
            .iter()
            .map(|p| Ok((p.display().to_string(), Scene::load(p)?)))
            .collect::<Result<Vec<_>>>()?
    };
    let device = gpu.open()?;
    let mut renderer = Renderer::new(&device)?;
    println!("device: {} ({})", device.info.name, device.info.driver);
    println!(
        "{:<22} {:>9} {:>9} {:>9} {:>9} {:>12} {:>10} {:>12} {:>7}",
        "scene", "size", "dvr_ms", "p10", "p90", "samples", "Msamp/s", "ceiling_Ms/s", "ratio"
    );
    let mut csv =
        String::from("scene,width,height,pass,ms_median,ms_p10,ms_p90,samples,samples_per_s\n");
    for (name, scene) in &mut scenes {
        scene.camera.width = args.size;
        scene.camera.height = args.size;
        let volume = vkvol::load_scene_volume(scene)?;
        renderer.upload_volume(&volume)?;
        let pass = Pass::for_scene(scene)?;
        let main = renderer.time_pass(scene, pass, 3, args.repeats)?;
        let ceiling = renderer.time_pass(scene, Pass::Ceiling, 3, args.repeats)?;
        println!(
            "{:<22} {:>9} {:>9.3} {:>9.3} {:>9.3} {:>12} {:>10.1} {:>12.1} {:>7.3}",
            name,
            format!("{}x{}", args.size, args.size),
            main.median_ms(),
            percentile(&main.ms, 0.1),
            percentile(&main.ms, 0.9),
            main.samples,
            main.samples_per_second() / 1e6,
            ceiling.samples_per_second() / 1e6,
            main.samples_per_second() / ceiling.samples_per_second()
        );
        for (pass_name, t) in [(pass.name(), &main), ("ceiling", &ceiling)] {
            csv.push_str(&csv_row(name, args.size, pass_name, t));
        }
    }
    if let Some(path) = &args.csv {
        std::fs::write(path, csv).with_context(|| format!("writing {}", path.display()))?;
    }
    check_validation(&device)
}

fn csv_row(name: &str, size: u32, pass: &str, t: &Timing) -> String {
    format!(
        "{name},{size},{size},{pass},{:.4},{:.4},{:.4},{},{:.0}\n",
        t.median_ms(),
        percentile(&t.ms, 0.1),
        percentile(&t.ms, 0.9),
        t.samples,
        t.samples_per_second()
    )
}
