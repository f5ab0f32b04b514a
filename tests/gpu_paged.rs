//! Paged volumes (SPEC §8) against unpaged ones on lavapipe with validation on: the complete
//! paged image at `lod: 0` equals the unpaged image of the same volume in the layout whose
//! filter the pool reads as (slice pairs on lavapipe; a plain 3D texture on a GPU, and in
//! `a_pool_in_a_3d_texture_equals_unpaged`), with a pool smaller than the frame's working set (eviction and several passes forced); a
//! fixed level equals the unpaged image of that level; while bricks are missing, the image is
//! that of the resident (coarsest) level; a budget under the coarsest level is refused.

mod common;

use std::sync::Arc;

use common::{assert_validation_silent, drew, max_diff, renderer, small_scene};
use vkvol::frame::Frame;
use vkvol::render::{
    MIN_FREE_SLOTS, OutputFormat, PagedMode, PagedRendered, PoolBudget, Renderer, VolumeLayout,
};
use vkvol::scene::Scene;
use vkvol::volume::Volume;
use vkvol::volume::bricks::{BrickSource, MemoryPyramid, Precision};

/// A banded TF with sharp edges, so a wrong sample shows.
const BANDED_TF: &str = r#""transfer_function": {"points": [
    {"d": 0.0, "rgba": [0, 0, 0, 0]}, {"d": 0.3, "rgba": [0, 0, 0, 0]},
    {"d": 0.4, "rgba": [0.2, 0.4, 1.0, 0.1]}, {"d": 0.55, "rgba": [0, 0, 0, 0]},
    {"d": 0.7, "rgba": [1.0, 0.6, 0.1, 0.4]}, {"d": 1.0, "rgba": [1, 1, 1, 0.9]}]}"#;

/// 128 x 96 x 80 voxels (4 x 3 x 3 bricks of 32 at level 0, sides that are not multiples of 32
/// past level 0) of shells around brick corners and a ripple along x: structure that straddles
/// every brick border.
fn straddling_volume() -> Volume {
    let dims = [128u32, 96, 80];
    let mut data = Vec::with_capacity(128 * 96 * 80);
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                let d = |c: [f64; 3]| {
                    let p = [f64::from(x), f64::from(y), f64::from(z)];
                    ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt()
                };
                let shell = |c, r: f64| (-(d(c) - r).powi(2) / 18.0).exp();
                let v = 0.9 * shell([64.0, 32.0, 32.0], 20.0)
                    + 0.7 * shell([32.5, 64.0, 48.0], 14.0)
                    + 0.25 * (0.5 + 0.5 * (f64::from(x) * 0.35).sin()) * f64::from(z) / 80.0;
                data.push((v.min(1.0) * 255.0).round() as u8);
            }
        }
    }
    common::u8_volume("straddling", dims, data)
}

/// The GPU budget of a pool of at least `slots` slots of `slot_bytes` each: one slot more for
/// the near-cube atlas's rounding (`pool_slots`), tables under 64 KiB.
fn budget(slots: u32, slot_bytes: u64) -> PoolBudget {
    PoolBudget {
        gpu_bytes: u64::from(slots + 1) * slot_bytes + (64 << 10),
    }
}

/// The unpaged image of `volume` in the layout whose filter the renderer's pool reads as (a
/// plain 3D texture, or slice pairs on a CPU device).
fn unpaged(r: &mut Renderer, scene: &Scene, volume: &Volume) -> Frame {
    let out = unpaged_rendered(r, scene, volume);
    assert_validation_silent(r.device());
    out.frame
}

/// Renders `scene` over `source` paged in a pool of `slots` slots, as `mode` says.
fn paged(
    r: &mut Renderer,
    scene: &Scene,
    source: Arc<dyn BrickSource>,
    slots: u32,
    mode: PagedMode,
) -> PagedRendered {
    let bytes = r.pool_slot_bytes(source.precision());
    r.upload_paged(source, budget(slots, bytes))
        .expect("paged upload");
    let out = r
        .render_paged(scene, OutputFormat::Rgba32f, mode)
        .expect("paged render");
    assert_validation_silent(r.device());
    out
}

/// The coarsest level and MIN_FREE_SLOTS bricks: under half of level 0's 36 bricks.
const SMALL_POOL: u32 = 1 + MIN_FREE_SLOTS;

