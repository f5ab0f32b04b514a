//! A paged render holds the host budget (issue 26), measured as the summary's `peak host`
//! (VmHWM) above the render of a tiny volume under the same budgets:
//! - the OME-Zarr chunk cache lives inside it: an OME-Zarr image many times the budget, written
//!   by vkvol's own writer (`vkvol convert` of a synthetic field), draws the image the field
//!   itself draws;
//! - the exact render's loads read and stage their bricks in batches the host budget holds,
//!   however large the GPU budget (its pool) is.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn vkvol() -> Command {
    Command::new(env!("CARGO_BIN_EXE_vkvol"))
}

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vkvol-zarr-budget-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A 64x64 DVR scene of `volume` (a JSON value).
fn scene(dir: &Path, name: &str, volume: &str) -> PathBuf {
    let path = dir.join(name);
    let text = format!(
        r#"{{"volume": {volume},
 "camera": {{"eye": [0, 0, 3.5], "width": 64, "height": 64}},
 "render": {{"mode": "dvr", "step": 0.01, "opacity_correction": {{"reference_step": 0.01}}}},
 "transfer_function": {{"points": [{{"d": 0.0, "rgba": [0,0,0,0]}}, {{"d": 0.45, "rgba": [0,0,0,0]}},
   {{"d": 0.6, "rgba": [1,0.6,0.2,0.3]}}, {{"d": 1.0, "rgba": [1,1,1,0.8]}}]}}}}"#
    );
    std::fs::write(&path, text).unwrap();
    path
}

/// The host budget and GPU budget of the renders, in MiB.
const HOST_MIB: f64 = 16.0;
const GPU_MIB: f64 = 8.0;

/// Renders `scene` paged under the budgets (validation on); the peak resident MiB the summary
/// line reports.
fn render(scene: &Path, out: &Path, cache: &Path) -> f64 {
    render_under(scene, out, cache, GPU_MIB).0
}

/// `render` with a GPU budget of `gpu_mib`; also the summary line.
fn render_under(scene: &Path, out: &Path, cache: &Path, gpu_mib: f64) -> (f64, String) {
    let run = vkvol()
        .args(["--validate", "render", "--paged", "--gpu-budget"])
        .arg(gpu_mib.to_string())
        .arg("--host-budget")
        .arg(HOST_MIB.to_string())
        .arg("--cache-dir")
        .arg(cache)
        .arg("--out")
        .arg(out)
        .arg(scene)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    // "... peak host A MiB (budget B MiB), ..."
    let line = stdout
        .lines()
        .find(|l| l.starts_with("paged: "))
        .unwrap_or_else(|| panic!("no summary line in: {stdout}"));
    println!("{}: {line}", scene.display());
    let host = line
        .split("peak host ")
        .nth(1)
        .unwrap_or_else(|| panic!("no peak host: {line}"));
    let words: Vec<&str> = host.split_whitespace().collect();
    assert_eq!(
        words.get(2..5),
        Some(&["(budget", &format!("{HOST_MIB:.1}"), "MiB),"][..]),
        "{line}"
    );
    let peak = words[0]
        .parse()
        .unwrap_or_else(|_| panic!("no number after `peak host`: {line}"));
    (peak, line.to_string())
}

/// The bricks a summary line says were loaded and not empty (those that took a slot).
fn bricks_placed(line: &str) -> u32 {
    // "..., N bricks loaded (M empty), ..."
    let number = |before: &str, after: &str| -> u32 {
        let head = line.split(after).next().unwrap_or_default();
        let word = head.rsplit(before).next().unwrap_or_default().trim();
        word.parse()
            .unwrap_or_else(|_| panic!("no count before `{after}`: {line}"))
    };
    number(", ", " bricks loaded") - number("(", " empty)")
}

/// `vkvol convert` of `scene`'s volume to the OME-Zarr image `out` (the project's writer).
fn convert(scene: &Path, out: &Path) {
    let run = vkvol().arg("convert").arg(scene).arg(out).output().unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
}

