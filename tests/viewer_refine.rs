//! Progressive refinement in the viewer (`vkvol view --refine`), in a real window under Xvfb
//! with the validation layer on and required silent: the mean after N frames against
//! `vkvol render --accumulate N` of the same view, settling, restarting after a camera move.
//!
//! Run as `xvfb-run -a cargo test --release --test viewer_refine`; without a display the tests
//! fail saying so, unless `VKVOL_SKIP_VIEWER=1` says to skip them. Like `tests/viewer.rs`, one X
//! connection is held for the whole run so the server never resets under the tests.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::viewer::{have_display, load, path, vkvol_ok};
use vkvol::frame::{Frame, compare};

/// The tolerance of the viewer's mean against `--accumulate`: both are the same frames' mean,
/// the viewer's summed in f32 on the GPU and stored as RGBA8, the CLI's in f64 and rounded to
/// the PNG's 8 bits, so a pixel may round to the neighbouring level (1/255), and only a few do.
const MEAN_MAX: f64 = 1.0 / 255.0 + 1e-6;
const MEAN_RMSE: f64 = 0.1 / 255.0;

/// A fresh folder for one test's files, with the scene written in it.
fn workdir(name: &str) -> (PathBuf, PathBuf) {
    common::viewer::workdir("viewer_refine", name)
}

/// Runs the viewer on `scene` with refinement on and the scripted `inputs`.
fn view(scene: &Path, inputs: &[&str]) {
    view_with(scene, &[], inputs);
}

/// [`view`] with the flags `extra`.
fn view_with(scene: &Path, extra: &[&str], inputs: &[&str]) {
    let mut args = vec![
        "--validate",
        "view",
        path(scene),
        "--no-overlay",
        "--refine",
    ];
    args.extend(extra);
    args.extend(["--frames", "1"]);
    for i in inputs {
        args.extend(["--input", i]);
    }
    vkvol_ok(&args);
}

