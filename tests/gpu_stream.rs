//! Streaming a paged volume (the viewer's frames, `render/paged_stream.rs`) on lavapipe with
//! validation on: the first frame, with only the pinned coarsest level resident, is the exact
//! image of that level; frames sharpen to the exact paged image of the same level choice; a
//! pool far under the working set coarsens the view instead of looping, and keeps its coarsest
//! level; the bricks read stay within the host budget; reads that stall or fail are drawn from
//! coarser levels and counted, and no frame waits on them. Driven by the viewer's render scale
//! (`viewer/scale.rs`), a still view starts at 1/8 of each side and sharpens, every frame drawn,
//! to the exact full-scale image.

mod common;

use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use common::{assert_validation_silent, drew, max_diff, renderer, small_scene};
use vkvol::frame::Frame;
use vkvol::render::{
    MIN_FREE_SLOTS, OutputFormat, PagedMode, PoolBudget, Renderer, StreamFrame, StreamOptions,
    Streamer,
};
use vkvol::scene::{LodSetting, Scene};
use vkvol::viewer::scale::{RenderScale, lod_bias_for, scaled};
use vkvol::volume::bricks::{BrickSource, MemoryPyramid, Precision, Region};
use vkvol::volume::{SourceInfo, Voxels};

const TF: &str = r#""transfer_function": {"points": [
    {"d": 0.0, "rgba": [0, 0, 0, 0]}, {"d": 0.25, "rgba": [0, 0, 0, 0]},
    {"d": 0.4, "rgba": [0.2, 0.5, 1.0, 0.15]}, {"d": 0.6, "rgba": [1.0, 0.6, 0.1, 0.5]},
    {"d": 1.0, "rgba": [1, 1, 1, 0.9]}]}"#;

/// `dims` voxels of two soft shells and a ripple: structure across every brick border, and
/// levels that differ visibly.
fn shells(dims: [u32; 3]) -> Arc<dyn BrickSource> {
    let mut data = Vec::with_capacity(dims.iter().map(|&d| d as usize).product());
    let s = f64::from(dims[0]) / 128.0;
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                let p = [f64::from(x), f64::from(y), f64::from(z)].map(|c| c / s);
                let r = |c: [f64; 3]| {
                    ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt()
                };
                let v = 0.85 * (-(r([60.0, 40.0, 36.0]) - 22.0).powi(2) / 20.0).exp()
                    + 0.6 * (-(r([30.0, 60.0, 44.0]) - 12.0).powi(2) / 12.0).exp()
                    + 0.3 * (0.5 + 0.5 * (p[0] * 0.4).sin()) * p[2] / 80.0;
                data.push((v.min(1.0) * 255.0).round() as u8);
            }
        }
    }
    let volume = common::u8_volume("shells", dims, data);
    Arc::new(MemoryPyramid::new("shells", Arc::new(volume)))
}

/// The GPU budget of a pool of at least `slots` 8-bit slots on `r` (in its layout): one slot
/// more for the near-cube atlas's rounding (`pool_slots`), tables under 64 KiB.
fn budget(r: &Renderer, slots: u32) -> PoolBudget {
    PoolBudget {
        gpu_bytes: u64::from(slots + 1) * r.pool_slot_bytes(Precision::U8) + (64 << 10),
    }
}

