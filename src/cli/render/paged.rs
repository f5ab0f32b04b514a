//! `vkvol render` of a paged volume (SPEC §8): a renderer over the brick pool, sized to the
//! budgets, whose frames are exact images drawn in passes. One image, with the summary (levels
//! read, bricks loaded, passes, peak GPU and host memory, time to complete), its estimated error
//! (`--estimate-error`), its timing (`--repeat`) and progressive refinement's mean
//! (`--accumulate`); or an animation, whose frames share the
//! pool, so a brick loaded for one frame is there for the next while the pool holds it.

use std::sync::Arc;
use std::time::Instant;

use anyhow::{Result, anyhow, bail};

use vkvol::output::{self, OutputDesc};
use vkvol::render::{OutputFormat, PagedMode, PagedRendered, Renderer, VolumeLayout, paged_form};
use vkvol::scene::Scene;
use vkvol::scene::jitter::FrameOffset;
use vkvol::vk::Device;
use vkvol::volume::bricks::BrickSource;
use vkvol::volume::budget;
use vkvol::volume::pyramid::Pyramid;

use super::super::animate::{self, Animation};
use super::super::check_validation;
use super::super::paging::{self, PagingArgs};
use super::{Args, accumulate_frames, estimate_line, integral_line, output_format};

/// Passes a paged frame may take before it gives up (a pool that holds the coarsest level and
/// a frame's few bricks converges well before).
const MAX_PASSES: u32 = 1_000_000;

/// Frames drawn before `--repeat`'s timed ones, as for a volume held whole.
const WARMUP: usize = 3;

/// A renderer over a paged volume, and what its summary reports.
///
/// Field order is drop order: the renderer goes before the device whose validation it ends.
struct PagedRender {
    renderer: Renderer,
    device: Arc<Device>,
    started: Instant,
    gpu_budget: u64,
    host_budget: u64,
    layout: VolumeLayout,
    levels: usize,
    /// What the frames drew in place of what paging lacks ([`paged_form`]).
    drawn_as: Vec<&'static str>,
    /// The most passes one frame took.
    passes: u32,
    /// GPU time over every frame drawn, in ms.
    gpu_ms: f64,
}

impl PagedRender {
    /// The renderer over `source` on `device`: the pool within `--gpu-budget`, less the rays'
    /// state of a `width` x `height` frame, and its loads within `--host-budget`. Every budget
    /// is checked against the coarsest level before any GPU work.
    fn open(
        device: Arc<Device>,
        source: Arc<dyn BrickSource>,
        [width, height]: [u32; 2],
        args: &PagingArgs,
    ) -> Result<PagedRender> {
        let started = Instant::now();
        let gpu_budget = args.gpu_budget_bytes(&device.info)?;
        let frame_bytes =
            u64::from(width) * u64::from(height) * vkvol::render::PAGED_BYTES_PER_PIXEL;
        if frame_bytes >= gpu_budget {
            bail!(
                "--gpu-budget: {} does not hold the rays' state of a {width}x{height} image \
                 ({}): raise it",
                paging::mib(gpu_budget),
                paging::mib(frame_bytes)
            );
        }
        let budget = vkvol::render::PoolBudget {
            gpu_bytes: gpu_budget - frame_bytes,
        };
        let host_budget = args.host_budget_bytes()?;
        let levels = source.levels().len();
        let pages = vkvol::render::pool::PageLayout::new(source.levels())
            .ok_or_else(|| anyhow!("the volume has more levels than paging holds"))?;
        let layout = vkvol::render::pool_layout(&device.info, VolumeLayout::from_env()?);
        vkvol::render::pool_slots(
            budget,
            &pages,
            source.precision(),
            layout,
            vkvol::render::pool_max_dim(&device.info, layout),
        )
        .map_err(|e| anyhow!("--gpu-budget: {e}"))?;
        let mut renderer = Renderer::new(&device)?;
        // The loads hold their bricks twice (read, staged) in host memory: half of what the
        // source's own cache leaves of the host budget, the rest for the process and the image.
        renderer.set_paged_host_bytes(host_budget.saturating_sub(source.cache_bytes()) / 2);
        renderer.upload_paged(source, budget)?;
        Ok(PagedRender {
            renderer,
            device,
            started,
            gpu_budget,
            host_budget,
            layout,
            levels,
            drawn_as: Vec::new(),
            passes: 0,
            gpu_ms: 0.0,
        })
    }

