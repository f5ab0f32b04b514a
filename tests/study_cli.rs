//! `vkvol study` end to end on a tiny scene: CSV parses back, charts decode, images exist.

use std::path::PathBuf;
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("study_cli");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn study_runs_end_to_end_and_writes_valid_files() {
    if std::env::var("VKVOL_SKIP_GPU").is_ok_and(|v| v == "1") {
        eprintln!("skipping GPU CLI test: VKVOL_SKIP_GPU=1");
        return;
    }
    let scene = tmp("tiny.json");
    std::fs::write(
        &scene,
        r#"{"volume": {"synthetic": {"kind": "marschner_lobb", "n": 24}},
            "camera": {"eye": [1.6, 1.9, 2.6], "width": 24, "height": 24},
            "render": {"opacity_correction": {"reference_step": 0.02}}}"#,
    )
    .unwrap();
    let out = tmp("out");
    let _ = std::fs::remove_dir_all(&out);
    let run = Command::new(env!("CARGO_BIN_EXE_vkvol"))
        .arg("--validate")
        .arg("study")
        .arg(&scene)
        .args([
            "--steps",
            "0.02:0.05:3",
            "--methods",
            "plain,preintegrated",
            "--repeats",
            "2",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "vkvol study failed: {}",
        String::from_utf8_lossy(&run.stderr)
    );

    // study.csv: the header and one row per method and step, every number parses.
    let csv = std::fs::read_to_string(out.join("study.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        header,
        [
            "method",
            "step",
            "gpu_ms_median",
            "gpu_ms_p10",
            "gpu_ms_p90",
            "samples",
            "samples_per_s",
            "rmse",
            "psnr",
            "ssim",
            "max_err",
            "nan_count"
        ]
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 6, "{csv}");
    for row in &rows {
        assert_eq!(row.len(), header.len(), "{row:?}");
        assert!(["plain", "preintegrated"].contains(&row[0]));
        let nums: Vec<f64> = row[1..].iter().map(|v| v.parse().unwrap()).collect();
        let (p10, median, p90) = (nums[2], nums[1], nums[3]);
        assert!(p10 > 0.0 && p10 <= median && median <= p90, "{row:?}");
        assert!(nums[4] > 0.0, "no samples: {row:?}");
        assert_eq!(nums[10], 0.0, "NaNs: {row:?}");
        assert!(nums[6].is_finite() && nums[6] >= 0.0, "rmse {row:?}");
    }

    // Charts: PNGs decode, SVGs are SVG.
    for stem in ["psnr_vs_step", "rmse_vs_step", "rmse_vs_time"] {
        let png = image::open(out.join(format!("{stem}.png"))).unwrap();
        assert!(png.width() >= 300 && png.height() >= 200);
        let svg = std::fs::read_to_string(out.join(format!("{stem}.svg"))).unwrap();
        let head = svg.trim_start();
        assert!(
            head.starts_with("<svg") || head.starts_with("<?xml"),
            "{stem}.svg"
        );
    }
    // The run images and the ground truth.
    let images: Vec<_> = std::fs::read_dir(out.join("images"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        images.contains(&"ground_truth.png".to_string()),
        "{images:?}"
    );
    assert_eq!(images.len(), 7, "{images:?}");
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(
        summary.contains("converges to a different image"),
        "{summary}"
    );
    assert!(summary.contains("| preintegrated |"), "{summary}");
    // The orders section and the ground truth's own error estimate.
    assert!(summary.contains("## Convergence order"), "{summary}");
    assert!(summary.contains("Its estimated error"), "{summary}");
}

#[test]
fn study_rejects_bad_arguments_with_a_message() {
    let scene = tmp("bad.json");
    std::fs::write(
        &scene,
        r#"{"volume": {"synthetic": {"kind": "sphere", "n": 8}}}"#,
    )
    .unwrap();
    for (args, expect) in [
        (vec!["--steps", "0.1:0.01:3"], "MIN <= MAX"),
        (vec!["--steps", "0.01:0.1"], "MIN:MAX:COUNT"),
        (vec!["--methods", "plain,fancy"], "unknown method `fancy`"),
        (vec!["--methods", "iso-r4"], "iso-r4"),
    ] {
        let run = Command::new(env!("CARGO_BIN_EXE_vkvol"))
            .arg("study")
            .arg(&scene)
            .args(&args)
            .arg("--out")
            .arg(tmp("bad_out"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&run.stderr);
        assert!(!run.status.success(), "{args:?} succeeded");
        assert!(err.contains(expect), "{args:?}: {err}");
    }
}

#[test]
fn second_order_preintegration_renders_on_the_reference_only() {
    let scene = tmp("preint2.json");
    std::fs::write(
        &scene,
        r#"{"volume": {"synthetic": {"kind": "sphere", "n": 12}},
            "camera": {"width": 8, "height": 8},
            "render": {"step": 0.05, "opacity_correction": {"reference_step": 0.02}}}"#,
    )
    .unwrap();
    let out = tmp("preint2.png");
    let render = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_vkvol"))
            .arg("render")
            .arg(&scene)
            .args(["--method", "preintegrated2", "--out"])
            .arg(&out)
            .args(extra)
            .output()
            .unwrap()
    };
    // No GPU pass: asking for one is an error that says what to do (no device needed).
    let run = render(&[]);
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        !run.status.success() && err.contains("--reference"),
        "{err}"
    );
    let _ = std::fs::remove_file(&out);
    let run = render(&["--reference"]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let png = image::open(&out).unwrap();
    assert_eq!((png.width(), png.height()), (8, 8));
}
