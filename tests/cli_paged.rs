//! `vkvol render --paged` and the paging flags end to end: the exact image equals the unpaged
//! one, the summary line, the budget errors naming their flag before any output is written.

use std::path::PathBuf;
use std::process::Command;

fn vkvol() -> Command {
    Command::new(env!("CARGO_BIN_EXE_vkvol"))
}

fn tmp(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("cli_paged");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn gpu_skipped() -> bool {
    let skip = std::env::var("VKVOL_SKIP_GPU").is_ok_and(|v| v == "1");
    if skip {
        eprintln!("skipping GPU CLI test: VKVOL_SKIP_GPU=1");
    }
    skip
}

#[test]
fn paged_render_equals_unpaged_and_says_what_it_did() {
    if gpu_skipped() {
        return;
    }
    let (paged, plain) = (tmp("paged.png"), tmp("plain.png"));
    let _ = std::fs::remove_file(&paged);
    let run = vkvol()
        .args([
            "--validate",
            "render",
            "--size",
            "96x96",
            "--paged",
            "--gpu-budget",
            "8",
        ])
        .arg("--out")
        .arg(&paged)
        .env("VKVOL_VOLUME_LAYOUT", "3d")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    for word in [
        "paged: levels",
        "bricks loaded",
        "passes",
        "peak GPU",
        "peak host",
        "to complete",
    ] {
        assert!(stdout.contains(word), "`{word}` missing from: {stdout}");
    }
    let run = vkvol()
        .args(["--validate", "render", "--size", "96x96"])
        .arg("--out")
        .arg(&plain)
        .env("VKVOL_VOLUME_LAYOUT", "3d")
        .output()
        .unwrap();
    assert!(run.status.success());
    let a = vkvol::frame::Frame::load_png(&paged).unwrap();
    let b = vkvol::frame::Frame::load_png(&plain).unwrap();
    assert_eq!(a.pixels.len(), 96 * 96);
    assert!(
        a.pixels.iter().any(|p| p[3] > 0.0),
        "the paged image is empty"
    );
    let differ = a
        .pixels
        .iter()
        .zip(&b.pixels)
        .filter(|(p, q)| p != q)
        .count();
    let max = a
        .pixels
        .iter()
        .zip(&b.pixels)
        .flat_map(|(p, q)| (0..4).map(move |c| (p[c] - q[c]).abs()))
        .fold(0.0f32, f32::max);
    // The atlas's texel coordinate can round across one of lavapipe's 8-bit weight steps where
    // the whole volume's does not: a PNG level on a few pixels (gpu_paged.rs measures it).
    assert!(
        max <= 1.5 / 255.0 && differ * 200 <= a.pixels.len(),
        "paged and unpaged PNGs differ in {differ} pixels, by {max} at most"
    );
}

#[test]
fn budgets_that_cannot_work_are_refused_naming_the_flag() {
    if gpu_skipped() {
        return;
    }
    let out = tmp("refused.png");
    let _ = std::fs::remove_file(&out);
    for (args, flag) in [
        (
            vec!["--paged", "--gpu-budget", "1", "--size", "64x64"],
            "--gpu-budget",
        ),
        (vec!["--paged", "--gpu-budget", "0"], "--gpu-budget"),
        (vec!["--host-budget", "0"], "--host-budget"),
    ] {
        let run = vkvol()
            .arg("render")
            .args(&args)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(!run.status.success(), "{args:?} succeeded");
        assert!(stderr.contains(flag), "{args:?}: {stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "one line: {stderr}");
        assert!(!out.exists(), "{args:?} left an output");
    }
    let run = vkvol()
        .arg("render")
        .env("VKVOL_GPU_BUDGET_MIB", "lots")
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("VKVOL_GPU_BUDGET_MIB"), "{stderr}");
}
