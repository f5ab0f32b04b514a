//! The viewer's soak test: one long scripted session in a real window (X11; headless under
//! `xvfb-run -a cargo test --release --test soak`) with the validation layer on, that laps
//! through resizes (to a narrow window where the panel floats, to 1x1, to 0x0 and back), mode
//! switches (MIP, isosurface), volume switches (`open` of two scenes with different synthetic
//! volumes), transfer-function edits, drags and wheel zooms. The script's `stats` command writes
//! a JSON line at the start, at the end of every lap and (by itself) after the device is gone.
//!
//! What it asserts, and why it can:
//! - no validation message (`--validate` fails the run on any, and every line counts 0);
//! - live Vulkan objects ([`vkvol::vk::census`]) and the allocator's device memory are *the
//!   same* at the end of every lap: every lap ends in the same state (the same scene reopened
//!   at the same size), so anything created in a lap and not destroyed shows as a difference of
//!   at least one (the first lap creates what later laps reuse: the MIP and isosurface
//!   pipelines, egui's textures);
//! - RSS after warm-up (the end of the second lap) grows by at most [`RSS_TOLERANCE`] (see
//!   there for why that much);
//! - at exit every counter is zero: nothing `vk/` created outlives the device root, and the
//!   root itself is gone (an `Arc<Device>` leaked anywhere would keep `devices` at 1).
//!
//! `VKVOL_SOAK_FRAMES` sets the session's length in frames (default [`DEFAULT_FRAMES`], a few
//! seconds on lavapipe); the long version is `VKVOL_SOAK_FRAMES=5000`. `--nocapture` prints the
//! figures. Like `tests/viewer.rs`, it needs an X display and skips with `VKVOL_SKIP_VIEWER=1`;
//! it holds one X connection for its run so the server cannot reset under it (docs/testing.md).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use vkvol::viewer::script::Stats;

/// Frames of the CI version: 9 laps (two of warm-up for RSS, seven compared), about 10 s on
/// lavapipe.
const DEFAULT_FRAMES: u64 = 1200;

/// Frames each `frames` step of a lap waits (a lap has 14 of them plus one per input step).
const FRAMES_PER_STEP: u32 = 10;

/// How much RSS may grow after warm-up: 8 MiB. Measured on lavapipe (Mesa's CPU driver, whose
/// command buffers, pipelines and images live in this process's heap): the first lap adds 10 to
/// 15 MiB (pipelines, egui's fonts), the second 0.5 to 1 MiB; after that RSS rises in steps of
/// 0.4 to 0.8 MiB with flat laps between them, by 0.5 to 2.8 MiB in four CI-length runs (seven
/// compared laps) and by 1.1 and 2.1 MiB over 4,800 frames in two long runs (docs/testing.md).
/// 8 MiB is about three times the largest rise seen, so the heap's growth steps do not flake
/// the test. Planted leaks: 16 KiB of heap a frame fails the CI version (+13.5 MiB), 8 KiB a
/// frame does not (+4.3 MiB). GPU objects do not rely on this bound: the census catches one.
const RSS_TOLERANCE: u64 = 8 << 20;

/// The other volume: an anisotropic sphere of another size (a new 3D texture, brick grid and
/// histogram), with the default two-point ramp.
const SCENE_B: &str = r#"{
  "volume": {"synthetic": {"kind": "sphere", "n": [48, 40, 32], "spacing": [1, 1, 1.5]}},
  "camera": {"width": 160, "height": 120},
  "render": {"step": 0.02}
}"#;

/// Bytes of alignment padding one sub-allocation may gain or lose by landing elsewhere in its
/// block (images align to at most 256 bytes on the devices we know).
const ALIGNMENT_SLACK: u64 = 256;

