//! `vkvol info`: the Vulkan devices, the chosen one's limits and formats; with a volume, facts
//! about the volume (format, size, type, range, histogram, credits, SHA-256, GPU fit).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result};

use vkvol::render::{self, VolumeLayout};
use vkvol::vk::raw::Format;
use vkvol::volume::bricks::MemorySource;
use vkvol::volume::budget::{self, Budgets, Paging};
use vkvol::volume::cache::VolumeKey;
use vkvol::volume::formats::{self, LoadOptions};
use vkvol::volume::pyramid::{LevelOrigin, PyramidDesc};
use vkvol::volume::stats::{self, Histogram};
use vkvol::volume::{PatientFrame, Volume, Voxels};

use super::paging::PagingArgs;
use super::{GpuArgs, LoadArgs, check_validation};

/// Histogram bins (one text column each).
const BINS: usize = 32;
/// Histogram height in text rows.
const ROWS: usize = 6;

/// Arguments of `vkvol info`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A volume file: print facts about it instead of the device list.
    volume: Option<PathBuf>,
    #[command(flatten)]
    load: LoadArgs,
    /// With a volume: do not open a GPU to check whether it fits.
    #[arg(long)]
    no_gpu: bool,
    #[command(flatten)]
    paging: PagingArgs,
}

/// Runs `vkvol info`.
pub fn run(gpu: &GpuArgs, args: Args) -> Result<()> {
    match &args.volume {
        Some(path) => volume_info(
            gpu,
            path,
            &args.load.to_options()?,
            args.no_gpu,
            &args.paging,
        ),
        None => device_info(gpu),
    }
}

fn device_info(gpu: &GpuArgs) -> Result<()> {
    for (name, kind, api) in vkvol::vk::list_devices()? {
        println!("device: {name} ({kind}, Vulkan {api})");
    }
    let device = gpu.open()?;
    let i = &device.info;
    println!("chosen: {} [{}], driver {}", i.name, i.kind, i.driver);
    println!(
        "limits: maxImageDimension3D={} maxImageDimension2D={} timestampPeriod={}ns \
         timestampValidBits={} deviceLocal={} MiB",
        i.max_image_dimension_3d,
        i.max_image_dimension_2d,
        i.timestamp_period,
        i.timestamp_valid_bits,
        i.device_local_bytes >> 20
    );
    println!(
        "subgroup votes in compute: {} (DVR reads on together through samples that add nothing{})",
        if i.subgroup_vote { "yes" } else { "no" },
        if i.subgroup_vote { "" } else { ": off here" }
    );
    for (format, name) in [
        (Format::R8_UNORM, "R8_UNORM"),
        (Format::R16_UNORM, "R16_UNORM"),
        (Format::R32_SFLOAT, "R32_SFLOAT"),
        (Format::R32G32B32A32_SFLOAT, "R32G32B32A32_SFLOAT"),
        (Format::R8G8B8A8_UNORM, "R8G8B8A8_UNORM"),
    ] {
        println!("format {name}: {:?}", device.format_features(format));
    }
    check_validation(device)
}

