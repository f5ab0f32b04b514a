//! The viewer in a real window (X11; headless under `xvfb-run -a cargo test --test viewer`),
//! with the validation layer on and required silent (`--validate` fails the run on any
//! message). Each test drives the `vkvol` binary: `view` with `--frames`, `--script`/`--input`
//! and screenshots, compared with `vkvol render` of the same scene.
//!
//! Without a display the tests fail with a message saying how to run them, unless
//! `VKVOL_SKIP_VIEWER=1` says to skip them.
//!
//! One X connection is held for the whole run, so that the server never resets under the tests
//! (`tests/common/viewer.rs` says why).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::viewer::{have_display, load, path, vkvol, vkvol_ok};
use vkvol::frame::{Frame, compare};

const BACKGROUND: [f32; 3] = [0.05, 0.05, 0.08];

/// A fresh folder for one test's files, with the scene written in it.
fn workdir(name: &str) -> (PathBuf, PathBuf) {
    common::viewer::workdir("viewer", name)
}

/// Pixels that differ from the background by more than two PNG levels.
fn object_pixels(f: &Frame) -> usize {
    f.pixels
        .iter()
        .filter(|p| (0..3).any(|c| (p[c] - BACKGROUND[c]).abs() > 2.0 / 255.0))
        .count()
}

/// The viewer's screenshot of a scene after `inputs` (scripted commands), at full quality.
fn view_after(dir: &Path, scene: &Path, name: &str, inputs: &[&str]) -> (Output, PathBuf) {
    let shot = dir.join(format!("{name}.png"));
    let mut args = vec![
        "--validate",
        "view",
        path(scene),
        "--no-overlay",
        "--frames",
        "1",
        "--screenshot",
        path(&shot),
    ];
    for i in inputs {
        args.extend(["--input", i]);
    }
    (vkvol(&args), shot)
}

#[test]
fn screenshot_and_window_match_vkvol_render() {
    if !have_display() {
        return;
    }
    let (dir, scene) = workdir("match");
    let (view, window, rendered) = (
        dir.join("view.png"),
        dir.join("window.png"),
        dir.join("render.png"),
    );
    vkvol_ok(&[
        "--validate",
        "view",
        path(&scene),
        "--no-overlay",
        "--frames",
        "3",
        "--screenshot",
        path(&view),
        "--screenshot-window",
        path(&window),
    ]);
    vkvol_ok(&["--validate", "render", path(&scene), "-o", path(&rendered)]);
    let (v, w, r) = (load(&view), load(&window), load(&rendered));
    assert_eq!((v.width, v.height), (160, 120));
    assert_eq!(
        v, r,
        "the viewer's storage image differs from `vkvol render`"
    );
    // The window shows the same bytes: a 1:1 blit RGBA -> BGRA UNORM, no sRGB step.
    let d = compare(&w, &r, 1.0 / 255.0).expect("same size");
    assert!(
        d.max_abs <= 1.0 / 255.0 + 1e-6,
        "the presented window differs from `vkvol render`: {d}"
    );
    assert!(object_pixels(&r) > 500, "the scene shows the volume");
}