/// One lap: every kind of change, ending where it started (scene A reopened, 560x200).
fn lap(k: u32, dir: &Path, stats: &Path) -> String {
    let (a, b) = (dir.join("a.json"), dir.join("b.json"));
    let (a, b, s) = (path(&a), path(&b), path(stats));
    let f = FRAMES_PER_STEP;
    // Alternate the edit so consecutive laps upload different transfer functions.
    let alpha = if k.is_multiple_of(2) { 0.2 } else { 0.35 };
    format!(
        "resize 520 180\nframes {f}\n\
         drag 400 90 430 100\nwheel 1\nframes {f}\n\
         key m\nframes {f}\nkey m\nkey i\nframes {f}\nkey i\n\
         tf 2 0.42 {alpha}\nframes {f}\n\
         minimize\nframes {f}\nrestore\nframes {f}\n\
         open {b}\nframes {f}\ntf 1 0.5 {alpha}\nframes {f}\n\
         resize 200 150\nframes {f}\nresize 1 1\nframes {f}\n\
         open {a}\nresize 560 200\nframes {f}\nwheel -1\nstill\n\
         stats {s} lap-{k}\n"
    )
}

/// Frames in one lap: its 13 `frames` steps of [`FRAMES_PER_STEP`] and the `still` one, and
/// the frame each input step waits for (two for the drag: one dragging, one after release).
fn frames_per_lap() -> u64 {
    13 * u64::from(FRAMES_PER_STEP) + 1 + 15
}

fn frames_wanted() -> u64 {
    match std::env::var("VKVOL_SOAK_FRAMES") {
        Ok(v) => v
            .parse()
            .unwrap_or_else(|_| panic!("VKVOL_SOAK_FRAMES={v:?} is not a frame count")),
        Err(_) => DEFAULT_FRAMES,
    }
}

fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8 test path")
}

/// True when the test should run; panics with how to run it when there is no display.
fn have_display() -> bool {
    if std::env::var("VKVOL_SKIP_VIEWER").is_ok_and(|v| v == "1") {
        eprintln!("skipping the soak test: VKVOL_SKIP_VIEWER=1");
        return false;
    }
    let display = std::env::var_os("DISPLAY").is_some_and(|d| !d.is_empty());
    assert!(
        display,
        "the soak test needs an X display: run `xvfb-run -a cargo test --test soak`, \
         or set VKVOL_SKIP_VIEWER=1 to skip it"
    );
    true
}

fn mib(bytes: u64) -> f64 {
    bytes as f64 / f64::from(1 << 20)
}