fn volume_info(
    gpu: &GpuArgs,
    path: &Path,
    options: &LoadOptions,
    no_gpu: bool,
    paging: &PagingArgs,
) -> Result<()> {
    let pick = vkvol::volume::zarr::Pick {
        series: options.series.clone(),
        t: options.t,
        c: options.c,
        array: None,
    };
    let zarr = vkvol::volume::zarr::describe(path, &pick)?;
    let file_bytes = match zarr.is_empty() {
        true => std::fs::metadata(path)
            .with_context(|| format!("reading {}", path.display()))?
            .len(),
        false => 0,
    };
    // The size checks first, from the header alone: a volume that must be paged is not loaded.
    let device = DeviceFacts::probe(gpu, no_gpu);
    let budgets = paging.budgets(device.gpu_default)?;
    // OME-Zarr is paged through its own source (its levels are the file's); other files by
    // their header.
    let pageable = if zarr.is_empty() {
        VolumeKey::file(path, options.clone()).and_then(|key| PyramidDesc::of_key(&key))
    } else {
        // A URL has no canonical path: its key keeps the spelling.
        PyramidDesc::of_key(&VolumeKey::File {
            path: path.to_path_buf(),
            options: options.clone(),
        })
    };
    if let Ok(desc) = &pageable {
        let decision = budget::would_page(desc, device.max_side, &budgets)?;
        if decision.paged() {
            // The length check paging makes before any read (OME-Zarr: its chunks are checked
            // as they are read).
            if zarr.is_empty() {
                formats::data_layout(path, options)?.check_length()?;
            }
            for line in &zarr {
                println!("{line}");
            }
            println!("file:      {} ({file_bytes} bytes)", path.display());
            let [nx, ny, nz] = desc.levels[0].dims;
            println!("dims:      {nx}x{ny}x{nz} (not loaded: it would be paged)");
            print_pyramid(desc, &decision, &budgets, &device);
            let options = paging.pyramid_options(&budgets)?;
            println!(
                "cache:     levels past the file's are built in {} the first time it is paged",
                options.cache_dir.join("pyramid").display()
            );
            return Ok(());
        }
    }
    let dicom = formats::sniff_format(path) == formats::Format::Dicom;
    if dicom {
        let series = formats::dicom::list_series(path)?;
        for (i, s) in series.iter().enumerate() {
            println!("series:    {}: {s}", i + 1);
        }
    }
    let volume = formats::load(path, options)?;
    let [nx, ny, nz] = volume.dims;
    let [sx, sy, sz] = volume.spacing;
    let [ex, ey, ez] = volume.extent();
    let stored = match volume.voxels {
        Voxels::U8(_) => "8-bit (R8_UNORM)",
        Voxels::U16(_) => "16-bit (R16_UNORM)",
    };
    let (lo, hi) = volume.info.value_range;
    if vkvol::volume::zarr::is_url(&path.to_string_lossy()) {
        println!("file:      {} (on a server)", path.display());
    } else if path.is_dir() {
        println!("file:      {} (folder)", path.display());
    } else {
        println!("file:      {} ({file_bytes} bytes)", path.display());
    }
    println!("format:    {}", volume.info.format);
    for line in &zarr {
        println!("{line}");
    }
    println!("dims:      {nx}x{ny}x{nz} ({} voxels)", volume.voxels.len());
    println!("spacing:   {sx} {sy} {sz}");
    println!("extent:    {ex:.4} {ey:.4} {ez:.4} (half-lengths in the unit cube's frame)");
    println!(
        "type:      {} in the file, stored {stored}",
        volume.info.source_type.name()
    );
    println!("range:     {lo} .. {hi} (file units)");
    let max = match volume.voxels {
        Voxels::U8(_) => 255.0,
        Voxels::U16(_) => 65535.0,
    };
    if let Some((slo, shi)) = stats::stored_range(&volume.voxels) {
        let (dlo, dhi) = (f64::from(slo) / max, f64::from(shi) / max);
        println!("density:   {dlo:.4} .. {dhi:.4} (stored {slo} .. {shi} of {max})");
        print_histogram(&Histogram::new(&volume.voxels, BINS, 0.0, 1.0));
        // Data that fill little of the type's range (16-bit scans) get a second, zoomed view:
        // the window to put in `volume.window`.
        if dhi - dlo < 0.25 && dhi > dlo {
            println!("zoomed to the data's range (use \"window\": [{dlo:.4}, {dhi:.4}]):");
            print_histogram(&Histogram::new(&volume.voxels, BINS, dlo, dhi));
        }
    }
    if let Some(p) = &volume.patient {
        print_patient(p, max);
    }
    if volume.info.credits.is_empty() {
        println!("credits:   (none in the file)");
    }
    for c in &volume.info.credits {
        println!("credit:    {}", c.replace('\n', " "));
    }
    println!("sha256:    {}", stats::hex(&stats::sha256(&volume.voxels)));
    gpu_fit(gpu, &volume, no_gpu)?;
    let (desc, pageable) = match pageable {
        Ok(desc) => (desc, true),
        Err(e) => {
            println!("paging:    this file cannot be paged ({e})");
            let memory = MemorySource::new(path.display().to_string(), Arc::new(volume));
            (PyramidDesc::of(&memory), false)
        }
    };
    let decision = budget::would_page(&desc, device.max_side, &budgets)?;
    print_pyramid(&desc, &decision, &budgets, &device);
    if decision.paged() && !pageable {
        println!("           (it would have to be paged: convert it to .nrrd, .raw or .nii first)");
    }
    Ok(())
}