fn scene(lod: &str) -> Scene {
    small_scene(&format!(r#", "render": {{"lod": {lod}}}, {TF}"#), 64, 48)
}

/// The complete paged image of `scene` (rays stop at missing bricks and resume).
fn exact(r: &mut Renderer, source: &Arc<dyn BrickSource>, slots: u32, scene: &Scene) -> Frame {
    let pool = budget(r, slots);
    r.upload_paged(source.clone(), pool).expect("upload");
    let out = r
        .render_paged(
            scene,
            OutputFormat::Rgba32f,
            PagedMode::Exact { max_passes: 4000 },
        )
        .expect("exact paged render");
    assert_eq!(out.requested, 0);
    out.rendered.frame
}

fn at_level(scene: &Scene, level: u32) -> Scene {
    let mut s = scene.clone();
    s.render.lod = LodSetting::Level(level);
    s
}

/// lavapipe's 8-bit filter weights may round one texel coordinate differently where a brick
/// sits in another slot (one weight step, 1/256 of a voxel difference): far under SPEC §7's
/// DVR tolerance. (The pool in slice pairs, "auto": 1 pixel of 3072 off by 2.2e-3.)
const SAME: f32 = 4e-3;

fn no_wake() -> Arc<dyn Fn() + Send + Sync> {
    Arc::new(|| {})
}

/// Streams `scene` until a frame is complete, at most `max` frames (sleeping a little while
/// reads are under way, as the viewer waits for a wake); every frame must be drawn.
fn stream_until_complete(
    r: &mut Renderer,
    streamer: &mut Streamer,
    scene: &Scene,
    max: usize,
) -> (StreamFrame, usize) {
    for n in 1..=max {
        let f = r
            .render_stream(scene, OutputFormat::Rgba32f, streamer)
            .expect("streamed frame");
        assert!(drew(&f.rendered.frame), "frame {n} was not drawn");
        if f.complete {
            return (f, n);
        }
        if n % 500 == 0 {
            eprintln!("frame {n}: {:?}", f.stats);
        }
        if !f.again {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    panic!("the stream did not complete in {max} frames");
}

#[test]
fn frames_have_no_holes_and_sharpen_to_the_exact_image() {
    let Some(mut r) = renderer() else { return };
    let source = shells([128, 96, 80]);
    let last = source.levels().len() as u32 - 1;
    let slots = 200;
    for lod in ["0", r#""auto""#] {
        let s = scene(lod);
        let coarse = exact(&mut r, &source, slots, &at_level(&s, last));
        let full = exact(&mut r, &source, slots, &s);
        assert!(
            max_diff(&coarse, &full) > 0.05,
            "{lod}: the levels look alike"
        );
        let pool = budget(&r, slots);
        r.upload_paged(source.clone(), pool).expect("upload");
        let mut streamer =
            Streamer::new(source.clone(), StreamOptions::default(), no_wake()).expect("streamer");
        let first = r
            .render_stream(&s, OutputFormat::Rgba32f, &mut streamer)
            .expect("first frame");
        let d_first = max_diff(&first.rendered.frame, &coarse);
        assert!(!first.complete && first.stats.requested > 0, "{lod}");
        let (done, frames) = stream_until_complete(&mut r, &mut streamer, &s, 2000);
        let d_done = max_diff(&done.rendered.frame, &full);
        eprintln!(
            "lod {lod}: first frame against the coarsest level {d_first:.2e}, complete after \
             {frames} more frames ({} bricks uploaded), against the exact image {d_done:.2e}",
            done.stats.loaded_total
        );
        assert!(
            d_first <= SAME,
            "{lod}: the first frame has holes: {d_first}"
        );
        assert!(d_done <= SAME, "{lod}: the complete frame: {d_done}");
        assert_eq!(
            done.stats.coarsen, 0,
            "{lod}: a pool that holds the set coarsened"
        );
        drop(streamer);
        assert_validation_silent(r.device());
    }
}

#[test]
fn a_pool_far_under_the_working_set_coarsens_and_keeps_its_coarsest_level() {
    let Some(mut r) = renderer() else { return };
    // 8 x 6 x 5 bricks at level 0, 4 x 3 x 3 at level 1, against 16 free slots.
    let source = shells([256, 192, 160]);
    let levels = source.levels().len() as u32;
    let last = levels - 1;
    let s = scene("0");
    let coarsest = exact(&mut r, &source, 400, &at_level(&s, last));
    let pages = vkvol::render::pool::PageLayout::new(source.levels()).expect("pages");
    let slots = pages.level_indices(last).len() as u32 + MIN_FREE_SLOTS;
    let pool = budget(&r, slots);
    r.upload_paged(source.clone(), pool).expect("upload");
    let mut streamer =
        Streamer::new(source.clone(), StreamOptions::default(), no_wake()).expect("streamer");
    let (done, frames) = stream_until_complete(&mut r, &mut streamer, &s, 3000);
    let shown = streamer.coarsened(&s);
    eprintln!(
        "thrash: {slots} slots, complete after {frames} frames at {} levels coarser ({} \
         bricks uploaded, working set {})",
        done.stats.coarsen, done.stats.loaded_total, done.stats.working_set
    );
    assert!(done.stats.coarsen > 0, "the view was not coarsened");
    assert!(done.stats.working_set <= slots as usize);
    // A still view stays complete: no loop.
    for _ in 0..5 {
        let f = r
            .render_stream(&s, OutputFormat::Rgba32f, &mut streamer)
            .expect("frame");
        assert!(f.complete && f.stats.coarsen == done.stats.coarsen);
    }
    let want = exact(&mut r, &source, 400, &shown);
    let pool = budget(&r, slots);
    r.upload_paged(source.clone(), pool).expect("upload");
    let mut again = Streamer::new(source.clone(), StreamOptions::default(), no_wake()).unwrap();
    let (redone, _) = stream_until_complete(&mut r, &mut again, &s, 3000);
    let d = max_diff(&redone.rendered.frame, &want);
    assert!(
        d <= SAME,
        "the coarsened frame against its exact image: {d}"
    );
    // The coarsest level survived the thrash: its image needs no brick.
    let f = r
        .render_stream(&at_level(&s, last), OutputFormat::Rgba32f, &mut again)
        .expect("frame");
    let d = max_diff(&f.rendered.frame, &coarsest);
    assert!(
        f.stats.requested == 0 && d <= SAME,
        "the coarsest level was evicted: {} bricks asked, diff {d}",
        f.stats.requested
    );
    drop((streamer, again));
    assert_validation_silent(r.device());
}

#[test]
fn the_coarsest_level_is_never_evicted() {
    let Some(mut r) = renderer() else { return };
    let source = shells([128, 96, 80]);
    let last = source.levels().len() as u32 - 1;
    let s = scene("0");
    let coarsest = exact(&mut r, &source, 200, &at_level(&s, last));
    let slots = 1 + MIN_FREE_SLOTS;
    let pool = budget(&r, slots);
    r.upload_paged(source.clone(), pool).expect("upload");
    let mut streamer =
        Streamer::new(source.clone(), StreamOptions::default(), no_wake()).expect("streamer");
    // Level 1 whole (8 bricks): the coarsest level is read by no ray once it is resident, so
    // it is the least recently used slot.
    stream_until_complete(&mut r, &mut streamer, &at_level(&s, 1), 2000);
    for _ in 0..3 {
        r.render_stream(&at_level(&s, 1), OutputFormat::Rgba32f, &mut streamer)
            .expect("frame");
    }
    // Level 0 asks for more bricks than the free slots: the uploads evict.
    stream_until_complete(&mut r, &mut streamer, &s, 2000);
    let f = r
        .render_stream(&at_level(&s, last), OutputFormat::Rgba32f, &mut streamer)
        .expect("frame");
    let d = max_diff(&f.rendered.frame, &coarsest);
    eprintln!(
        "after level 1 and level 0 in {slots} slots: the coarsest level's frame asks for {} \
         bricks, diff {d:.2e}",
        f.stats.requested
    );
    assert!(
        f.stats.requested == 0 && d <= SAME,
        "the coarsest level was evicted: {} bricks asked, diff {d}",
        f.stats.requested
    );
    drop(streamer);
    assert_validation_silent(r.device());
}

#[test]
fn the_bricks_read_stay_within_the_host_budget() {
    let Some(mut r) = renderer() else { return };
    let source = shells([128, 96, 80]);
    let brick = u64::from(vkvol::render::pool::SLOT).pow(3);
    let options = StreamOptions {
        host_bytes: 3 * brick,
        upload_per_frame: 2,
        ..StreamOptions::default()
    };
    let pool = budget(&r, 200);
    r.upload_paged(source.clone(), pool).expect("upload");
    let mut streamer = Streamer::new(source, options, no_wake()).expect("streamer");
    let s = scene("0");
    let mut peak = 0;
    for n in 0..3000 {
        let f = r
            .render_stream(&s, OutputFormat::Rgba32f, &mut streamer)
            .expect("frame");
        assert!(f.stats.host_peak <= 3 * brick, "frame {n}: {:?}", f.stats);
        assert_eq!(f.stats.host_budget, 3 * brick);
        peak = f.stats.host_peak;
        if f.complete {
            eprintln!("host budget 3 bricks: complete after {n} frames, peak {peak} bytes");
            assert!(peak > 0);
            assert_validation_silent(r.device());
            return;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    panic!("did not complete under a small host budget (peak {peak})");
}

/// A source whose reads below the coarsest level stall (even bricks, until released) or fail
/// (odd ones), as a server that stops answering does.
struct Stalling {
    inner: Arc<dyn BrickSource>,
    release: Arc<(Mutex<bool>, Condvar)>,
}

impl BrickSource for Stalling {
    fn name(&self) -> &str {
        "stalling"
    }
    fn spacing(&self) -> [f64; 3] {
        self.inner.spacing()
    }
    fn precision(&self) -> Precision {
        self.inner.precision()
    }
    fn levels(&self) -> &[[u32; 3]] {
        self.inner.levels()
    }
    fn info(&self) -> &SourceInfo {
        self.inner.info()
    }
    fn read_region(&self, region: &Region, out: &mut Voxels) -> vkvol::Result<()> {
        let last = self.levels().len() as u32 - 1;
        if region.level < last {
            let apron = i64::from(vkvol::render::pool::APRON);
            if ((region.origin[0] + apron) / 32) % 2 == 0 {
                let (lock, cond) = &*self.release;
                let mut go = lock.lock().unwrap();
                while !*go {
                    go = cond.wait(go).unwrap();
                }
            } else {
                return Err(vkvol::Error::volume("stalling", "the server answered 500"));
            }
        }
        self.inner.read_region(region, out)
    }
}

#[test]
fn stalled_and_failed_reads_are_drawn_from_coarser_levels() {
    let Some(mut r) = renderer() else { return };
    let inner = shells([128, 96, 80]);
    let last = inner.levels().len() as u32 - 1;
    let s = scene("0");
    let coarsest = exact(&mut r, &inner, 200, &at_level(&s, last));
    let release = Arc::new((Mutex::new(false), Condvar::new()));
    let source: Arc<dyn BrickSource> = Arc::new(Stalling {
        inner,
        release: release.clone(),
    });
    let pool = budget(&r, 200);
    r.upload_paged(source.clone(), pool).expect("upload");
    let options = StreamOptions {
        stall_after: Duration::from_millis(30),
        retry_after: Duration::from_secs(30),
        ..StreamOptions::default()
    };
    let mut streamer = Streamer::new(source, options, no_wake()).expect("streamer");
    let started = Instant::now();
    let mut last_frame = None;
    let mut frames = 0;
    while started.elapsed() < Duration::from_millis(400) {
        let f = r
            .render_stream(&s, OutputFormat::Rgba32f, &mut streamer)
            .expect("frame");
        let d = max_diff(&f.rendered.frame, &coarsest);
        assert!(
            d <= SAME,
            "frame {frames}: not the coarser level's image ({d})"
        );
        assert!(!f.complete);
        frames += 1;
        last_frame = Some(f);
        std::thread::sleep(Duration::from_millis(5));
    }
    let f = last_frame.expect("a frame");
    eprintln!(
        "stalling source: {frames} frames in 400 ms, {} stalled, {} failed ({:?})",
        f.stats.stalled, f.stats.failed, f.stats.error
    );
    assert!(f.stats.stalled > 0, "{:?}", f.stats);
    assert!(f.stats.failed > 0, "{:?}", f.stats);
    assert!(f.stats.error.as_deref().is_some_and(|e| e.contains("500")));
    *release.0.lock().unwrap() = true;
    release.1.notify_all();
    drop(streamer);
    assert_validation_silent(r.device());
}

/// `scene` at the viewer's render scale `divisor` ([`vkvol::viewer::scale`]), reading the
/// levels of the full-scale frame under `"auto"` as a still streamed view's reduced frames do.
fn at_scale(scene: &Scene, divisor: u32) -> Scene {
    let mut s = scene.clone();
    s.camera.width = scaled(scene.camera.width, divisor);
    s.camera.height = scaled(scene.camera.height, divisor);
    if matches!(scene.render.lod, LodSetting::Named(_)) {
        s.render.lod_bias = lod_bias_for(scene.render.lod_bias, divisor);
    }
    s
}

#[test]
fn a_streamed_view_starts_small_and_sharpens_to_the_exact_full_scale_image() {
    let Some(mut r) = renderer() else { return };
    let source = shells([128, 96, 80]);
    let slots = 200;
    for lod in ["0", r#""auto""#] {
        let s = scene(lod);
        let full = exact(&mut r, &source, slots, &s);
        let pool = budget(&r, slots);
        r.upload_paged(source.clone(), pool).expect("upload");
        let mut streamer =
            Streamer::new(source.clone(), StreamOptions::default(), no_wake()).expect("streamer");
        // The viewer's controller, as it drives a still streamed view.
        let mut scale = RenderScale::new(100.0);
        let mut sizes = Vec::new();
        let mut last = None;
        for n in 0..4000 {
            let divisor = scale.decide(&s, false, true);
            let shown = at_scale(&s, divisor);
            let began = Instant::now();
            let f = r
                .render_stream(&shown, OutputFormat::Rgba32f, &mut streamer)
                .expect("streamed frame");
            let (w, h) = (f.rendered.frame.width, f.rendered.frame.height);
            scale.measured(
                began.elapsed().as_secs_f64() * 1e3,
                u64::from(w) * u64::from(h),
                f.complete,
            );
            assert_eq!((w, h), (shown.camera.width, shown.camera.height));
            // Every frame, at every scale and across each change of scale, is drawn.
            assert!(
                drew(&f.rendered.frame),
                "{lod}: frame {n} at 1/{divisor} was not drawn"
            );
            if sizes.last() != Some(&(divisor, w, h)) {
                sizes.push((divisor, w, h));
            }
            if f.complete && divisor == 1 {
                last = Some((f, n + 1));
                break;
            }
            if !f.again {
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        let (done, frames) = last.expect("the view reached full scale, complete");
        let d = max_diff(&done.rendered.frame, &full);
        eprintln!(
            "lod {lod}: scales {sizes:?}, complete at full scale after {frames} frames, {d:.2e}"
        );
        assert_eq!(sizes[0].0, 8, "{lod}: the first frame is the smallest");
        assert_eq!((sizes[0].1, sizes[0].2), (8, 6));
        assert!(
            sizes.windows(2).all(|p| p[1].0 < p[0].0),
            "{lod}: a still view only sharpens: {sizes:?}"
        );
        assert_eq!(done.rendered.frame.width, 64);
        assert!(d <= SAME, "{lod}: the complete full-scale frame: {d}");
        drop(streamer);
        assert_validation_silent(r.device());
    }
}

#[test]
fn reduced_frames_of_a_still_auto_view_ask_for_the_full_frames_bricks() {
    let Some(mut r) = renderer() else { return };
    let source = shells([128, 96, 80]);
    let s = scene(r#""auto""#);
    let levels_asked = |r: &mut Renderer, shown: &Scene| {
        let pool = budget(r, 200);
        r.upload_paged(source.clone(), pool).expect("upload");
        let mut streamer =
            Streamer::new(source.clone(), StreamOptions::default(), no_wake()).expect("streamer");
        let f = r
            .render_stream(shown, OutputFormat::Rgba32f, &mut streamer)
            .expect("frame");
        f.stats.levels_asked
    };
    let full = levels_asked(&mut r, &s);
    let mut plain = s.clone();
    plain.camera.width /= 4;
    plain.camera.height /= 4;
    let small = levels_asked(&mut r, &plain);
    let compensated = levels_asked(&mut r, &at_scale(&s, 4));
    eprintln!("levels asked: full {full:#b}, 1/4 {small:#b}, 1/4 with the bias {compensated:#b}");
    assert_ne!(full, 0);
    assert_ne!(
        small, full,
        "a quarter-size frame reads coarser levels by itself"
    );
    assert_eq!(
        compensated.trailing_zeros(),
        full.trailing_zeros(),
        "the finest level asked"
    );
    assert_validation_silent(r.device());
}

/// The viewer's dynamic resolution changes the frame's size at each step (1, 1/2, 1/4, 1/8 of
/// each side). The rays' request and state buffers, reserved once for the full-scale frame (as
/// the viewer does when the volume opens), serve every scale: the census of Vulkan objects
/// made while the scale goes back and forth holds no buffer but the output target's, which
/// each size remakes (its image and three buffers: the sample counts and two readbacks). The
/// full-scale frame after the round trip is the one before it.
#[test]
fn changing_the_render_scale_allocates_no_ray_buffer() {
    use vkvol::vk::census;
    let Some(mut r) = renderer() else { return };
    let source = shells([128, 96, 80]);
    let s = scene("0");
    let pool = budget(&r, 200);
    r.upload_paged(source.clone(), pool).expect("upload");
    r.reserve_frame_buffers(u64::from(s.camera.width) * u64::from(s.camera.height))
        .expect("reserve");
    let mut streamer =
        Streamer::new(source.clone(), StreamOptions::default(), no_wake()).expect("streamer");
    // The first full frame, complete: every brick the view reads is resident, so nothing is
    // uploaded (no staging buffer) while the scale changes.
    let (first, _) = stream_until_complete(&mut r, &mut streamer, &s, 4000);
    let before = census::made();
    let divisors = [2, 4, 8, 4, 2, 1, 8, 1, 4, 1];
    let mut last = None;
    for divisor in divisors {
        let shown = at_scale(&s, divisor);
        let f = r
            .render_stream(&shown, OutputFormat::Rgba32f, &mut streamer)
            .expect("streamed frame");
        assert!(drew(&f.rendered.frame), "the frame at 1/{divisor}");
        assert_eq!(f.rendered.frame.width, shown.camera.width);
        last = Some(f);
    }
    let made = census::made();
    let (buffers, images) = (made.buffers - before.buffers, made.images - before.images);
    eprintln!(
        "{} scale changes made {images} images, {buffers} buffers, {} allocations",
        divisors.len(),
        made.allocations - before.allocations
    );
    assert_eq!(images, divisors.len() as i64, "one output image per size");
    assert_eq!(
        buffers,
        3 * images,
        "buffers made beyond the output targets' three per image: the ray buffers were \
         reallocated"
    );
    let last = last.expect("frames");
    assert!(last.complete);
    let d = max_diff(&last.rendered.frame, &first.rendered.frame);
    assert!(d <= SAME, "the full-scale frame after the round trip: {d}");
    drop(streamer);
    assert_validation_silent(r.device());
}