#[test]
fn resize_then_saved_scene_renders_the_same() {
    if !have_display() {
        return;
    }
    let (dir, scene) = workdir("resize");
    let saved = dir.join("saved.json");
    let save = format!("save {}", path(&saved));
    let samples = dir.join("samples.txt");
    let _ = std::fs::remove_file(&samples);
    let count = format!("samples {}", path(&samples));
    // Counted right after a drag (the shown frame stored no counts: drawn again with them)
    // and once more after frames.
    let (out, shot) = view_after(
        &dir,
        &scene,
        "resized",
        &[
            "resize 200 150",
            "frames 2",
            "drag 80 60 110 70",
            &count,
            "frames 2",
            &count,
            &save,
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = load(&shot);
    assert_eq!(
        (v.width, v.height),
        (200, 150),
        "the resize reached the image"
    );
    let rendered = dir.join("saved-render.png");
    let render = vkvol_ok(&["--validate", "render", path(&saved), "-o", path(&rendered)]);
    assert_eq!(
        v,
        load(&rendered),
        "`vkvol render` of the saved scene differs from the viewer's image"
    );
    // `wrote ... (200x150, 1.234 ms on llvmpipe ..., N samples)`
    let said = String::from_utf8_lossy(&render.stdout);
    let rendered_samples = said
        .rsplit(", ")
        .next()
        .and_then(|s| s.strip_suffix(" samples)\n"))
        .unwrap_or_else(|| panic!("no sample count in `{said}`"));
    let counted = std::fs::read_to_string(&samples).expect("the samples file");
    assert_eq!(
        counted.lines().collect::<Vec<_>>(),
        [rendered_samples, rendered_samples],
        "the viewer's sample counts differ from `vkvol render`'s"
    );
}

#[test]
fn scripted_input_changes_the_image() {
    if !have_display() {
        return;
    }
    let (dir, scene) = workdir("input");
    let (out, base) = view_after(&dir, &scene, "base", &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let base = load(&base);

    let (out, dragged) = view_after(&dir, &scene, "dragged", &["drag 60 60 100 70"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let d = compare(&load(&dragged), &base, 2.0 / 255.0).expect("same size");
    assert!(d.outliers > 200, "a drag turns the view: {d}");

    let (out, zoomed) = view_after(&dir, &scene, "zoomed", &["wheel 3"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (before, after) = (object_pixels(&base), object_pixels(&load(&zoomed)));
    assert!(
        after as f64 > 1.2 * before as f64,
        "zooming in makes the object bigger: {before} -> {after} pixels"
    );

    let (out, mip) = view_after(&dir, &scene, "mip", &["key m"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let d = compare(&load(&mip), &base, 2.0 / 255.0).expect("same size");
    assert!(d.outliers > 200, "MIP looks different from DVR: {d}");

    let (out, iso) = view_after(&dir, &scene, "iso", &["key i"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let d = compare(&load(&iso), &base, 2.0 / 255.0).expect("same size");
    assert!(
        d.outliers > 200,
        "the isosurface looks different from DVR: {d}"
    );
    // Toggling back shows DVR again.
    let (out, back) = view_after(&dir, &scene, "iso-off", &["key i", "frames 1", "key i"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(load(&back), base);
}

#[test]
fn overlay_is_drawn_over_the_image() {
    if !have_display() {
        return;
    }
    let (dir, scene) = workdir("overlay");
    let (view, window) = (dir.join("view.png"), dir.join("window.png"));
    vkvol_ok(&[
        "--validate",
        "view",
        path(&scene),
        "--frames",
        "3",
        "--input",
        "resize 480 360",
        "--screenshot",
        path(&view),
        "--screenshot-window",
        path(&window),
    ]);
    let (v, w) = (load(&view), load(&window));
    assert_eq!((w.width, w.height), (480, 360));
    let d = compare(&w, &v, 8.0 / 255.0).expect("same size");
    assert!(
        d.outliers > 5000,
        "the window shows the overlay over the image: {d}"
    );
}

#[test]
fn without_a_display_the_error_is_clear() {
    let out = Command::new(env!("CARGO_BIN_EXE_vkvol"))
        .args(["view", "--frames", "1"])
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .expect("run vkvol");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("no display"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn a_bad_script_is_a_clear_error() {
    let out = Command::new(env!("CARGO_BIN_EXE_vkvol"))
        .args(["view", "--frames", "1", "--input", "jump 3"])
        .env("DISPLAY", ":31999")
        .output()
        .expect("run vkvol");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("unknown command `jump`"), "{stderr}");
}

/// The streamed frames' log lines of a `vkvol view` run (`VKVOL_STREAM_LOG=1`): per frame, its
/// `key=value` fields.
fn stream_lines(out: &Output) -> Vec<std::collections::HashMap<String, String>> {
    String::from_utf8_lossy(&out.stderr)
        .lines()
        .filter_map(|l| l.strip_prefix("vkvol view: stream "))
        .map(|l| {
            l.split_whitespace()
                .filter_map(|kv| kv.split_once('='))
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect()
        })
        .collect()
}

/// `vkvol view --paged` of `scene` with `extra` flags, logging its streamed frames; the
/// screenshot after `frames` frames (`--frames`), or once complete (a value `until N`:
/// `--until-complete N`).
fn view_paged(dir: &Path, scene: &Path, extra: &[&str], frames: &str) -> (Output, Frame) {
    view_streamed(dir, scene, &[&["--paged"], extra].concat(), frames)
}

/// [`view_paged`] without `--paged`: the viewer decides whether the volume pages.
fn view_streamed(dir: &Path, scene: &Path, extra: &[&str], frames: &str) -> (Output, Frame) {
    let shot = dir.join("view.png");
    let cache = dir.join("cache");
    let mut args = vec![
        "--validate",
        "view",
        path(scene),
        "--cache-dir",
        path(&cache),
        "--no-overlay",
        match frames.strip_prefix("until ") {
            Some(_) => "--until-complete",
            None => "--frames",
        },
        frames.trim_start_matches("until "),
        "--screenshot",
        path(&shot),
    ];
    args.extend(extra);
    let out = Command::new(env!("CARGO_BIN_EXE_vkvol"))
        .args(&args)
        .env("VKVOL_STREAM_LOG", "1")
        .output()
        .expect("run vkvol");
    assert!(
        out.status.success(),
        "vkvol {} failed:\n{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    let frame = load(&shot);
    (out, frame)
}

/// `vkvol render SCENE --paged` (validation on) into `dir`: the exact paged image.
fn render_paged(dir: &Path, scene: &Path) -> Frame {
    let rendered = dir.join("render.png");
    let cache = dir.join("cache");
    vkvol_ok(&[
        "--validate",
        "render",
        path(scene),
        "--paged",
        "--cache-dir",
        path(&cache),
        "-o",
        path(&rendered),
    ]);
    load(&rendered)
}

/// Fails unless `view` is `vkvol render --paged` of `scene` (within one PNG level) and shows
/// the volume.
fn assert_is_the_paged_render(view: &Frame, dir: &Path, scene: &Path) {
    let d = compare(view, &render_paged(dir, scene), 1.0 / 255.0).expect("same size");
    assert!(
        d.max_abs <= 1.0 / 255.0 + 1e-6,
        "the streamed frame differs from `vkvol render --paged` of {}: {d}",
        scene.display()
    );
    assert!(object_pixels(view) > 500, "the scene shows the volume");
}

/// `scene` at `"lod": level` (the viewer's scene has `"step": 0.02`), written beside it.
fn at_lod(scene: &Path, level: &str) -> PathBuf {
    let text = std::fs::read_to_string(scene).expect("scene");
    let coarse = scene.with_file_name("coarse.json");
    let with_lod = text.replace(
        "\"step\": 0.02",
        &format!("\"step\": 0.02, \"lod\": {level}"),
    );
    assert_ne!(with_lod, text, "the scene has its step");
    std::fs::write(&coarse, with_lod).expect("scene");
    coarse
}

/// Writes `n`³ of the viewer's field as a MetaImage (a format read only whole) in `dir`, and
/// `scene` naming it.
fn metaimage_scene(dir: &Path, scene: &Path, n: u32) {
    let field = common::VIEWER_SCENE.replace("\"n\": 41", &format!("\"n\": {n}"));
    std::fs::write(scene, &field).expect("scene");
    vkvol_ok(&["convert", path(scene), path(&dir.join("field.mha"))]);
    let text = field.replace(
        &format!(r#"{{"synthetic": {{"kind": "marschner_lobb", "n": {n}}}}}"#),
        r#"{"path": "field.mha"}"#,
    );
    assert_ne!(text, field, "the scene names the file");
    std::fs::write(scene, text).expect("scene");
}

#[test]
fn a_paged_volume_streams_to_the_exact_paged_render() {
    if !have_display() {
        return;
    }
    let (dir, scene) = workdir("paged");
    let (out, view) = view_paged(&dir, &scene, &[], "40");
    let lines = stream_lines(&out);
    assert!(!lines.is_empty(), "no streamed frame");
    assert_eq!(
        lines[0]["complete"], "false",
        "the first frame is the coarse one"
    );
    assert!(
        lines.iter().any(|l| l["complete"] == "true"),
        "the stream did not complete in 40 frames"
    );
    // Dynamic resolution: the first frame is the smallest (1/8 of each side), the still view
    // only sharpens, and its complete frame is at full scale.
    let divisor = |l: &std::collections::HashMap<String, String>| -> u32 {
        l["scale"]
            .strip_prefix("1/")
            .map_or(1, |d| d.parse().expect("scale"))
    };
    assert_eq!(
        (lines[0]["scale"].as_str(), lines[0]["render"].as_str()),
        ("1/8", "20x15")
    );
    assert!(
        lines.windows(2).all(|p| divisor(&p[1]) <= divisor(&p[0])),
        "a still view went coarser: {lines:?}"
    );
    let done = lines
        .iter()
        .find(|l| l["complete"] == "true" && l["scale"] == "1");
    assert_eq!(done.map(|l| l["render"].as_str()), Some("160x120"));
    assert_is_the_paged_render(&view, &dir, &scene);
}

/// `--until-complete N` ends a streamed view at its first complete full-scale frame (a script
/// can wait for it), and fails, naming the flag, when N frames were not enough.
#[test]
fn until_complete_ends_the_view_when_it_completes() {
    if !have_display() {
        return;
    }
    let (dir, scene) = workdir("paged-until");
    let (out, view) = view_paged(&dir, &scene, &[], "until 400");
    let lines = stream_lines(&out);
    let last = lines.last().expect("a streamed frame");
    eprintln!("{} streamed frames, the last: {last:?}", lines.len());
    assert_eq!(
        (last["complete"].as_str(), last["scale"].as_str()),
        ("true", "1"),
        "the run ended before the view was complete"
    );
    assert_eq!(
        lines
            .iter()
            .filter(|l| l["complete"] == "true" && l["scale"] == "1")
            .count(),
        1,
        "the run went on past the complete frame: {lines:?}"
    );
    assert_is_the_paged_render(&view, &dir, &scene);
    let cache = dir.join("cache");
    let run = Command::new(env!("CARGO_BIN_EXE_vkvol"))
        .args(["view", path(&scene), "--paged", "--cache-dir", path(&cache)])
        .args(["--until-complete", "1"])
        .output()
        .expect("run vkvol");
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success(), "one frame completed a streamed view");
    assert!(
        stderr.contains("not complete after 1 frames (--until-complete 1)"),
        "{stderr}"
    );
}

/// A volume whose format is read only whole (MetaImage here; PVM and DICOM alike) pages from
/// memory with `--paged`, as `vkvol render --paged` does, instead of opening whole.
#[test]
fn a_volume_read_only_whole_pages_from_memory() {
    if !have_display() {
        return;
    }
    let (dir, scene) = workdir("paged-memory");
    metaimage_scene(&dir, &scene, 41);
    let (out, view) = view_paged(&dir, &scene, &[], "until 400");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("read whole, paged from memory"), "{stderr}");
    assert!(
        stream_lines(&out)
            .last()
            .is_some_and(|l| l["complete"] == "true"),
        "{stderr}"
    );
    assert_is_the_paged_render(&view, &dir, &scene);
}

/// A volume read whole that is over the GPU budget pages from memory without `--paged`, as
/// `vkvol render` does, instead of failing to upload.
#[test]
fn a_volume_read_whole_over_the_gpu_budget_pages_from_memory() {
    if !have_display() {
        return;
    }
    let (dir, scene) = workdir("paged-over-budget");
    // 160³ 16-bit voxels: 7.8 MiB, over a 6 MiB budget.
    metaimage_scene(&dir, &scene, 160);
    let (out, view) = view_streamed(&dir, &scene, &["--gpu-budget", "6"], "until 400");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("over the GPU budget 6.0 MiB; read whole, paged from memory"),
        "{stderr}"
    );
    // The pool holds fewer bricks than the view reads: drawn coarsened, the exact paged image
    // of the level it settled at.
    let last = stream_lines(&out).pop().expect("a streamed frame");
    assert_eq!(last["complete"], "true", "{last:?}");
    assert_is_the_paged_render(&view, &dir, &at_lod(&scene, &last["coarsen"]));
}

#[test]
fn a_pool_under_the_working_set_coarsens_the_view_and_completes() {
    if !have_display() {
        return;
    }
    let (dir, scene) = workdir("paged-thrash");
    // n = 256: 512 bricks of 32^3 at level 0, 64 at level 1, against a pool of about 48 (slots
    // in slice pairs, lavapipe's; 96 in a 3D texture).
    let text = common::VIEWER_SCENE.replace("\"n\": 41", "\"n\": 256");
    std::fs::write(&scene, text).expect("scene");
    let (out, view) = view_paged(&dir, &scene, &["--gpu-budget", "6"], "60");
    let lines = stream_lines(&out);
    let last = lines.last().expect("a streamed frame");
    eprintln!("{} streamed frames, the last: {last:?}", lines.len());
    let coarsen: u32 = last["coarsen"].parse().expect("coarsen");
    assert!(coarsen > 0, "the view was not coarsened");
    assert_eq!(last["complete"], "true", "it did not settle: {last:?}");
    // Drawn at the coarsened level: the exact paged image at `lod` = that level.
    assert_is_the_paged_render(&view, &dir, &at_lod(&scene, &coarsen.to_string()));
}

#[test]
fn a_window_larger_than_the_ray_state_reservation_is_drawn_within_it() {
    if !have_display() {
        return;
    }
    let (dir, scene) = workdir("paged-resize");
    // A 4 MiB budget reserves the 160 x 120 area's ray state (above a sixteenth of the
    // budget) and leaves the pool the 17 slots of 36^3 it needs; a window 4 times larger would
    // take 4 times that.
    let script = dir.join("script.txt");
    std::fs::write(&script, "frames 10\nresize 320 240\nframes 30\n").expect("script");
    let (out, view) = view_paged(
        &dir,
        &scene,
        &["--gpu-budget", "4", "--script", path(&script)],
        "1",
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("a 320x240 frame needs 5.9 MiB of ray state, the GPU budget holds 1.5 MiB"),
        "no message for the capped frame: {stderr}"
    );
    let lines = stream_lines(&out);
    let pixels = |l: &std::collections::HashMap<String, String>| -> u64 {
        let (w, h) = l["render"].split_once('x').expect("render size");
        w.parse::<u64>().expect("width") * h.parse::<u64>().expect("height")
    };
    assert!(
        lines.iter().all(|l| pixels(l) <= 160 * 120),
        "a frame past the reservation: {lines:?}"
    );
    let last = lines.last().expect("a streamed frame");
    assert_eq!(
        (last["render"].as_str(), last["complete"].as_str()),
        ("160x120", "true")
    );
    // The screenshot is the capped frame: the exact paged image of the scene at that size.
    assert_eq!((view.width, view.height), (160, 120));
    assert!(
        object_pixels(&view) > 500,
        "the capped frame shows the volume"
    );
}