/// What the paging decision needs of the device: its 3D texture limit and the GPU budget's
/// default, from the device when one opens, else stated defaults.
struct DeviceFacts {
    max_side: u32,
    gpu_default: u64,
    /// The brick pool's layout on the device and its longest side in texels (no device: none).
    pool: Option<(VolumeLayout, u32)>,
    /// Where the two came from, for the printout.
    source: String,
}

/// The GPU budget's default as a share of device-local memory (the pager's default; the
/// budget is one flag away).
const GPU_SHARE: u64 = 2;
/// Without a device: no texture limit to check, and a 1 GiB GPU budget.
const NO_DEVICE: (u32, u64) = (u32::MAX, 1 << 30);

impl DeviceFacts {
    fn probe(gpu: &GpuArgs, no_gpu: bool) -> DeviceFacts {
        let none = |why: String| DeviceFacts {
            max_side: NO_DEVICE.0,
            gpu_default: NO_DEVICE.1,
            pool: None,
            source: format!("{why}: texture limit not checked, GPU budget default 1 GiB"),
        };
        if no_gpu {
            return none("no device (--no-gpu)".into());
        }
        match gpu.open() {
            Ok(device) => {
                let i = &device.info;
                // A bad VKVOL_VOLUME_LAYOUT is the renderer's error to give; here the device's.
                let layout = render::pool_layout(i, VolumeLayout::from_env().ok().flatten());
                DeviceFacts {
                    max_side: i.max_image_dimension_3d,
                    gpu_default: i.device_local_bytes / GPU_SHARE,
                    pool: Some((layout, render::pool_max_dim(i, layout))),
                    source: format!(
                        "{}: 3D side up to {}, GPU budget default half of {}",
                        i.name,
                        i.max_image_dimension_3d,
                        budget::size(i.device_local_bytes)
                    ),
                }
            }
            Err(e) => none(format!("no device ({e:#})")),
        }
    }
}

/// The pyramid's levels and the paging decision under the budgets.
fn print_pyramid(desc: &PyramidDesc, decision: &Paging, budgets: &Budgets, device: &DeviceFacts) {
    println!(
        "pyramid:   {} levels, {}-bit bricks (SPEC 8: halve to 32 voxels a side)",
        desc.levels.len(),
        desc.precision.bytes() * 8
    );
    for (l, level) in desc.levels.iter().enumerate() {
        let origin = match level.origin {
            LevelOrigin::Source => "in the source",
            LevelOrigin::Built => "built and cached",
        };
        println!(
            "  level {l}: {:>14} {:>10}  {origin}",
            budget::dims_text(level.dims),
            budget::size(level.bytes)
        );
    }
    println!(
        "budgets:   GPU {}, host {} ({})",
        budget::size(budgets.gpu_bytes),
        budget::size(budgets.host_bytes),
        device.source
    );
    print_pool(desc, budgets, device);
    if decision.paged() {
        println!("paged:     yes: {}", decision.reasons.join("; "));
    } else {
        println!("paged:     no (fits one texture and both budgets)");
    }
}

/// The brick pool the GPU budget holds for the pyramid, in the device's pool layout (a frame's
/// ray state, which the render size decides, comes out of the same budget).
fn print_pool(desc: &PyramidDesc, budgets: &Budgets, device: &DeviceFacts) {
    let Some((layout, max_dim)) = device.pool else {
        println!("pool:      (no device: not sized)");
        return;
    };
    let dims: Vec<[u32; 3]> = desc.levels.iter().map(|l| l.dims).collect();
    let Some(pages) = render::pool::PageLayout::new(&dims) else {
        println!("pool:      too many levels or bricks to page");
        return;
    };
    let budget = render::PoolBudget {
        gpu_bytes: budgets.gpu_bytes,
    };
    let slot = render::pool_slot_bytes(desc.precision, layout);
    match render::pool_slots(budget, &pages, desc.precision, layout, max_dim) {
        Ok(slots) => println!(
            "pool:      {slots} slots of {side}³ ({}) in {}, for the pyramid's {} bricks \
             ({}), before a frame's ray state",
            budget::size(slot),
            layout.describe(),
            pages.entries,
            if slots >= pages.entries {
                "all of them"
            } else {
                "the rest are streamed"
            },
            side = render::pool::SLOT
        ),
        Err(e) => println!("pool:      {e}"),
    }
}