    /// The scene the paged passes draw for `scene` ([`paged_form`]), noting what it changed
    /// for the summary.
    fn drawable(&mut self, scene: &Scene) -> Scene {
        let (drawable, drawn_as) = paged_form(scene, false);
        for d in drawn_as {
            if !self.drawn_as.contains(&d) {
                self.drawn_as.push(d);
            }
        }
        drawable
    }

    /// The exact image of `scene` (a [`PagedRender::drawable`] one), its noise read at
    /// `offset`.
    fn frame(
        &mut self,
        scene: &Scene,
        format: OutputFormat,
        offset: FrameOffset,
    ) -> Result<PagedRendered> {
        let mode = PagedMode::Exact {
            max_passes: MAX_PASSES,
        };
        let out = self
            .renderer
            .at_frame_offset(offset, |r| r.render_paged(scene, format, mode))?;
        self.passes = self.passes.max(out.passes);
        self.gpu_ms += out.rendered.gpu_ms;
        Ok(out)
    }

    /// The summary of everything drawn so far, `frames` of them: one line, and a second that
    /// says what was drawn in place of what paging lacks, if anything was.
    fn summary(&self, frames: usize) -> Vec<String> {
        let stats = self.renderer.paged_stats().cloned().unwrap_or_default();
        let used: Vec<String> = (0..self.levels)
            .filter(|l| stats.levels_used & (1 << l) != 0)
            .map(|l| l.to_string())
            .collect();
        let (passes, time) = match frames {
            1 => (format!("{} passes", self.passes), "to complete"),
            _ => (format!("at most {} passes a frame", self.passes), "in all"),
        };
        let fields = [
            format!("levels {} of {} read", used.join(","), self.levels),
            // Over the whole render: integral_error's probes load bricks too.
            format!(
                "{} bricks loaded ({} empty)",
                stats.bricks_loaded, stats.bricks_empty
            ),
            passes,
            format!("pool {} slots in {}", stats.slots, self.layout.describe()),
            format!(
                "peak GPU {} (budget {})",
                paging::mib(stats.gpu_bytes),
                paging::mib(self.gpu_budget)
            ),
            format!(
                "peak host {} (budget {})",
                paging::peak_rss().map_or("unknown".into(), paging::mib),
                paging::mib(self.host_budget)
            ),
            format!(
                "{:.2} s {time} ({:.1} ms GPU)",
                self.started.elapsed().as_secs_f64(),
                self.gpu_ms
            ),
        ];
        let mut lines = vec![format!("paged: {}", fields.join(", "))];
        if !self.drawn_as.is_empty() {
            lines.push(format!("paged: drawn with {}", self.drawn_as.join(", ")));
        }
        lines
    }

    /// Drops the renderer and checks what the validation layer said.
    fn finish(self) -> Result<()> {
        let PagedRender {
            renderer, device, ..
        } = self;
        drop(renderer);
        check_validation(device)
    }
}