/// The settled view's error estimate of `scene` (the viewer with the flags `extra`, its mean
/// capped at `cap` frames), as the script's `estimate` writes it: RMSE and p99 in 1/255.
fn view_estimate(scene: &Path, extra: &[&str], cap: u32) -> (f64, f64) {
    let file = scene.with_extension("estimate.jsonl");
    let (cap, estimate) = (
        format!("refine-cap {cap}"),
        format!("estimate {}", path(&file)),
    );
    view_with(scene, extra, &[&cap, "settle", &estimate]);
    let line: serde_json::Value = serde_json::from_str(
        std::fs::read_to_string(&file)
            .expect("estimate file")
            .trim(),
    )
    .expect("a JSON line");
    let figure = |key: &str| {
        line[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{key}: {line}"))
    };
    (figure("rmse_levels"), figure("p99_levels"))
}

/// What `vkvol render --estimate-error` prints for `scene` with the flags `extra`.
fn render_estimate(scene: &Path, extra: &[&str]) -> String {
    let png = scene.with_extension("render.png");
    let mut args = vec!["--validate", "render", path(scene), "--estimate-error"];
    args.extend(extra);
    args.extend(["-o", path(&png)]);
    String::from_utf8_lossy(&vkvol_ok(&args).stdout).into_owned()
}

/// The `refine-status` lines written to `file`.
fn statuses(file: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(file)
        .expect("status file")
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect()
}

fn accumulate(scene: &Path, n: u32, out: &Path) -> Frame {
    let n = n.to_string();
    vkvol_ok(&[
        "--validate",
        "render",
        path(scene),
        "--accumulate",
        &n,
        "-o",
        path(out),
    ]);
    load(out)
}

#[test]
fn the_mean_of_n_frames_is_the_headless_accumulate_n_image() {
    if !have_display() {
        return;
    }
    let (dir, scene) = workdir("mean");
    let (shot, status) = (dir.join("view.png"), dir.join("status.jsonl"));
    view(
        &scene,
        &[
            "refine-cap 8",
            "settle",
            &format!("refine-status {}", path(&status)),
            &format!("screenshot {}", path(&shot)),
        ],
    );
    let s = &statuses(&status)[0];
    assert_eq!(s["frames"], 8, "eight frames in the mean: {s}");
    assert_eq!(s["settled"], "Cap", "{s}");
    let mean = load(&shot);
    let eight = accumulate(&scene, 8, &dir.join("acc8.png"));
    let d = compare(&mean, &eight, 1.0 / 255.0).expect("same size");
    eprintln!("viewer mean of 8 against --accumulate 8: {d}");
    assert!(
        d.max_abs <= MEAN_MAX && d.rmse <= MEAN_RMSE,
        "the viewer's mean of 8 frames differs from `vkvol render --accumulate 8`: {d}"
    );
    // The test can tell: one frame (or eight with the same offset) is far from the mean of 8.
    let one = accumulate(&scene, 1, &dir.join("acc1.png"));
    let d1 = compare(&one, &eight, 1.0 / 255.0).expect("same size");
    assert!(
        d1.max_abs > 4.0 / 255.0,
        "one frame is too close to the mean of 8 for this test to tell them apart: {d1}"
    );
}

/// A paged view refines too, once its streamed frame is complete: the mean of its N jittered
/// streamed frames is `vkvol render --paged --accumulate N`.
#[test]
fn a_complete_paged_view_refines_to_the_paged_accumulate_image() {
    if !have_display() {
        return;
    }
    let (dir, scene) = workdir("paged");
    let (shot, status, cache) = (
        dir.join("view.png"),
        dir.join("status.jsonl"),
        dir.join("cache"),
    );
    let paged = ["--paged", "--cache-dir", path(&cache)];
    let mut args = vec![
        "--validate",
        "view",
        path(&scene),
        "--no-overlay",
        "--refine",
    ];
    args.extend(paged);
    args.extend(["--frames", "1"]);
    let status_line = format!("refine-status {}", path(&status));
    let shot_line = format!("screenshot {}", path(&shot));
    for input in ["refine-cap 8", "settle", &status_line, &shot_line] {
        args.extend(["--input", input]);
    }
    vkvol_ok(&args);
    let s = &statuses(&status)[0];
    assert_eq!(
        (s["frames"].as_u64(), s["settled"].as_str()),
        (Some(8), Some("Cap")),
        "{s}"
    );
    let mean = load(&shot);
    let accumulated = |n: &str, png: &str| {
        let out = dir.join(png);
        let mut args = vec!["--validate", "render", path(&scene), "--accumulate", n];
        args.extend(paged);
        args.extend(["-o", path(&out)]);
        vkvol_ok(&args);
        load(&out)
    };
    let eight = accumulated("8", "acc8.png");
    let d = compare(&mean, &eight, 1.0 / 255.0).expect("same size");
    eprintln!("paged viewer mean of 8 against --paged --accumulate 8: {d}");
    assert!(
        d.max_abs <= MEAN_MAX && d.rmse <= MEAN_RMSE,
        "the paged view's mean of 8 frames differs from `vkvol render --paged --accumulate 8`: {d}"
    );
    let one = accumulated("1", "acc1.png");
    let d1 = compare(&one, &eight, 1.0 / 255.0).expect("same size");
    assert!(
        d1.max_abs > 4.0 / 255.0,
        "one frame is too close to the mean of 8 for this test to tell them apart: {d1}"
    );
}

#[test]
fn refinement_settles_and_then_draws_nothing() {
    if !have_display() {
        return;
    }
    let (dir, scene) = workdir("settle");
    let status = dir.join("status.jsonl");
    let line = format!("refine-status {}", path(&status));
    view(&scene, &["settle", &line, "frames 5", &line]);
    let s = statuses(&status);
    eprintln!("{s:?}");
    let (settled, later) = (&s[0], &s[1]);
    assert_eq!(settled["settled"], "Converged", "{settled}");
    let frames = settled["frames"].as_u64().expect("frames");
    assert!(frames > 2 && frames < 1024, "{settled}");
    assert!(
        settled["change"].as_f64().expect("a change") <= 0.5 / 255.0,
        "{settled}"
    );
    assert!(
        later["presented"].as_u64() >= Some(settled["presented"].as_u64().unwrap_or(0) + 5),
        "five more frames were presented: {later}"
    );
    assert_eq!(
        (later["frames"].clone(), later["submitted"].clone()),
        (settled["frames"].clone(), settled["submitted"].clone()),
        "frames presented after settling marched nothing more"
    );
}

#[test]
fn a_moved_camera_or_an_edited_tf_restarts_refinement() {
    if !have_display() {
        return;
    }
    let (dir, scene) = workdir("moved");
    let (shot, status, saved) = (
        dir.join("moved.png"),
        dir.join("status.jsonl"),
        dir.join("moved.json"),
    );
    let line = format!("refine-status {}", path(&status));
    view(
        &scene,
        &[
            "refine-cap 6",
            "settle",
            &line,
            "drag 80 60 110 70",
            &line,
            "settle",
            &line,
            // A transfer-function edit (no interaction) restarts it too.
            "tf 2 0.42 0.15",
            &line,
            "settle",
            &line,
            &format!("save {}", path(&saved)),
            &format!("screenshot {}", path(&shot)),
        ],
    );
    let s = statuses(&status);
    eprintln!("{s:?}");
    assert_eq!(
        (s[0]["frames"].as_u64(), s[0]["settled"].as_str()),
        (Some(6), Some("Cap"))
    );
    assert!(
        s[1]["submitted"].as_u64() < Some(3) && s[1]["settled"].is_null(),
        "after the drag it starts again: {}",
        s[1]
    );
    assert_eq!(
        (s[2]["frames"].as_u64(), s[2]["settled"].as_str()),
        (Some(6), Some("Cap"))
    );
    assert!(
        s[3]["submitted"].as_u64() < Some(3) && s[3]["settled"].is_null(),
        "after the TF edit it starts again: {}",
        s[3]
    );
    assert_eq!(
        (s[4]["frames"].as_u64(), s[4]["settled"].as_str()),
        (Some(6), Some("Cap"))
    );
    let moved = accumulate(&saved, 6, &dir.join("acc6.png"));
    let before = accumulate(&scene, 6, &dir.join("before6.png"));
    let d = compare(&load(&shot), &moved, 1.0 / 255.0).expect("same size");
    eprintln!("moved and edited view's mean of 6 against --accumulate 6 of the saved scene: {d}");
    assert!(d.max_abs <= MEAN_MAX && d.rmse <= MEAN_RMSE, "{d}");
    let db = compare(&before, &moved, 1.0 / 255.0).expect("same size");
    assert!(
        db.max_abs > 0.1,
        "the drag and the edit changed the image: {db}"
    );
}

/// `RMSE a/255, p99 b/255` out of `--estimate-error`'s line.
fn estimate_figures(stdout: &str) -> (f64, f64) {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("estimated error against the integral"))
        .unwrap_or_else(|| panic!("no estimate line in {stdout}"));
    let after = |key: &str| -> f64 {
        let rest = &line[line.find(key).expect(key) + key.len()..];
        rest.split('/')
            .next()
            .and_then(|v| v.trim().parse().ok())
            .expect("a figure")
    };
    (after("RMSE "), after("p99 "))
}