/// Orientation, value mapping and window of a volume placed in the patient (DICOM).
fn print_patient(p: &PatientFrame, max: f64) {
    let unit = if p.unit.is_empty() {
        "file units"
    } else {
        &p.unit
    };
    let v = |a: [f64; 3]| format!("({:.4}, {:.4}, {:.4})", a[0], a[1], a[2]);
    println!("orientation: {}", formats::dicom::describe(&p.axes_lps));
    println!(
        "axes:      x {} y {} z {} (LPS unit vectors), voxel (0,0,0) at {} mm LPS",
        v(p.axes_lps[0]),
        v(p.axes_lps[1]),
        v(p.axes_lps[2]),
        v(p.origin_lps)
    );
    let [rx, ry, rz] = p.rotation_deg();
    println!(
        "world:     LPS to the scene's world is x = L, y = S, z = A (head up, facing the \
         default camera): \"model\": {{\"rotation_deg\": [{rx}, {ry}, {rz}]}}"
    );
    let (a, b) = p.value_from_stored;
    let sign = if b < 0.0 { '-' } else { '+' };
    println!(
        "mapping:   {unit} = {a} * stored {sign} {} (stored: the texture's integer value)",
        b.abs()
    );
    match (p.window, p.density_window(max)) {
        (Some((c, w)), Some([lo, hi])) => println!(
            "window:    center {c} width {w} {unit} from the file: \"window\": [{lo:.6}, {hi:.6}]"
        ),
        _ => println!("window:    (none in the file)"),
    }
}

fn print_histogram(h: &Histogram) {
    let peak = h.bins.iter().copied().max().unwrap_or(0);
    println!(
        "histogram: {} bins over density {:.4} .. {:.4}, one row per decade, tallest bin {peak} voxels",
        h.bins.len(),
        h.lo,
        h.hi
    );
    for row in h.bars(ROWS) {
        println!("  |{row}|");
    }
    // Axis labels under the first and past the last column.
    let left = format!("{:.3}", h.lo);
    let right = format!("{:.3}", h.hi);
    let gap = (h.bins.len() + 2).saturating_sub(left.len() + right.len());
    println!("  {left}{}{right}", " ".repeat(gap));
    if h.below + h.above > 0 {
        println!("  ({} voxels below, {} above)", h.below, h.above);
    }
}

/// What the volume takes on the GPU and whether the device takes it. Without a device it says
/// so and succeeds; with `--validate` it fails when the validation layer reported anything.
fn gpu_fit(gpu: &GpuArgs, volume: &Volume, no_gpu: bool) -> Result<()> {
    let bytes = volume.gpu_bytes();
    print!(
        "gpu:       {bytes} bytes ({:.1} MiB) as a 3D texture",
        bytes as f64 / f64::from(1 << 20)
    );
    if no_gpu {
        println!("; device not checked (--no-gpu)");
        return Ok(());
    }
    let device = match gpu.open() {
        Ok(d) => d,
        Err(e) => {
            println!("; no device to check against ({e:#})");
            return Ok(());
        }
    };
    let i = &device.info;
    let largest = volume.dims.iter().copied().max().unwrap_or(0);
    let dims_ok = largest <= i.max_image_dimension_3d;
    let mem_ok = bytes <= i.device_local_bytes;
    println!();
    println!(
        "fits:      {} on {}: largest side {largest} vs maxImageDimension3D {} ({}), \
         {} MiB of {} MiB device-local memory ({})",
        if dims_ok && mem_ok { "yes" } else { "NO" },
        i.name,
        i.max_image_dimension_3d,
        if dims_ok {
            "ok"
        } else {
            "too large: use --downsample"
        },
        bytes >> 20,
        i.device_local_bytes >> 20,
        if mem_ok {
            "ok"
        } else {
            "too large: use --downsample"
        },
    );
    check_validation(device)
}
