//! End-to-end runs of the `vkvol` binary.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn vkvol() -> Command {
    Command::new(env!("CARGO_BIN_EXE_vkvol"))
}

/// Runs `cmd`, fails with its output unless it succeeds, and returns its stdout.
fn stdout_of(cmd: &mut Command) -> String {
    let run = cmd.output().unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(
        run.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    stdout
}

fn tmp(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("cli");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn render_without_arguments_writes_the_default_scene() {
    if common::gpu_skipped() {
        return;
    }
    let out = tmp("default.png");
    let _ = std::fs::remove_file(&out);
    let run = vkvol()
        .args([
            "--validate",
            "render",
            "--width",
            "128",
            "--height",
            "128",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let frame = vkvol::frame::Frame::load_png(&out).unwrap();
    assert_eq!((frame.width, frame.height), (128, 128));
    // Not just the background: the volume covers a good part of the image.
    let bg = frame.at(0, 0);
    let covered = frame
        .pixels
        .iter()
        .filter(|p| (p[0] - bg[0]).abs() > 0.05)
        .count();
    assert!(
        covered > 128 * 128 / 8,
        "only {covered} pixels differ from the background"
    );
}

#[test]
fn repeat_prints_the_timing_line() {
    if common::gpu_skipped() {
        return;
    }
    let run = vkvol()
        .args([
            "--validate",
            "render",
            "--width",
            "64",
            "--height",
            "64",
            "--repeat",
            "3",
            "--out",
        ])
        .arg(tmp("repeat.png"))
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let stdout = String::from_utf8_lossy(&run.stdout);
    let line = stdout
        .lines()
        .find(|l| l.starts_with("gpu_ms_median="))
        .unwrap_or_else(|| panic!("no timing line in: {stdout}"));
    let fields: Vec<&str> = line.split_whitespace().collect();
    let ms: f64 = fields[0]
        .trim_start_matches("gpu_ms_median=")
        .parse()
        .unwrap();
    let samples: u64 = fields[1].trim_start_matches("samples=").parse().unwrap();
    assert!(ms > 0.0 && samples > 0, "{line}");
}

#[test]
fn the_gpu_image_matches_the_reference_image() {
    if common::gpu_skipped() {
        return;
    }
    let (gpu, cpu) = (tmp("gpu.png"), tmp("cpu.png"));
    for (path, extra) in [(&gpu, None), (&cpu, Some("--reference"))] {
        let mut cmd = vkvol();
        cmd.args([
            "--validate",
            "render",
            "--width",
            "96",
            "--height",
            "96",
            "--out",
        ])
        .arg(path);
        if let Some(flag) = extra {
            cmd.arg(flag);
        }
        let run = cmd.output().unwrap();
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
    }
    let a = vkvol::frame::Frame::load_png(&gpu).unwrap();
    let b = vkvol::frame::Frame::load_png(&cpu).unwrap();
    let d = vkvol::frame::compare(&a, &b, 2.5 / 255.0).unwrap();
    // 16-bit volume (filtered in float on lavapipe): PNG bytes agree to a level or two; a
    // handful of pixels where an f32 sample lands on the other side of early termination
    // move further (measured: 2 of 9216 pixels by 7/255).
    assert!(d.outlier_fraction() < 0.002 && d.max_abs <= 0.05, "{d}");
}

#[test]
fn bad_input_gives_one_line_and_no_panic() {
    let scene = tmp("bad.json");
    std::fs::write(
        &scene,
        r#"{"volume": {"synthetic": {"kind": "sphere", "n": 8}}, "render": {"step": -1}}"#,
    )
    .unwrap();
    let missing = tmp("does-not-exist.json");
    let volume_missing = tmp("missing-volume.json");
    std::fs::write(&volume_missing, r#"{"volume": {"path": "nowhere.pvm"}}"#).unwrap();
    for (args, expect) in [
        (vec![scene.to_str().unwrap()], "render.step"),
        (vec![missing.to_str().unwrap()], "does-not-exist.json"),
        (vec![volume_missing.to_str().unwrap()], "nowhere.pvm"),
    ] {
        let run = vkvol().arg("render").args(&args).output().unwrap();
        assert!(!run.status.success());
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(stderr.contains(expect), "expected `{expect}` in: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "one line: {stderr}");
    }
    let run = vkvol().args(["render", "--repeat", "0"]).output().unwrap();
    assert!(!run.status.success());
}

/// `render.integral_error` says what it chose and `--estimate-error` prints the estimate, on
/// the GPU and on the reference; a DVR scene without opacity correction is refused in one line.
#[test]
fn integral_error_prints_its_step_and_the_estimate() {
    let scene = tmp("integral.json");
    let text = |render: &str| {
        format!(
            r#"{{"volume": {{"synthetic": {{"kind": "marschner_lobb", "n": 24}}}},
                "camera": {{"width": 24, "height": 24}}, "render": {{{render}}}}}"#
        )
    };
    std::fs::write(
        &scene,
        text(r#""integral_error": 0.004, "opacity_correction": {"reference_step": 0.01}"#),
    )
    .unwrap();
    let mut sides = vec![vec!["--reference"]];
    if !common::gpu_skipped() {
        sides.push(vec!["--validate"]);
    }
    for side in sides {
        let mut cmd = vkvol();
        if side[0] == "--validate" {
            cmd.arg("--validate");
        }
        cmd.arg("render").arg(&scene).arg("--estimate-error");
        if side[0] == "--reference" {
            cmd.arg("--reference");
        }
        let run = cmd.arg("--out").arg(tmp("integral.png")).output().unwrap();
        let stdout = String::from_utf8_lossy(&run.stdout);
        assert!(
            run.status.success(),
            "{side:?}: {}",
            String::from_utf8_lossy(&run.stderr)
        );
        assert!(
            stdout.contains("integral_error 1.02/255: ") && stdout.contains(" probes"),
            "{side:?}: {stdout}"
        );
        assert!(
            stdout.contains("estimated error against the integral: RMSE ")
                && stdout.contains("Richardson"),
            "{side:?}: {stdout}"
        );
    }
    std::fs::write(&scene, text(r#""integral_error": 0.004"#)).unwrap();
    let run = vkvol()
        .args(["render", "--reference", "--out"])
        .arg(tmp("integral_bad.png"))
        .arg(&scene)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success());
    assert!(
        stderr.contains("render.integral_error") && stderr.contains("opacity_correction"),
        "{stderr}"
    );
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
}

/// A scene asking for what the paged passes do not have (adaptive steps, precomputed
/// gradients) is drawn the nearest way they do, and the summary says so: the same image as the
/// scene with the lattice and gradients on the fly.
#[test]
fn a_paged_render_says_what_it_drew_in_place_of_what_paging_lacks() {
    if common::gpu_skipped() {
        return;
    }
    let text = |render: &str| {
        format!(
            r#"{{"volume": {{"synthetic": {{"kind": "marschner_lobb", "n": 40}}}},
                "camera": {{"width": 48, "height": 48}},
                "render": {{"threshold": 0.2, "opacity_correction": {{"reference_step": 0.01}},
                            {render}}}}}"#
        )
    };
    let asked = tmp("drawn_as.json");
    std::fs::write(
        &asked,
        text(r#""adaptive_error": 0.004, "shading": {"gradients": "precomputed"}"#),
    )
    .unwrap();
    let plain = tmp("drawn_plain.json");
    std::fs::write(&plain, text(r#""shading": {"gradients": "on_the_fly"}"#)).unwrap();
    let mut images = Vec::new();
    for (scene, png) in [(&asked, "drawn_as.png"), (&plain, "drawn_plain.png")] {
        let stdout = stdout_of(
            vkvol()
                .args(["--validate", "render", "--paged"])
                .arg(scene)
                .arg("--out")
                .arg(tmp(png)),
        );
        let said = stdout.contains(
            "paged: drawn with the lattice (no adaptive steps), gradients on the fly (no \
             precomputed gradients)",
        );
        assert_eq!(said, scene == &asked, "{stdout}");
        images.push(std::fs::read(tmp(png)).unwrap());
    }
    assert!(
        images[0] == images[1],
        "the drawn image is not the plain scene's"
    );
    let drawn = vkvol::frame::Frame::load_png(&tmp("drawn_as.png")).unwrap();
    assert!(
        drawn.pixels.iter().any(|p| p[3] > 0.0),
        "the paged image is empty"
    );
}

/// `vkvol render --paged` and the paging flags end to end: the exact image equals the unpaged
/// one, the summary line, the budget errors naming their flag before any output is written.
#[test]
fn paged_render_equals_unpaged_and_says_what_it_did() {
    if common::gpu_skipped() {
        return;
    }
    let (paged, plain) = (tmp("paged.png"), tmp("plain.png"));
    let _ = std::fs::remove_file(&paged);
    let stdout = stdout_of(
        vkvol()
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
            .env("VKVOL_VOLUME_LAYOUT", "3d"),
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
    assert_eq!(a.pixels.len(), 96 * 96);
    assert_paged_equals_unpaged(&paged, &plain);
}

/// Fails unless the PNGs `paged` and `plain` are the same image within what the atlas's
/// rounding allows, and `paged` shows something.
fn assert_paged_equals_unpaged(paged: &Path, plain: &Path) {
    let a = vkvol::frame::Frame::load_png(paged).unwrap();
    let b = vkvol::frame::Frame::load_png(plain).unwrap();
    assert_eq!(a.pixels.len(), b.pixels.len(), "{}", paged.display());
    assert!(
        a.pixels.iter().any(|p| p[3] > 0.0),
        "the paged image {} is empty",
        paged.display()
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
        "{}: paged and unpaged PNGs differ in {differ} pixels, by {max} at most",
        paged.display()
    );
}

/// The RMSE (in 1/255) an `--estimate-error` line gives.
fn estimated_rmse(stdout: &str) -> f64 {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("estimated error against the integral: RMSE "))
        .unwrap_or_else(|| panic!("no estimate in: {stdout}"));
    line["estimated error against the integral: RMSE ".len()..]
        .split('/')
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no RMSE in: {line}"))
}

/// What `vkvol render` does for a volume held whole it does for a paged one: `--estimate-error`
/// (on paged probes), `--repeat` (timed paged frames), `--accumulate` (jittered frames' mean)
/// and animations (frames through one pool smaller than the volume's bricks, so bricks are
/// evicted and loaded again between frames), each giving what the unpaged render gives.
#[test]
fn a_paged_render_estimates_times_refines_and_animates_as_an_unpaged_one() {
    if common::gpu_skipped() {
        return;
    }
    // 80³: 27 bricks at level 0 and 36 in all. In a 3D texture (on any device, as the unpaged
    // render), 3 MiB holds fewer slots than that.
    let scene = tmp("paged_more.json");
    std::fs::write(
        &scene,
        r#"{"volume": {"synthetic": {"kind": "marschner_lobb", "n": 80}},
            "camera": {"width": 96, "height": 72}, "render": {"step": 0.01}}"#,
    )
    .unwrap();
    let paged_flags = ["--paged", "--gpu-budget", "3"];
    let render = |extra: &[&str], out: &str| {
        stdout_of(
            vkvol()
                .args(["--validate", "render"])
                .arg(&scene)
                .args(extra)
                .arg("--out")
                .arg(tmp(out))
                .env("VKVOL_VOLUME_LAYOUT", "3d"),
        )
    };
    let timed = ["--estimate-error", "--repeat", "2"];
    let paged = render(&[&paged_flags[..], &timed].concat(), "more_paged.png");
    let plain = render(&timed, "more_plain.png");
    assert_paged_equals_unpaged(&tmp("more_paged.png"), &tmp("more_plain.png"));
    assert!(paged.contains("(paged probes)"), "{paged}");
    let (e_paged, e_plain) = (estimated_rmse(&paged), estimated_rmse(&plain));
    assert!(
        e_plain > 0.0 && (e_paged - e_plain).abs() <= 0.05 * e_plain,
        "estimates: paged {e_paged}, unpaged {e_plain}/255"
    );
    let timing = paged
        .lines()
        .find(|l| l.starts_with("gpu_ms_median="))
        .unwrap_or_else(|| panic!("no timing in: {paged}"));
    assert!(
        timing.contains(" samples=") && timing.contains(" passes="),
        "{timing}"
    );

    // Progressive refinement's mean: each frame's jitter at its own offset, as unpaged.
    let mean = ["--accumulate", "4"];
    let paged = render(&[&paged_flags[..], &mean].concat(), "mean_paged.png");
    render(&mean, "mean_plain.png");
    assert!(paged.contains("the mean of 4 frames"), "{paged}");
    assert_paged_equals_unpaged(&tmp("mean_paged.png"), &tmp("mean_plain.png"));

    let spin = ["--turntable", "3"];
    let paged = render(&[&paged_flags[..], &spin].concat(), "spin_paged_%d.png");
    render(&spin, "spin_plain_%d.png");
    assert!(paged.contains("passes a frame"), "{paged}");
    for i in 0..3 {
        assert_paged_equals_unpaged(
            &tmp(&format!("spin_paged_{i}.png")),
            &tmp(&format!("spin_plain_{i}.png")),
        );
    }
    let figure = |before: &str| -> u64 {
        paged
            .split(before)
            .next()
            .and_then(|s| s.rsplit(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no figure before {before:?} in: {paged}"))
    };
    let (loaded, slots) = (figure(" bricks loaded"), figure(" slots in"));
    assert!(
        loaded > slots,
        "the frames loaded {loaded} bricks into {slots} slots: no eviction between them"
    );
}

#[test]
fn budgets_that_cannot_work_are_refused_naming_the_flag() {
    if common::gpu_skipped() {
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
