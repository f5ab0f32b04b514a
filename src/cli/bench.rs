//! `vkvol bench`: the arguments of the benchmark protocol in [`vkvol::study::bench`] (GPU ms per
//! frame and samples per second for a benchmark set, with and without empty-space skipping side
//! by side, beside the device's sampling ceiling measured in the same run), and its printing.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};

use vkvol::render::Renderer;
use vkvol::scene::MAX_IMAGE_SIDE;
use vkvol::study::bench;

use super::paging::PagingArgs;
use super::{GpuArgs, check_validation, load_scene};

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
    /// With `--paged`: paged with every brick resident against unpaged (the device's layout
    /// and a plain 3D texture), frame time side by side, instead of the skipping table.
    #[command(flatten)]
    paging: PagingArgs,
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
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
        let set = bench::default_scenes(&dir)?;
        for line in &set.skipped {
            eprintln!("note: {line}");
        }
        let mut all = set.scenes;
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
    args.paging.check()?;
    if args.paging.paged {
        if args.csv.is_some() {
            bail!("--csv writes the skipping table: not with --paged");
        }
        if args.paging.gpu_budget.is_some() || args.paging.host_budget.is_some() {
            bail!(
                "--gpu-budget, --host-budget: bench --paged sizes its pool to hold every brick \
                 (the frame time with everything resident); not with a budget"
            );
        }
        return super::bench_paged::run(gpu, &scenes, &args.sizes, args.repeats);
    }
    let device = gpu.open()?;
    let mut renderer = Renderer::new(&device)?;
    println!("device: {} ({})", device.info.name, device.info.driver);
    println!(
        "median of {} dispatches after {} warm-up ones, GPU timestamps; skip = empty-space skipping",
        args.repeats,
        bench::WARMUP
    );
    println!("{}", bench::header());
    let rows = bench::measure(&mut renderer, &scenes, &args.sizes, args.repeats, |row| {
        println!("{}", row.line());
    })?;
    if let Some(path) = &args.csv {
        vkvol::output::write_atomically(path, bench::csv(&rows).as_bytes())?;
        println!("wrote {}", path.display());
    }
    drop(renderer);
    check_validation(device)
}