const EXACT: PagedMode = PagedMode::Exact { max_passes: 2000 };

/// Pixels that differ beyond 1e-6 in some channel.
fn differing(a: &Frame, b: &Frame) -> usize {
    a.pixels
        .iter()
        .zip(&b.pixels)
        .filter(|(p, q)| {
            (0..4).any(|c| {
                (p[c] - q[c]).abs().partial_cmp(&1e-6) != Some(std::cmp::Ordering::Less)
                    && p[c] != q[c]
            })
        })
        .count()
}

/// Paged at `lod: 0` in a pool of `pool` slots (the frame reads far more) against unpaged: the same image. lavapipe's 8-bit filter weights can round
/// one texel coordinate differently in the atlas: a few samples off by a weight step are
/// allowed, far under SPEC §7's DVR tolerance.
fn check_equal(name: &str, scene: &Scene, volume: &Volume, pool: u32) {
    check_equal_in(None, name, scene, volume, pool);
}

/// [`check_equal`] with the pool (and the unpaged volume) in `layout`, else the device's.
fn check_equal_in(
    layout: Option<VolumeLayout>,
    name: &str,
    scene: &Scene,
    volume: &Volume,
    pool: u32,
) {
    let Some(mut r) = renderer() else { return };
    r.set_volume_layout(layout);
    let want = unpaged(&mut r, scene, volume);
    assert!(drew(&want), "{name}: the unpaged image is empty");
    let source = Arc::new(MemoryPyramid::new(name, Arc::new(volume.clone())));
    let levels = source.levels().len();
    let got = paged(&mut r, scene, source, pool, EXACT);
    let stats = r.paged_stats().expect("paged").clone();
    let d = max_diff(&got.rendered.frame, &want);
    let n = differing(&got.rendered.frame, &want);
    eprintln!(
        "{name}: {levels} levels, {} passes, {} bricks loaded ({} empty), pool {} slots, \
         max diff {d:.2e}, {n} pixels differ",
        got.passes, got.loaded, stats.bricks_empty, stats.slots
    );
    assert!(
        got.passes > 2,
        "{name}: the pool held the frame ({} passes)",
        got.passes
    );
    assert!(
        got.loaded > u64::from(pool),
        "{name}: no eviction ({} loaded)",
        got.loaded
    );
    assert!(got.rendered.samples > 0, "{name}: no samples");
    let dir = common::artefact_dir();
    let _ = got
        .rendered
        .frame
        .save_png(&dir.join(format!("{name}.paged.png")), true);
    let _ = want.save_png(&dir.join(format!("{name}.unpaged.png")), true);
    let pixels = want.pixels.len();
    assert!(
        d <= 2.0 / 255.0 && n * 200 <= pixels,
        "{name}: paged differs from unpaged: max {d}, {n} of {pixels} pixels"
    );
}

fn scene(extra: &str) -> Scene {
    small_scene(&format!(", {extra}"), 96, 80)
}