#[test]
fn a_zarr_render_holds_its_chunk_cache_inside_the_host_budget() {
    if common::gpu_skipped() {
        return;
    }
    let dir = temp_dir("render");
    let field = |n: u32| format!(r#"{{"synthetic": {{"kind": "marschner_lobb", "n": {n}}}}}"#);
    // 384³ 16-bit: 108 MiB of level 0 decoded (123 MiB in all levels), 6.75 times the budget;
    // 32³ (64 KiB): what the process, the driver and the renderer hold with any volume.
    let big = scene(&dir, "field.json", &field(384));
    let tiny = scene(&dir, "tiny.json", &field(32));
    let (big_zarr, tiny_zarr) = (dir.join("big.ome.zarr"), dir.join("tiny.ome.zarr"));
    convert(&big, &big_zarr);
    convert(&tiny, &tiny_zarr);
    let path = |p: &Path| format!(r#"{{"path": "{}"}}"#, p.display());
    let big_scene = scene(&dir, "big_zarr.json", &path(&big_zarr));
    let tiny_scene = scene(&dir, "tiny_zarr.json", &path(&tiny_zarr));
    let cache = dir.join("cache");
    let png = |name: &str| dir.join(name);
    let base = render(&tiny_scene, &png("tiny.png"), &cache);
    let peak = render(&big_scene, &png("zarr.png"), &cache);
    // On lavapipe the GPU's memory is the host's: the pool (the GPU budget) counts, and so do
    // the driver's copies of what the loads stage. The host budget and three times the GPU
    // budget above what the tiny volume's render holds (measured: 28-30 MiB above it).
    let bound = HOST_MIB + 3.0 * GPU_MIB;
    println!(
        "the 384³ zarr render peaks {:.1} MiB above the 32³ one ({peak} against {base} MiB); \
         bound {bound} MiB",
        peak - base
    );
    assert!(
        peak - base <= bound,
        "the 384³ zarr render peaks {:.1} MiB above the 32³ one ({peak} against {base} MiB): \
         more than the host budget {HOST_MIB} MiB + three times the GPU budget {GPU_MIB} MiB",
        peak - base
    );
    // The same field evaluated directly: the chunk cache changes no pixel.
    render(&big, &png("field.png"), &cache);
    let a = vkvol::frame::Frame::load_png(&png("zarr.png")).unwrap();
    let b = vkvol::frame::Frame::load_png(&png("field.png")).unwrap();
    assert_eq!(a.pixels.len(), 64 * 64);
    assert!(
        a.pixels.iter().any(|p| p[3] > 0.0),
        "the zarr image is empty"
    );
    assert!(
        a.pixels == b.pixels,
        "the zarr render differs from the field's"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_exact_render_loads_within_the_host_budget_under_a_larger_gpu_budget() {
    if common::gpu_skipped() {
        return;
    }
    let dir = temp_dir("batches");
    let field = |n: u32| format!(r#"{{"synthetic": {{"kind": "marschner_lobb", "n": {n}}}}}"#);
    // 384³ 16-bit: 1728 bricks at level 0 (157 MiB in 36³ slots), more than a 128 MiB pool
    // holds: a load of every free slot's brick at once would hold over 100 MiB read and as
    // much staged.
    let big = scene(&dir, "field.json", &field(384));
    let tiny = scene(&dir, "tiny.json", &field(32));
    let cache = dir.join("cache");
    const POOL_MIB: f64 = 128.0;
    let (base, _) = render_under(&tiny, &dir.join("tiny.png"), &cache, POOL_MIB);
    let (peak, line) = render_under(&big, &dir.join("big.png"), &cache, POOL_MIB);
    // On lavapipe the pool is host memory too, and its pages count once a brick is copied
    // into them: the host budget and the slots the bricks took (36³ 16-bit voxels each, twice
    // that in slice pairs, lavapipe's pool) above what the tiny volume's render holds. A load
    // of every brick one pass asks for at once holds about 20 MiB more.
    let Some(r) = common::renderer() else { return };
    let slot_mib =
        r.pool_slot_bytes(vkvol::volume::bricks::Precision::U16) as f64 / (1024.0 * 1024.0);
    drop(r);
    let bound = HOST_MIB + f64::from(bricks_placed(&line)) * slot_mib;
    println!(
        "the 384³ render under --gpu-budget {POOL_MIB} peaks {:.1} MiB above the 32³ one \
         ({peak} against {base} MiB); bound {bound:.1} MiB",
        peak - base
    );
    assert!(
        peak - base <= bound,
        "the 384³ render peaks {:.1} MiB above the 32³ one ({peak} against {base} MiB): more \
         than the host budget {HOST_MIB} MiB + the slots its bricks took",
        peak - base
    );
    let a = vkvol::frame::Frame::load_png(&dir.join("big.png")).unwrap();
    assert!(
        a.pixels.iter().any(|p| p[3] > 0.0),
        "the 384³ image is empty"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
