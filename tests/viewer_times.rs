//! The viewer's per-pass GPU times are right on every device (issue 10): the ray march's
//! timestamps, recorded in the same command buffer as the blit and the overlay, must bracket
//! the march. On lavapipe they once read 0.02 ms for a 900 ms march (llvmpipe stamps a query
//! only when it rasterizes the scene the query was binned into; see `src/vk/query.rs`). The
//! check: each frame's march time is a good part of, and never more than, the CPU's
//! submit-to-fence time of the same frame (`VKVOL_VIEW_TIMES=1` prints both).
//!
//! Needs an X display (`xvfb-run -a cargo test --test viewer_times`); `VKVOL_SKIP_VIEWER=1`
//! skips it, as it does `tests/viewer.rs`.

use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

/// The Marschner-Lobb field, large enough that a march takes tens of milliseconds on lavapipe.
const SCENE: &str = r#"{
  "volume": {"synthetic": {"kind": "marschner_lobb", "n": 41}},
  "camera": {"width": 400, "height": 300},
  "render": {"step": 0.005}
}"#;

/// One connection held while the viewer runs, so that the X server does not reset under it
/// (the previous test binary's clients just left; see `tests/viewer.rs`). Retries while a
/// reset is under way.
fn hold_the_display() -> x11rb::rust_connection::RustConnection {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        match x11rb::rust_connection::RustConnection::connect(None) {
            Ok((conn, _)) => return conn,
            Err(e) if Instant::now() > deadline => {
                panic!("cannot connect to the X display ({e}); this test needs one")
            }
            Err(_) => std::thread::sleep(Duration::from_millis(100)),
        }
    }
}

/// `(march_gpu_ms, march_submit_to_fence_ms)` of every line that has both.
fn march_times(log: &str) -> Vec<(f64, f64)> {
    let value = |line: &str, key: &str| -> Option<f64> {
        let rest = line.split(&format!(" {key}=")).nth(1)?;
        rest.split_whitespace().next()?.parse().ok()
    };
    log.lines()
        .filter(|l| l.starts_with("vkvol view: frame "))
        .filter_map(|l| {
            Some((
                value(l, "march_gpu_ms")?,
                value(l, "march_submit_to_fence_ms")?,
            ))
        })
        .collect()
}

#[test]
fn the_ray_march_timestamps_bracket_the_march() {
    if std::env::var("VKVOL_SKIP_VIEWER").is_ok_and(|v| v == "1") {
        eprintln!("skipping viewer test: VKVOL_SKIP_VIEWER=1");
        return;
    }
    assert!(
        std::env::var_os("DISPLAY").is_some_and(|d| !d.is_empty()),
        "this test needs an X display: run `xvfb-run -a cargo test --test viewer_times`, \
         or set VKVOL_SKIP_VIEWER=1 to skip it"
    );
    let _display = hold_the_display();
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("viewer_times");
    std::fs::create_dir_all(&dir).expect("test folder");
    let scene = dir.join("scene.json");
    std::fs::write(&scene, SCENE).expect("scene file");
    // The first march, then three more (MIP, DVR, MIP), each in a frame with the overlay.
    let out = Command::new(env!("CARGO_BIN_EXE_vkvol"))
        .args(["--validate", "view"])
        .arg(&scene)
        .args(["--input", "key m\nkey m\nkey m", "--frames", "3"])
        .env("VKVOL_VIEW_TIMES", "1")
        .output()
        .expect("run vkvol");
    let log = String::from_utf8_lossy(&out.stderr);
    eprintln!("{log}");
    assert!(out.status.success(), "vkvol view failed:\n{log}");
    let times = march_times(&log);
    assert!(!times.is_empty(), "no frame reported a ray march:\n{log}");
    for (gpu, fence) in times {
        assert!(
            gpu > 0.2 * fence,
            "the march's timestamps read {gpu} ms, its frame took {fence} ms from submission \
             to the fence: the stamps do not bracket the march"
        );
        assert!(
            gpu <= 1.05 * fence + 1.0,
            "the march's timestamps read {gpu} ms, more than its frame's {fence} ms from \
             submission to the fence"
        );
    }
}