#[test]
fn paged_dvr_equals_unpaged() {
    let s = scene(&format!(r#""render": {{"step": 0.01}}, {BANDED_TF}"#));
    check_equal("paged_dvr", &s, &straddling_volume(), SMALL_POOL);
}

#[test]
fn paged_dvr_without_skipping_equals_unpaged() {
    let s = scene(&format!(
        r#""render": {{"step": 0.01, "empty_space_skipping": false}}, {BANDED_TF}"#
    ));
    check_equal("paged_dvr_noskip", &s, &straddling_volume(), SMALL_POOL);
}

#[test]
fn paged_shaded_dvr_equals_unpaged() {
    let s = scene(&format!(
        r#""render": {{"step": 0.01, "shading": {{}}}}, {BANDED_TF}"#
    ));
    check_equal("paged_dvr_shaded", &s, &straddling_volume(), SMALL_POOL);
}

/// Gradient taps 3.2 texels out (h = 0.05 over 128 voxels), past the slot's apron: the segments
/// read them through the face neighbours' slots (or, where one is missing, the general way),
/// in the small pool and with every brick resident.
#[test]
fn paged_shaded_dvr_with_far_taps_equals_unpaged() {
    let s = scene(&format!(
        r#""render": {{"step": 0.01, "shading": {{"gradient_h": 0.05}}}}, {BANDED_TF}"#
    ));
    let volume = straddling_volume();
    check_equal("paged_dvr_far_taps", &s, &volume, SMALL_POOL);
    let Some(mut r) = renderer() else { return };
    let want = unpaged(&mut r, &s, &volume);
    let source = Arc::new(MemoryPyramid::new("far taps", Arc::new(volume)));
    paged(&mut r, &s, source, 200, EXACT);
    let got = r
        .render_paged(&s, OutputFormat::Rgba32f, EXACT)
        .expect("paged render");
    assert_eq!(got.passes, 1, "not resident");
    let d = max_diff(&got.rendered.frame, &want);
    let n = differing(&got.rendered.frame, &want);
    eprintln!("far taps, every brick resident: max diff {d:.2e}, {n} pixels differ");
    let pixels = want.pixels.len();
    assert!(
        d <= 2.0 / 255.0 && n * 200 <= pixels,
        "far taps: {d}, {n} pixels"
    );
    assert_validation_silent(r.device());
}

/// The pool in a 3D texture (a GPU's) on any device, against the volume in one: DVR, shaded
/// DVR and iso.
#[test]
fn a_pool_in_a_3d_texture_equals_unpaged() {
    let volume = straddling_volume();
    let in_3d = Some(VolumeLayout::Texture3D);
    let s = scene(&format!(r#""render": {{"step": 0.01}}, {BANDED_TF}"#));
    check_equal_in(in_3d, "paged_dvr_3d", &s, &volume, SMALL_POOL);
    let s = scene(&format!(
        r#""render": {{"step": 0.01, "shading": {{}}}}, {BANDED_TF}"#
    ));
    check_equal_in(in_3d, "paged_dvr_shaded_3d", &s, &volume, SMALL_POOL);
    let s = scene(
        r#""render": {"mode": "iso", "classification": "gray", "step": 0.01, "threshold": 0.45}"#,
    );
    check_equal_in(in_3d, "paged_iso_3d", &s, &volume, SMALL_POOL);
}

/// `render.integral_error` over a paged volume (`vkvol render`): the uniform step the search
/// chose on probes drawn through the pool, and the image of that step, which equals the unpaged
/// image at the same step; for MIP (whose unpaged choice is uniform too) the same step as the
/// unpaged renderer's, from its own probes.
#[test]
fn integral_error_on_a_paged_volume_takes_the_step_its_probes_chose() {
    let Some(mut r) = renderer() else { return };
    let volume = straddling_volume();
    let bound = r#""integral_error": 0.0039216"#;
    for (name, extra) in [
        (
            "dvr",
            format!(
                r#""render": {{"step": 0.02, {bound},
                    "opacity_correction": {{"reference_step": 0.01}}}}, {BANDED_TF}"#
            ),
        ),
        (
            "mip",
            format!(r#""render": {{"mode": "mip", "step": 0.02, "threshold": 0.2, {bound}}}"#),
        ),
    ] {
        let s = scene(&extra);
        let source = Arc::new(MemoryPyramid::new(name, Arc::new(volume.clone())));
        let got = paged(&mut r, &s, source, SMALL_POOL, EXACT);
        assert!(
            drew(&got.rendered.frame),
            "{name}: the paged image is empty"
        );
        let choice = r
            .paged_integral_choice(&s)
            .expect("choice")
            .expect("integral_error applies");
        assert_eq!(choice.threshold, 0.0, "{name}: a paged choice is uniform");
        // A streamed frame never waits on reads, which the probes would.
        let streamed = r
            .render_paged(
                &s,
                OutputFormat::Rgba32f,
                PagedMode::Streaming { upload_bricks: 4 },
            )
            .expect_err("a streamed frame refuses integral_error")
            .to_string();
        assert!(streamed.contains("not while it streams"), "{streamed}");
        assert!(choice.met, "{name}: no step met the bound: {choice:?}");
        assert!(
            (choice.step / 0.02 - 1.0).abs() > 0.05,
            "{name}: the step was not moved from render.step: {choice:?}"
        );
        let at_step = vkvol::scene::steps::stepped(&s, choice.step);
        let want = unpaged(&mut r, &at_step, &volume);
        let d = max_diff(&got.rendered.frame, &want);
        let n = differing(&got.rendered.frame, &want);
        eprintln!(
            "{name}: paged integral_error step {:.5} ({} probes), {} passes, against unpaged \
             at that step: max {d:.2e}, {n} pixels",
            choice.step, choice.probes, got.passes
        );
        assert!(
            d <= 2.0 / 255.0 && n * 200 <= want.pixels.len(),
            "{name}: the paged image is not the image of the step chosen: {d}, {n} pixels"
        );
        if name == "mip" {
            let filter = r.pool_filter_layout();
            r.set_volume_layout(Some(filter));
            r.upload_volume(&volume).expect("upload");
            r.set_volume_layout(None);
            let unpaged = r.integral_choice(&s).expect("choice").expect("applies");
            // The step moves with the probes' 99th percentile, which moves by whole levels:
            // the slots' rounding of a few pixels moves it within the 10% the GPU and the f64
            // reference are held to (tests/integral_error.rs). Here 0.01466 against 0.01571.
            assert!(
                (choice.step / unpaged.step - 1.0).abs() < 0.1,
                "mip: paged step {} against the unpaged renderer's {}: {choice:?} {unpaged:?}",
                choice.step,
                unpaged.step
            );
        }
    }
    assert_validation_silent(r.device());
}

#[test]
fn paged_mip_equals_unpaged() {
    let s = scene(r#""render": {"mode": "mip", "step": 0.01, "threshold": 0.2}"#);
    check_equal("paged_mip", &s, &straddling_volume(), SMALL_POOL);
}

#[test]
fn paged_iso_equals_unpaged() {
    let s = scene(
        r#""render": {"mode": "iso", "classification": "gray", "step": 0.01, "threshold": 0.45}"#,
    );
    check_equal("paged_iso", &s, &straddling_volume(), SMALL_POOL);
}

#[test]
fn paged_shared_dataset_equals_unpaged() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/engine.json");
    let Ok(mut s) = Scene::load(&path) else {
        eprintln!("skipping: {} does not load", path.display());
        return;
    };
    let manifest = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let dirs = [
        std::env::var_os("VKVOL_VOLUMES").map(std::path::PathBuf::from),
        Some(manifest.join("../shared/volumes")),
        Some(manifest.join("../../shared/volumes")),
    ];
    let Some(file) = dirs
        .into_iter()
        .flatten()
        .map(|d| d.join("Engine.pvm"))
        .find(|f| f.is_file())
    else {
        eprintln!("skipping: Engine.pvm not found in the shared volumes (set VKVOL_VOLUMES)");
        return;
    };
    let volume = vkvol::volume::formats::load(&file, &Default::default()).expect("Engine loads");
    s.render.adaptive_error = 0.0;
    s.render.integral_error = 0.0;
    if let Some(sh) = s.render.shading.as_mut() {
        // The precomputed gradient volume is a whole-volume table: paged DVR shades on the fly.
        sh.gradients = vkvol::scene::GradientSource::OnTheFly;
    }
    s.render.preintegrated = false;
    s.camera.width = 96;
    s.camera.height = 96;
    // 256 x 256 x 128: 256 bricks at level 0, a few hundred with the coarser levels.
    check_equal("paged_engine", &s, &volume, 64);
}

/// The four modes the skipping tests compare: name, the `render` keys, and the transfer
/// function's JSON to follow them (DVR's banded one, or none).
fn skipping_modes() -> [(&'static str, &'static str, String); 4] {
    let tf = format!(", {BANDED_TF}");
    [
        ("dvr", r#""step": 0.01"#, tf.clone()),
        ("shaded", r#""step": 0.01, "shading": {}"#, tf),
        (
            "mip",
            r#""mode": "mip", "step": 0.01, "threshold": 0.2"#,
            String::new(),
        ),
        (
            "iso",
            r#""mode": "iso", "classification": "gray", "step": 0.01, "threshold": 0.45"#,
            String::new(),
        ),
    ]
}

/// Skipping composes with paging: each paged frame with and without empty-space skipping is
/// the same bit for bit (the march skips the samples of empty bricks, and with gradient taps
/// those of resident bricks it marks skipped), and skipping took fewer samples: with every
/// brick resident, and in a pool smaller than the frame (eviction, rays stopped and resumed).
/// In the small pool DVR, MIP and iso are equal bit for bit. Shaded DVR there, and every mode
/// with every brick resident, are held to check_equal's bound instead: in the small pool where
/// rays stop differs with skipping, and a stopped sample is read again the general way (through
/// the page tables), whose texel coordinates lavapipe may round an ulp apart from a segment's;
/// with every brick resident, DVR's bricks sit in other slots (below).
#[test]
fn paged_skipping_changes_no_image() {
    let volume = straddling_volume();
    let Some(mut r) = renderer() else { return };
    for (name, render, tf) in skipping_modes() {
        for pool in [SMALL_POOL, 200] {
            let [with, without] = [true, false].map(|skip| {
                let s = scene(&format!(
                    r#""render": {{{render}, "empty_space_skipping": {skip}}}{tf}"#
                ));
                let source = Arc::new(MemoryPyramid::new(name, Arc::new(volume.clone())));
                let first = paged(&mut r, &s, source, pool, EXACT);
                if pool == SMALL_POOL {
                    return first;
                }
                // The pool holds the frame: the second finds every brick resident (one pass).
                let again = r
                    .render_paged(&s, OutputFormat::Rgba32f, EXACT)
                    .expect("paged render");
                assert_eq!(again.passes, 1, "{name}: not resident");
                again
            });
            let d = max_diff(&with.rendered.frame, &without.rendered.frame);
            let n = differing(&with.rendered.frame, &without.rendered.frame);
            eprintln!(
                "{name}, pool {pool}: skipping {} samples in {} passes, without {} in {}, max \
                 diff {d:e}, {n} pixels differ",
                with.rendered.samples, with.passes, without.rendered.samples, without.passes
            );
            assert!(drew(&without.rendered.frame), "{name}: nothing drawn");
            if name == "shaded" || pool != SMALL_POOL {
                // DVR's empty bricks take no slot with skipping: the others sit in other slots,
                // and a sample's atlas coordinate (x + the slot's offset) rounds with the slot's
                // place: 1 pixel of 7680 off by 2.5e-3 (docs/perf.md §13, second round).
                let pixels = with.rendered.frame.pixels.len();
                assert!(
                    d <= 2.0 / 255.0 && n * 200 <= pixels,
                    "{name}, pool {pool}: {d}, {n} pixels"
                );
            } else {
                assert_eq!(
                    d, 0.0,
                    "{name}, pool {pool}: skipping changed the paged image"
                );
            }
            assert!(
                with.rendered.samples < without.rendered.samples,
                "{name}: nothing was skipped"
            );
        }
    }
    assert_validation_silent(r.device());
}

/// A fixed level renders that level: the unpaged image of the pyramid's level 1.
#[test]
fn a_fixed_level_equals_the_unpaged_image_of_that_level() {
    let volume = straddling_volume();
    let s = scene(&format!(
        r#""render": {{"step": 0.01, "lod": 1}}, {BANDED_TF}"#
    ));
    let pyramid = Arc::new(MemoryPyramid::new("fixed", Arc::new(volume)));
    let level = pyramid.level(1).expect("level 1").as_ref().clone();
    let Some(mut r) = renderer() else { return };
    let want = unpaged(
        &mut r,
        &scene(&format!(r#""render": {{"step": 0.01}}, {BANDED_TF}"#)),
        &level,
    );
    let got = paged(&mut r, &s, pyramid, 1 + MIN_FREE_SLOTS, EXACT);
    let d = max_diff(&got.rendered.frame, &want);
    eprintln!("fixed level 1: {} passes, max diff {d:.2e}", got.passes);
    assert!(drew(&want));
    assert!(d <= 2.0 / 255.0, "level 1 paged against unpaged: {d}");
    // An exact frame's rays stop at a missing brick without reading a coarser level in its
    // place (they used to read level 2 there, and ask for its bricks).
    assert_eq!(
        r.paged_stats().expect("paged").levels_used,
        0b010,
        "level 1 read, and only it"
    );
}

/// While only the pinned coarsest level is resident, a streaming frame reads it everywhere: the
/// unpaged image of the coarsest level, no holes; its requests are for level 0.
#[test]
fn the_streaming_fallback_is_the_image_of_the_resident_level() {
    let volume = straddling_volume();
    let s = scene(&format!(r#""render": {{"step": 0.01}}, {BANDED_TF}"#));
    let pyramid = Arc::new(MemoryPyramid::new("fallback", Arc::new(volume)));
    let last = pyramid.levels().len() - 1;
    let coarsest = pyramid.level(last).expect("coarsest").as_ref().clone();
    let Some(mut r) = renderer() else { return };
    let want = unpaged(&mut r, &s, &coarsest);
    let streaming = PagedMode::Streaming { upload_bricks: 0 };
    let got = paged(&mut r, &s, pyramid, 1 + MIN_FREE_SLOTS, streaming);
    let d = max_diff(&got.rendered.frame, &want);
    eprintln!(
        "fallback: {} bricks asked for, max diff {d:.2e}",
        got.requested
    );
    assert!(drew(&want));
    assert!(got.requested > 0, "level 0 was asked for");
    assert_eq!(got.loaded, 0);
    assert!(d <= 2.0 / 255.0, "fallback against the coarsest level: {d}");
    // The coarsest level is never evicted: a frame that loads everything still reads it.
    let stats = r.paged_stats().expect("paged");
    assert_eq!(stats.pinned, 1);
}

/// A working set far over the pool (level 0 of 36 bricks, a pool of 17, a view through all of
/// it) still completes: the exact frame converges pass by pass.
#[test]
fn thrash_completes() {
    let volume = straddling_volume();
    let s = small_scene(r#", "render": {"mode": "mip", "step": 0.005}"#, 64, 64);
    let Some(mut r) = renderer() else { return };
    let want = unpaged(&mut r, &s, &volume);
    let pyramid = Arc::new(MemoryPyramid::new("thrash", Arc::new(volume)));
    let got = paged(&mut r, &s, pyramid, 1 + MIN_FREE_SLOTS, EXACT);
    eprintln!("thrash: {} passes, {} loaded", got.passes, got.loaded);
    assert!(got.loaded >= 36, "every level-0 brick read");
    assert!(max_diff(&got.rendered.frame, &want) <= 2.0 / 255.0);
}

/// A GPU budget under the coarsest level and a frame's bricks is refused before any GPU work,
/// saying what it would take.
#[test]
fn a_budget_under_the_coarsest_level_is_refused() {
    let Some(mut r) = renderer() else { return };
    let pyramid = Arc::new(MemoryPyramid::new("small", Arc::new(straddling_volume())));
    let slot = r.pool_slot_bytes(Precision::U8);
    let err = r
        .upload_paged(
            pyramid,
            PoolBudget {
                gpu_bytes: u64::from(MIN_FREE_SLOTS) * slot,
            },
        )
        .expect_err("refused")
        .to_string();
    assert!(err.contains("coarsest level needs 1"), "{err}");
    assert!(err.contains("give at least"), "{err}");
    assert_validation_silent(r.device());
}

/// `"auto"` at its two clamps is level 0 everywhere (bias -64: the unpaged image) and the
/// coarsest level everywhere (bias 64); at bias 0 a view from afar reads several levels and
/// completes.
#[test]
fn auto_levels_follow_the_distance_rule() {
    let volume = straddling_volume();
    let tf = BANDED_TF;
    let at = |bias: i32| {
        scene(&format!(
            r#""render": {{"step": 0.01, "lod": "auto", "lod_bias": {bias}}}, {tf}"#
        ))
    };
    let plain = scene(&format!(r#""render": {{"step": 0.01}}, {tf}"#));
    let pyramid = Arc::new(MemoryPyramid::new("auto", Arc::new(volume.clone())));
    let last = pyramid.levels().len() - 1;
    let coarsest = pyramid.level(last).expect("coarsest").as_ref().clone();
    let Some(mut r) = renderer() else { return };
    let fine = unpaged(&mut r, &plain, &volume);
    let coarse = unpaged(&mut r, &plain, &coarsest);
    let got = paged(&mut r, &at(-64), pyramid.clone(), SMALL_POOL, EXACT);
    assert_eq!(
        max_diff(&got.rendered.frame, &fine),
        0.0,
        "bias -64: level 0"
    );
    assert_eq!(r.paged_stats().expect("paged").levels_used & 1, 1);
    let got = paged(&mut r, &at(64), pyramid.clone(), SMALL_POOL, EXACT);
    assert_eq!(
        max_diff(&got.rendered.frame, &coarse),
        0.0,
        "bias 64: the coarsest level"
    );
    assert_eq!(r.paged_stats().expect("paged").levels_used, 1 << last);
    // At 96 x 80 pixels from 2.6 to 4.6 units a pixel spans 1.7 to 3 level-0 voxels: levels 0
    // (w / v0 < 2) in front and 1 behind.
    let got = paged(&mut r, &at(0), pyramid, SMALL_POOL, EXACT);
    let used = r.paged_stats().expect("paged").levels_used;
    eprintln!("auto: levels {used:#b}, {} passes", got.passes);
    assert_eq!(used & 0b11, 0b11, "levels {used:#b}");
    assert!(drew(&got.rendered.frame));
}

/// The probes of `--estimate-error` (and of `integral_error`) on a paged volume are drawn at a
/// fraction of the frame's size; at `"auto"` they read the levels the frame reads, not the
/// coarser ones their own larger pixels would pick.
#[test]
fn paged_probes_read_the_levels_of_their_frame() {
    let volume = straddling_volume();
    let at = |w, h| {
        small_scene(
            &format!(r#", "render": {{"step": 0.01, "lod": "auto", "lod_bias": 1}}, {BANDED_TF}"#),
            w,
            h,
        )
    };
    // 320 x 256, probed at 160 x 128 (`policy::integral::probe_size`).
    let (frame, probe_sized) = (at(320, 256), at(160, 128));
    let pyramid = Arc::new(MemoryPyramid::new("probes", Arc::new(volume)));
    let Some(mut r) = renderer() else { return };
    // Room for every brick (the pool takes no more slots than the pyramid's bricks).
    paged(&mut r, &frame, pyramid, 200, EXACT);
    // The levels an exact image of a view reads.
    let mut levels_of = |s: &Scene| {
        let got = r
            .render_paged(s, OutputFormat::Rgba32f, EXACT)
            .expect("paged render");
        assert!(drew(&got.rendered.frame), "the paged image is empty");
        r.paged_stats().expect("paged").levels_used
    };
    let (frame_levels, own_levels) = (levels_of(&frame), levels_of(&probe_sized));
    assert_ne!(
        frame_levels, own_levels,
        "the probe's size picks the frame's levels anyway: the test shows nothing"
    );
    let e = r.paged_estimate_error(&frame).expect("estimate");
    let probe_levels = r.paged_stats().expect("paged").levels_used;
    eprintln!(
        "frame levels {frame_levels:#b}, probe-sized frame {own_levels:#b}, last probe's \
         {probe_levels:#b}, estimate RMSE {:.3}/255",
        e.rmse * 255.0
    );
    assert_eq!(
        probe_levels, frame_levels,
        "the probes read other levels than their frame"
    );
    assert!(e.rmse > 0.0 && e.rmse.is_finite(), "{e:?}");
    assert_validation_silent(r.device());
}

/// `"auto"` where a view reads levels 0 and 1 by distance, against the f64 reference on the
/// same levels (SPEC 8: every paged image has a CPU image to equal), DVR, MIP and iso, within
/// the texture-filter tolerance.
#[test]
fn auto_at_mixed_levels_matches_the_reference() {
    let volume = straddling_volume();
    let pyramid = Arc::new(MemoryPyramid::new("auto", Arc::new(volume)));
    let levels: Vec<&Volume> = (0..pyramid.levels().len())
        .map(|l| pyramid.level(l).expect("level").as_ref())
        .collect();
    let Some(mut r) = renderer() else { return };
    for (name, render) in [
        ("dvr", r#""render": {"step": 0.01, "lod": "auto"}"#),
        (
            "mip",
            r#""render": {"mode": "mip", "step": 0.01, "lod": "auto"}"#,
        ),
        (
            "iso",
            // min_alpha 0: the banded TF's alpha is under iso's default of 1 everywhere.
            r#""render": {"mode": "iso", "threshold": 0.5, "step": 0.01, "lod": "auto"},
                "iso": {"min_alpha": 0.0}"#,
        ),
    ] {
        let scene = scene(&format!("{render}, {BANDED_TF}"));
        let got = paged(&mut r, &scene, pyramid.clone(), SMALL_POOL, EXACT);
        let used = r.paged_stats().expect("paged").levels_used;
        assert_eq!(used & 0b11, 0b11, "{name}: levels {used:#b}, not mixed");
        assert!(drew(&got.rendered.frame), "{name}: nothing drawn");
        let cpu = vkvol::reference::render_levels(&scene, &levels, scene.render.lod_policy())
            .expect("reference");
        // Iso hinges on where a ray first crosses the isovalue, and a sample at the distance
        // where the level changes reads one level in f32 and the other in f64: such a pixel
        // flips (any size), as at silhouettes in tests/gpu_iso.rs, whose bounds it takes
        // (measured here: 0.64% of pixels beyond 4/255, RMSE 0.0049).
        let tolerance = match name {
            "iso" => common::Tolerance {
                rmse: 0.04,
                outlier_fraction: 0.02,
                max_abs: 1.0,
                ..common::TEXTURE_FILTER
            },
            _ => common::TEXTURE_FILTER,
        };
        common::assert_close(
            &format!("paged_auto_{name}"),
            &got.rendered.frame,
            &cpu,
            tolerance,
        );
    }
}

/// Levels other than 0 are not silently drawn from level 0 by the unpaged renderer.
#[test]
fn the_unpaged_renderer_refuses_other_levels() {
    let Some(mut r) = renderer() else { return };
    r.upload_volume(&straddling_volume()).expect("upload");
    let s = scene(r#""render": {"lod": 1}"#);
    let err = r
        .render(&s, OutputFormat::Rgba8)
        .expect_err("refused")
        .to_string();
    assert!(err.contains("render.lod"), "{err}");
    assert_validation_silent(r.device());
}

/// Skipping the 16³ cells of resident bricks that add nothing (the page entries' cell bits)
/// changes no image: every mode with every brick resident, cells skipped against whole bricks
/// only, bit for bit (the bricks sit in the same slots), with fewer samples where some cell is
/// skipped. Iso's unpaged march walks every 16³ brick too: there the paged march takes about
/// the unpaged samples (their faces lie half a texel apart, so a few samples at the faces fall
/// the other way).
#[test]
fn skipping_cells_inside_bricks_changes_no_image() {
    let volume = straddling_volume();
    let Some(mut r) = renderer() else { return };
    for (name, render, tf) in skipping_modes() {
        let s = scene(&format!(r#""render": {{{render}}}{tf}"#));
        let plain = unpaged_rendered(&mut r, &s, &volume);
        let source = Arc::new(MemoryPyramid::new(name, Arc::new(volume.clone())));
        paged(&mut r, &s, source, 200, EXACT);
        let [cells, bricks] = [true, false].map(|on| {
            r.set_paged_cell_skipping(on).expect("cell skipping");
            let out = r
                .render_paged(&s, OutputFormat::Rgba32f, EXACT)
                .expect("paged render");
            assert_eq!(out.passes, 1, "{name}: not resident");
            out
        });
        let d = max_diff(&cells.rendered.frame, &bricks.rendered.frame);
        eprintln!(
            "{name}: cells skipped {} samples, whole bricks only {}, unpaged {}, max diff {d:e}",
            cells.rendered.samples, bricks.rendered.samples, plain.samples
        );
        assert!(drew(&cells.rendered.frame), "{name}: nothing drawn");
        assert_eq!(d, 0.0, "{name}: skipping cells changed the image");
        assert!(
            cells.rendered.samples < bricks.rendered.samples,
            "{name}: no cell was skipped"
        );
        if name == "iso" {
            let (a, b) = (cells.rendered.samples as f64, plain.samples as f64);
            assert!((a - b).abs() <= 0.05 * b, "iso: {a} samples, unpaged {b}");
        }
        r.set_paged_cell_skipping(true).expect("cell skipping");
    }
    assert_validation_silent(r.device());
}

/// The unpaged render of `volume` in a plain 3D texture, with its sample count.
fn unpaged_rendered(r: &mut Renderer, scene: &Scene, volume: &Volume) -> vkvol::render::Rendered {
    let set = r.volume_layout();
    let filter = r.pool_filter_layout();
    r.set_volume_layout(Some(filter));
    r.upload_volume(volume).expect("upload");
    let out = r.render(scene, OutputFormat::Rgba32f).expect("render");
    r.set_volume_layout(set);
    out
}