#[test]
fn a_long_session_stays_flat_and_frees_everything() {
    if !have_display() {
        return;
    }
    // Keeps the X server from resetting while the viewer connects (see tests/viewer.rs).
    let _keeper = x11rb::rust_connection::RustConnection::connect(None)
        .unwrap_or_else(|e| panic!("cannot connect to the X display: {e}"));
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("soak");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("test folder");
    std::fs::write(dir.join("a.json"), common::VIEWER_SCENE).expect("scene a");
    std::fs::write(dir.join("b.json"), SCENE_B).expect("scene b");
    let stats = dir.join("stats.jsonl");

    // Two warm-up laps, then at least three to compare.
    let laps = frames_wanted().div_ceil(frames_per_lap()).max(5) as u32;
    let mut script = format!("stats {} start\n", path(&stats));
    for k in 0..laps {
        script.push_str(&lap(k, &dir, &stats));
    }
    let script_file = dir.join("soak.txt");
    std::fs::write(&script_file, &script).expect("script");

    let started = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_vkvol"))
        .args(["--validate", "view", path(&dir.join("a.json"))])
        .args(["--frames", "1", "--script", path(&script_file)])
        // A moving view renders at the scale its measured cost fits (src/viewer/scale.rs),
        // which would vary from lap to lap; a target no frame fits makes it the coarsest, 1/8,
        // every time: each lap then resizes the image between full and 1/8 scale. Every lap
        // ends on a still frame (`still`), at full scale: a zoom's frames are moving only for
        // the wheel's settle time, wall-clock, so a lap that ended a frame after its last
        // wheel step ended at 1/8 or at full scale as the machine's load had it (CI under load
        // saw its first lap end at 6365968 requested bytes, the others at 5567152).
        .env("VKVOL_VIEW_FRAME_MS", "0.001")
        .output()
        .expect("run vkvol");
    let wall = started.elapsed();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "the soak session failed:\n{stderr}");
    assert!(!stderr.contains("validation"), "{stderr}");

    let text = std::fs::read_to_string(&stats).expect("stats file");
    let lines: Vec<Stats> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l}: {e}")))
        .collect();
    let labels: Vec<&str> = lines.iter().map(|s| s.label.as_str()).collect();
    assert_eq!(
        lines.len(),
        laps as usize + 2,
        "start, one per lap, exit: {labels:?}"
    );
    let (start, exit) = (&lines[0], &lines[lines.len() - 1]);
    let lap_ends = &lines[1..lines.len() - 1];
    let (first, warm, compared) = (&lap_ends[0], &lap_ends[1], &lap_ends[2..]);
    let end = &lap_ends[lap_ends.len() - 1];
    assert_eq!(
        (start.label.as_str(), exit.label.as_str()),
        ("start", "exit")
    );

    for s in &lines {
        assert_eq!(s.validation_messages, 0, "{}: validation messages", s.label);
    }
    for s in lap_ends {
        assert_eq!(
            s.census, first.census,
            "{}: live Vulkan objects differ from the end of the first lap",
            s.label
        );
        // The allocator's byte total counts each sub-allocation's alignment padding, which
        // depends on where in the block it landed; the census above holds the requested bytes
        // exactly, so the total may only move by padding.
        let (m, f) = (
            s.device_memory.expect("stats has device memory"),
            first.device_memory.expect("stats has device memory"),
        );
        assert_eq!(
            (m.blocks, m.block_bytes, m.allocations),
            (f.blocks, f.block_bytes, f.allocations),
            "{}: device memory differs from the end of the first lap",
            s.label
        );
        assert!(
            m.allocated_bytes.abs_diff(f.allocated_bytes) <= ALIGNMENT_SLACK * m.allocations,
            "{}: allocated device bytes moved by more than alignment padding: {} against {}",
            s.label,
            m.allocated_bytes,
            f.allocated_bytes
        );
    }
    let rss_peak = compared.iter().map(|s| s.rss_bytes).max().unwrap_or(0);
    assert!(
        rss_peak <= warm.rss_bytes + RSS_TOLERANCE,
        "RSS grew after warm-up: {:.1} MiB at the end of the second lap, up to {:.1} MiB later \
         (tolerance {:.0} MiB)",
        mib(warm.rss_bytes),
        mib(rss_peak),
        mib(RSS_TOLERANCE)
    );
    assert!(
        exit.census.is_zero(),
        "Vulkan objects or memory left after the device root dropped: {:?}",
        exit.census
    );
    assert!(exit.device_memory.is_none());

    let frames = exit.presented + exit.skipped;
    let memory = first.device_memory.unwrap_or_default();
    eprintln!(
        "soak: {laps} laps, {frames} frames ({} presented, {} while minimized) in {:.1} s",
        exit.presented,
        exit.skipped,
        wall.as_secs_f64()
    );
    eprintln!(
        "soak: RSS start {:.1} MiB, after warm-up {:.1} MiB, end {:.1} MiB, peak after warm-up \
         {:.1} MiB",
        mib(start.rss_bytes),
        mib(warm.rss_bytes),
        mib(end.rss_bytes),
        mib(rss_peak)
    );
    eprintln!(
        "soak: device memory {} blocks ({:.1} MiB), {} allocations ({:.2} MiB) at every lap end",
        memory.blocks,
        mib(memory.block_bytes),
        memory.allocations,
        mib(memory.allocated_bytes)
    );
    eprintln!(
        "soak: live objects at every lap end: {} ({:?})",
        end.census.objects(),
        end.census
            .counts()
            .iter()
            .filter(|(_, n)| *n != 0)
            .collect::<Vec<_>>()
    );
    eprintln!(
        "soak: at exit: {} objects, {} bytes",
        exit.census.objects(),
        exit.census.allocated_bytes
    );
}