/// `vkvol render` of `scene` over the paged `source` (paged for `reason`): its image, or the
/// frames of `animation`.
pub(super) fn render(
    device: Arc<Device>,
    scene: &Scene,
    source: Arc<dyn BrickSource>,
    args: &Args,
    desc: &OutputDesc,
    reason: &str,
    animation: Option<Animation>,
) -> Result<()> {
    let size = [scene.camera.width, scene.camera.height];
    let mut paged = PagedRender::open(device, source, size, &args.paging)?;
    if let Some(a) = animation {
        let mut draw = |s: &Scene, format| {
            let s = paged.drawable(s);
            Ok(paged.frame(&s, format, FrameOffset::NONE)?.rendered.frame)
        };
        let how = format!(", paged: {reason}");
        animate::write(&mut draw, scene, a, &args.out, desc, args.frame_ms, &how)?;
        for line in paged.summary(a.frames()) {
            println!("{line}");
        }
        return paged.finish();
    }
    let format = output_format(desc, args)?;
    let scene = &paged.drawable(scene);
    let (rendered, frames) = match args.accumulate {
        None => (paged.frame(scene, format, FrameOffset::NONE)?.rendered, 1),
        Some(n) => {
            let mean = accumulate_frames(n, |offset| {
                Ok(paged.frame(scene, OutputFormat::Rgba32f, offset)?.rendered)
            })?;
            (mean, n as usize)
        }
    };
    // Said before the estimate and the timing, which draw more.
    let summary = paged.summary(frames);
    output::save_frame(&rendered.frame, &args.out, desc)?;
    println!(
        "wrote {} ({}x{}, paged: {reason}, {} samples)",
        args.out.display(),
        scene.camera.width,
        scene.camera.height,
        rendered.samples
    );
    if let Some(n) = args.accumulate {
        println!("the mean of {n} frames (time and samples: their sums)");
    }
    for line in summary {
        println!("{line}");
    }
    if let Some(c) = paged.renderer.paged_integral_choice(scene)? {
        println!(
            "{} (uniform: a paged volume takes no per-brick strides)",
            integral_line(scene, &c)
        );
    }
    if args.estimate_error {
        let e = paged.renderer.paged_estimate_error(scene)?;
        println!("{} (paged probes)", estimate_line(scene, &e));
    }
    if let Some(n) = args.repeat {
        // The frames after the first find the view's bricks resident where the pool holds them.
        let (timing, passes) = paged.renderer.time_paged(scene, format, WARMUP, n)?;
        println!(
            "gpu_ms_median={:.4} samples={} passes={passes}",
            timing.median_ms(),
            timing.samples
        );
    }
    paged.finish()
}

/// The paged source for `scene` when its volume must be paged on `device` (past its 3D texture
/// limit, the GPU or the host budget: decided from the header alone) or paging is asked for
/// (`--paged`, `render.lod` other than 0), with the reason; `None` for a volume held whole, or
/// one whose format is read only whole (those page from memory, see [`super::run`]). Files and
/// fields are read through the level pyramid, which builds and caches on disk the levels a
/// source lacks.
pub(super) fn source(
    device: &Device,
    scene: &Scene,
    args: &PagingArgs,
) -> Result<Option<(Arc<dyn BrickSource>, String)>> {
    let Ok(pyramid_desc) = vkvol::open::paged_desc(scene) else {
        return Ok(None);
    };
    let budgets = args.budgets(device.info.device_local_bytes / 2)?;
    let decision = budget::would_page(&pyramid_desc, device.info.max_image_dimension_3d, &budgets)?;
    let reason = if decision.paged() {
        decision.reasons.join("; ")
    } else if let Some(asked) = vkvol::open::paging_asked(scene, args.paged) {
        asked.to_string()
    } else {
        return Ok(None);
    };
    let opened = vkvol::open::open_paged_source(scene, budgets.host_bytes)?;
    let options = args.pyramid_options(&budgets)?;
    let mut progress = super::super::progress(Instant::now());
    let pyramid = Pyramid::open(opened.source, &opened.identity, &options, &mut progress)?;
    for note in pyramid.notes() {
        eprintln!("vkvol: {note}");
    }
    Ok(Some((Arc::new(pyramid), reason)))
}

/// The CPU reference holds the volume whole: one that must be paged (from its header alone:
/// over the host budget or the unpaged loader's limit) is refused before any voxel is generated
/// or read.
pub(super) fn refuse_unholdable(scene: &Scene, args: &PagingArgs) -> Result<()> {
    let Ok(pyramid_desc) = vkvol::open::paged_desc(scene) else {
        return Ok(());
    };
    let budgets = args.budgets(u64::MAX)?;
    let decision = budget::would_page(&pyramid_desc, u32::MAX, &budgets)?;
    if decision.paged() {
        bail!(
            "{} cannot be held whole ({}): the CPU reference needs it whole; render it on the \
             GPU, paged, or give `volume.load.downsample`",
            pyramid_desc.name,
            decision.reasons.join("; ")
        );
    }
    Ok(())
}