#[test]
fn the_settled_view_shows_the_estimate_error_figure() {
    if !have_display() {
        return;
    }
    let (_, scene) = workdir("estimate");
    let (rmse, p99) = view_estimate(&scene, &[], 4);
    let (cli_rmse, cli_p99) = estimate_figures(&render_estimate(&scene, &[]));
    eprintln!(
        "viewer (reference) RMSE {rmse:.3}/255 p99 {p99:.3}/255; --estimate-error (GPU) {cli_rmse}/255 {cli_p99}/255"
    );
    assert!(rmse > 0.0 && p99 > 0.0, "an estimate was made");
    // The CLI prints two decimals; the GPU and the f64 reference draw the probes alike.
    let close = |a: f64, b: f64| (a - b).abs() <= 0.05 * b.max(a) + 0.01;
    assert!(
        close(rmse, cli_rmse) && close(p99, cli_p99),
        "the viewer's estimate ({rmse:.3}, {p99:.3}) is not --estimate-error's ({cli_rmse}, {cli_p99})"
    );
}

/// A settled paged view shows the error estimate `vkvol render --paged --estimate-error`
/// prints: the same probes, drawn through the pool as streamed frames (one a redraw, never
/// waiting on a read), at the view's levels (`"auto"`, a view large enough that its probes are
/// drawn at half its size).
#[test]
fn a_settled_paged_view_shows_the_paged_estimate() {
    if !have_display() {
        return;
    }
    let (dir, _) = workdir("paged_estimate");
    let scene = dir.join("auto.json");
    let text = common::VIEWER_SCENE
        .replace(r#""n": 41"#, r#""n": 96"#)
        .replace(
            r#""width": 160, "height": 120"#,
            r#""width": 320, "height": 256"#,
        )
        .replace(
            r#""step": 0.02"#,
            r#""step": 0.02, "lod": "auto", "lod_bias": 1"#,
        );
    std::fs::write(&scene, text).expect("scene");
    let cache = dir.join("cache");
    let paged = ["--paged", "--cache-dir", path(&cache)];
    let (rmse, p99) = view_estimate(&scene, &paged, 2);
    let stdout = render_estimate(&scene, &paged);
    assert!(stdout.contains("(paged probes)"), "{stdout}");
    let (cli_rmse, cli_p99) = estimate_figures(&stdout);
    eprintln!(
        "paged viewer RMSE {rmse:.3}/255 p99 {p99:.3}/255; --paged --estimate-error \
         {cli_rmse}/255 {cli_p99}/255"
    );
    assert!(rmse > 0.0 && p99 > 0.0, "an estimate was made");
    // The CLI prints two decimals; the probes' bricks may sit in other slots (SPEC 7), which
    // moves a few pixels by a filter weight step. Probes at their own size's levels (coarser
    // here) gave RMSE 19.72 against 20.73.
    let close = |a: f64, b: f64| (a - b).abs() <= 0.02 * b.max(a) + 0.01;
    assert!(
        close(rmse, cli_rmse) && close(p99, cli_p99),
        "the paged view's estimate ({rmse:.3}, {p99:.3}) is not --estimate-error's ({cli_rmse}, \
         {cli_p99})"
    );
}

/// A fresh folder `name` with the viewer's scene at 96³ asking for `integral_error` 1/255 (at
/// `render.step` 0.02, which it does not meet).
fn integral_scene(name: &str) -> (PathBuf, PathBuf) {
    let (dir, _) = workdir(name);
    let scene = dir.join("integral.json");
    let text = common::VIEWER_SCENE
        .replace(r#""n": 41"#, r#""n": 96"#)
        .replace(
            r#""step": 0.02"#,
            r#""step": 0.02, "integral_error": 0.0039216,
                "opacity_correction": {"reference_step": 0.01}"#,
        );
    std::fs::write(&scene, text).expect("scene");
    (dir, scene)
}

/// A paged view whose scene asks for `integral_error` is drawn, once complete and still, at the
/// step its streamed probes choose: the image `vkvol render --paged` draws (which chooses on
/// exact probes), and the settled view's estimate is that choice's, as `--estimate-error`
/// prints it.
#[test]
fn a_paged_view_draws_at_the_step_integral_error_chooses() {
    if !have_display() {
        return;
    }
    let (dir, scene) = integral_scene("paged_integral");
    let (shot, cache) = (dir.join("view.png"), dir.join("cache"));
    let paged = ["--paged", "--cache-dir", path(&cache)];
    // Without refinement: the complete view's own frame.
    let mut args = vec!["--validate", "view", path(&scene), "--no-overlay"];
    args.extend(paged);
    args.extend(["--until-complete", "1000", "--screenshot", path(&shot)]);
    vkvol_ok(&args);
    let (rmse, _) = view_estimate(&scene, &paged, 2);
    let (cli_rmse, _) = estimate_figures(&render_estimate(&scene, &paged));
    let view = load(&shot);
    let png = scene.with_extension("render.png");
    let d = compare(&view, &load(&png), 1.0 / 255.0).expect("same size");
    eprintln!(
        "paged view against vkvol render --paged at integral_error: {d}; estimates {rmse:.3} / \
         {cli_rmse}"
    );
    // The two choose on the same probes (streamed or exact), so they take the same step; a
    // few pixels may round to the neighbouring level where bricks sit in other slots.
    assert!(
        d.max_abs <= 2.0 / 255.0 + 1e-6 && d.rmse <= 0.2 / 255.0,
        "the paged view is not `vkvol render --paged`'s image at the chosen step: {d}"
    );
    assert!(
        (rmse - cli_rmse).abs() <= 0.02 * cli_rmse + 0.01,
        "the settled view's estimate {rmse:.3} is not the choice's {cli_rmse}"
    );
    // And the chosen step is not the scene's: at render.step the image is another.
    let stepped = std::fs::read_to_string(&scene)
        .expect("scene")
        .replace(r#", "integral_error": 0.0039216"#, "");
    let (plain_scene, plain_png) = (dir.join("plain.json"), dir.join("plain.png"));
    std::fs::write(&plain_scene, stepped).expect("scene");
    vkvol_ok(&["render", path(&plain_scene), "-o", path(&plain_png)]);
    let far = compare(&view, &load(&plain_png), 1.0 / 255.0).expect("same size");
    assert!(
        far.max_abs > 4.0 / 255.0,
        "the image at render.step is too close to tell the steps apart: {far}"
    );
}

/// A paged view that moves keeps the step `integral_error` chose for the view it moves from
/// (until its own is chosen once it is still), rather than falling back to `render.step`: the
/// stream log's `step=` of every frame after the first choice.
#[test]
fn a_moving_paged_view_keeps_the_step_it_chose() {
    if !have_display() {
        return;
    }
    let (dir, scene) = integral_scene("paged_integral_move");
    let cache = dir.join("cache");
    let out = Command::new(env!("CARGO_BIN_EXE_vkvol"))
        .args([
            "--validate",
            "view",
            path(&scene),
            "--no-overlay",
            "--paged",
        ])
        .args(["--cache-dir", path(&cache), "--until-complete", "1000"])
        .args(["--input", "frames 100", "--input", "drag 80 60 100 66"])
        .env("VKVOL_STREAM_LOG", "1")
        .output()
        .expect("run vkvol");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let steps: Vec<f64> = stderr
        .lines()
        .filter(|l| l.starts_with("vkvol view: stream frame="))
        .map(|l| {
            l.split_whitespace()
                .find_map(|w| w.strip_prefix("step="))
                .and_then(|v| v.parse().ok())
                .unwrap_or_else(|| panic!("no step in {l}"))
        })
        .collect();
    let first = steps
        .iter()
        .position(|&s| s != 0.02)
        .unwrap_or_else(|| panic!("no frame at a chosen step: {steps:?}"));
    let after = &steps[first..];
    eprintln!("steps from frame {first}: {after:?}");
    // The still view's frame at its chosen step, the moved view's at that step too, then the
    // moved view's at its own (the CLI chooses 0.002198 for it, 0.004272 before the drag).
    assert!(
        after.len() >= 3 && after.last() != Some(&after[0]),
        "no new choice after the drag: {steps:?}"
    );
    assert!(
        after.iter().all(|&s| s != 0.02),
        "a frame after the choice fell back to render.step: {steps:?}"
    );
}

/// The OME-Zarr fixtures of `tests/zarr_fixtures.py` (ome-zarr-py, in the venv `.ci/run`
/// makes), or `None`, saying so, without the venv.
fn zarr_fixtures(dir: &Path) -> Option<PathBuf> {
    let py = std::env::var_os("VKVOL_ZARR_PYTHON").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join("target/zarr-venv/bin/python"),
        PathBuf::from,
    );
    if !py.is_file() {
        eprintln!(
            "skipping: no ome-zarr-py venv at {} (.ci/run makes it)",
            py.display()
        );
        return None;
    }
    let out_dir = dir.join("fixtures");
    let out = Command::new(py)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/zarr_fixtures.py"))
        .arg("make")
        .arg(&out_dir)
        .output()
        .expect("run the fixture script");
    assert!(
        out.status.success(),
        "fixture script failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(out_dir)
}

#[test]
fn the_omero_window_and_colour_are_applied() {
    if !have_display() {
        return;
    }
    let (dir, _) = workdir("omero");
    let Some(fixtures) = zarr_fixtures(&dir) else {
        return;
    };
    // uint16, channel 0: "dapi", colour 0000FF, window 100 .. 2000 (tests/zarr_fixtures.py).
    let image = fixtures.join("v04_blosc_lz4_czyx.ome.zarr");
    let (shot, saved) = (dir.join("view.png"), dir.join("opened.json"));
    vkvol_ok(&[
        "--validate",
        "view",
        path(&image),
        "--no-overlay",
        "--frames",
        "1",
        "--screenshot",
        path(&shot),
        "--input",
        &format!("save {}", path(&saved)),
    ]);
    let text = std::fs::read_to_string(&saved).expect("saved scene");
    let mut scene: serde_json::Value = serde_json::from_str(&text).expect("scene JSON");
    // The same window and colour, set by hand from the file's numbers.
    let window = [100.0 / 65535.0, 2000.0 / 65535.0];
    let got: Vec<f64> = scene["volume"]["window"]
        .as_array()
        .expect("volume.window")
        .iter()
        .map(|v| v.as_f64().expect("a number"))
        .collect();
    assert!(
        (got[0] - window[0]).abs() < 1e-9 && (got[1] - window[1]).abs() < 1e-9,
        "the viewer opened at window {got:?}, the file says {window:?}"
    );
    scene["volume"]["window"] = serde_json::json!(window);
    let points = scene["transfer_function"]["points"]
        .as_array_mut()
        .expect("a TF of points");
    assert!(points.len() >= 2);
    for p in points.iter_mut() {
        let alpha = p["rgba"][3].clone();
        p["rgba"] = serde_json::json!([0.0, 0.0, 1.0, alpha]);
    }
    let by_hand = dir.join("by_hand.json");
    std::fs::write(&by_hand, scene.to_string()).expect("scene by hand");
    let rendered = dir.join("by_hand.png");
    vkvol_ok(&[
        "--validate",
        "render",
        path(&by_hand),
        "-o",
        path(&rendered),
    ]);
    let (v, r) = (load(&shot), load(&rendered));
    let d = compare(&v, &r, 1.0 / 255.0).expect("same size");
    eprintln!("viewer on the omero file against the window and colour set by hand: {d}");
    assert_eq!(
        v, r,
        "the viewer's image differs from the scene set by hand: {d}"
    );
    // The image shows the channel: blue, no red or green.
    let blue = v.pixels.iter().filter(|p| p[2] > p[0] + 0.05).count();
    assert!(blue > 100, "the blue channel colour shows ({blue} pixels)");
}

#[test]
fn a_channel_display_parses_the_file_and_refuses_nonsense() {
    use vkvol::volume::ChannelDisplay;
    let d = ChannelDisplay::from_file(Some((100.0, 2000.0)), Some("00FF80"), |v| v / 1000.0);
    assert_eq!(d.window, Some([0.1, 2.0]));
    assert_eq!(d.color, Some([0.0, 1.0, 128.0 / 255.0]));
    let bad = ChannelDisplay::from_file(Some((5.0, 5.0)), Some("blue"), |v| v);
    assert_eq!(
        (bad.window, bad.color),
        (None, None),
        "an empty window, a named colour"
    );
    let reversed = ChannelDisplay::from_file(Some((9.0, 1.0)), Some("#0000ff"), |v| v);
    assert_eq!(
        (reversed.window, reversed.color),
        (None, Some([0.0, 0.0, 1.0]))
    );
}
