//! `vkvol bench --paged`: a paged frame with every brick resident against the unpaged frame of
//! the same scene, in one run on one device: unpaged in the device's layout (what users get
//! unpaged), unpaged in a plain 3D texture (the filter the pool uses), paged. GPU medians of
//! the same number of dispatches after a warm-up.

use std::sync::Arc;

use anyhow::Result;

use vkvol::render::{
    OutputFormat, PAGED_BYTES_PER_PIXEL, PagedMode, Pass, PoolBudget, Renderer, VolumeLayout,
    paged_form,
};
use vkvol::scene::Scene;
use vkvol::volume::bricks::{BrickSource, MemoryPyramid};

use super::{GpuArgs, check_validation};

/// Warm-up dispatches before each timing.
const WARMUP: usize = 3;

/// The scene as the paged passes draw it ([`paged_form`]), on the lattice at the scene's step
/// (no integral-error step policy: the columns compare one step), at `size` x `size`. Returns
/// it and what was changed (each row names it under `changes`).
fn pageable(scene: &Scene, size: u32) -> (Scene, Vec<&'static str>) {
    let (mut s, mut changed) = paged_form(scene, false);
    if s.render.integral_error > 0.0 {
        s.render.integral_error = 0.0;
        changed.push("scene step (no integral_error)");
    }
    s.camera.width = size;
    s.camera.height = size;
    (s, changed)
}

/// Runs the comparison over `scenes` at each of `sizes`.
pub fn run(gpu: &GpuArgs, scenes: &[(String, Scene)], sizes: &[u32], repeats: usize) -> Result<()> {
    let device = gpu.open()?;
    let mut renderer = Renderer::new(&device)?;
    // `unpaged` and `paged` take the user's layout (VKVOL_VOLUME_LAYOUT), else the device's.
    let users_layout = VolumeLayout::from_env()?;
    let pool = renderer.pool_filter_layout().describe();
    println!("device: {} ({})", device.info.name, device.info.driver);
    println!(
        "median of {repeats} dispatches after {WARMUP} warm-up ones, GPU timestamps; paged: every \
         brick resident, the pool in {pool}; 3d: the whole volume in a 3D texture"
    );
    println!(
        "every column renders the paged form of the scene: the scene's step on the lattice \
         (adaptive_error and integral_error cleared), post-classified, gradients on the fly; \
         `changes` names what a row cleared"
    );
    println!(
        "{:<22} {:>5} {:>10} {:>10} {:>10} {:>8} {:>8} {:>8} {:>8} {:>6}  changes",
        "scene",
        "size",
        "unpaged",
        "3d",
        "paged",
        "/3d",
        "/unpaged",
        "Msamp3d",
        "Msamp_pg",
        "passes"
    );
    for (name, scene) in scenes {
        let volume = match vkvol::load_scene_volume(scene) {
            Ok(v) => Arc::new(v),
            Err(e) => {
                eprintln!("note: {name}: skipped ({e})");
                continue;
            }
        };
        for &size in sizes {
            let (s, changed) = pageable(scene, size);
            let pass = Pass::for_scene(&s);
            renderer.set_volume_layout(users_layout);
            renderer.upload_volume(&volume)?;
            let users = renderer.time_pass(&s, pass, WARMUP, repeats)?.median_ms();
            renderer.set_volume_layout(Some(VolumeLayout::Texture3D));
            renderer.upload_volume(&volume)?;
            let plain_timing = renderer.time_pass(&s, pass, WARMUP, repeats)?;
            let plain = plain_timing.median_ms();
            renderer.set_volume_layout(users_layout);
            let source = Arc::new(MemoryPyramid::new(name.clone(), volume.clone()));
            let pages = vkvol::render::pool::PageLayout::new(source.levels())
                .ok_or_else(|| anyhow::anyhow!("{name}: too many levels to page"))?;
            let slot = renderer.pool_slot_bytes(source.precision());
            let pixels = u64::from(size) * u64::from(size);
            let budget = PoolBudget {
                gpu_bytes: u64::from(pages.entries + vkvol::render::MIN_FREE_SLOTS) * slot
                    + 4 * u64::from(pages.entries)
                    + pixels * PAGED_BYTES_PER_PIXEL,
            };
            renderer.upload_paged(source, budget)?;
            // The first frame loads what the view needs; the next ones find it resident.
            let exact = PagedMode::Exact {
                max_passes: 1_000_000,
            };
            renderer.render_paged(&s, OutputFormat::Rgba8, exact)?;
            let (timing, passes) = renderer.time_paged(&s, OutputFormat::Rgba8, WARMUP, repeats)?;
            let (paged, samples) = (timing.median_ms(), timing.samples);
            println!(
                "{:<22} {:>5} {:>8.2}ms {:>8.2}ms {:>8.2}ms {:>7.2}x {:>7.2}x {:>8.2} {:>8.2} {:>6}  {}",
                name,
                size,
                users,
                plain,
                paged,
                paged / plain,
                paged / users,
                plain_timing.samples as f64 / 1e6,
                samples as f64 / 1e6,
                passes,
                changed.join(", ")
            );
        }
    }
    drop(renderer);
    check_validation(device)
}
