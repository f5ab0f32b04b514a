//! The front door (issue 15): what a new user tries in the first ten minutes, run through the
//! built binary, each message asserted. Most runs use `--reference` (the CPU renderer) on tiny
//! images, so they need no GPU; the GPU ones skip with `VKVOL_SKIP_GPU=1`.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use vkvol::scene::Scene;
use vkvol::volume::synthetic::{self, FieldKind};

fn vkvol() -> Command {
    Command::new(env!("CARGO_BIN_EXE_vkvol"))
}

/// A fresh folder for one test.
fn dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("newcomer")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(cmd: &mut Command) -> (bool, String, String) {
    let Output {
        status,
        stdout,
        stderr,
    } = cmd.output().unwrap();
    (
        status.success(),
        String::from_utf8_lossy(&stdout).into_owned(),
        String::from_utf8_lossy(&stderr).into_owned(),
    )
}

/// Runs and expects failure; returns stderr.
fn fails(cmd: &mut Command) -> String {
    let (ok, out, err) = run(cmd);
    assert!(!ok, "expected a failure, got success:\n{out}\n{err}");
    assert_eq!(
        err.lines()
            .filter(|l| l.starts_with("vkvol: error"))
            .count(),
        1,
        "one error line expected:\n{err}"
    );
    err
}

/// Runs and expects success; returns stdout and stderr.
fn succeeds(cmd: &mut Command) -> (String, String) {
    let (ok, out, err) = run(cmd);
    assert!(ok, "expected success:\n{out}\n{err}");
    (out, err)
}

/// `../shared/volumes`, when present.
fn shared_volumes() -> Option<PathBuf> {
    let d = std::env::var_os("VKVOL_VOLUMES").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/volumes"),
        PathBuf::from,
    );
    if d.join("Engine.pvm").exists() {
        Some(d)
    } else {
        eprintln!("skipping: no shared volumes at {}", d.display());
        None
    }
}

/// A small volume file with no preset: a 24^3 sphere field as NRRD.
fn small_volume(d: &Path) -> PathBuf {
    let v = synthetic::generate(FieldKind::Sphere, [24; 3], [1.0; 3]).unwrap();
    let path = d.join("blob.nrrd");
    vkvol::volume::formats::save(&v, &path).unwrap();
    path
}

/// A tiny synthetic scene file.
fn small_scene(d: &Path, name: &str, extra: &str) -> PathBuf {
    let path = d.join(name);
    let sep = if extra.is_empty() { "" } else { "," };
    std::fs::write(
        &path,
        format!(
            r#"{{"volume": {{"synthetic": {{"kind": "sphere", "n": 16}}}},
                "camera": {{"width": 16, "height": 16}}{sep}{extra}}}"#
        ),
    )
    .unwrap();
    path
}

/// The names in `d` (temporary files would show up here).
fn names(d: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn render_of_a_volume_file_says_what_it_chose() {
    let d = dir("volume");
    let vol = small_volume(&d);
    let out = d.join("blob.png");
    let (stdout, _) = succeeds(
        vkvol()
            .args(["render", "--reference", "--size", "24x24"])
            .arg(&vol)
            .arg("--out")
            .arg(&out),
    );
    assert!(
        stdout.contains("no preset") && stdout.contains("histogram"),
        "{stdout}"
    );
    let frame = vkvol::frame::Frame::load_png(&out).unwrap();
    let bg = frame.at(0, 0);
    assert!(
        frame.pixels.iter().any(|p| (p[0] - bg[0]).abs() > 0.05),
        "the histogram's transfer function shows nothing"
    );
    // A volume with a preset gets it (the shared Engine, when here).
    if let Some(v) = shared_volumes() {
        let (stdout, _) = succeeds(
            vkvol()
                .args(["render", "--reference", "--size", "16x16"])
                .arg(v.join("Engine.pvm"))
                .arg("--out")
                .arg(d.join("engine.png")),
        );
        assert!(stdout.contains("engine.json"), "{stdout}");
    }
}

#[test]
fn missing_files_are_reported_once() {
    let d = dir("missing");
    for name in ["nosuch.json", "nosuch.pvm"] {
        let err = fails(vkvol().current_dir(&d).args(["render", name]));
        assert!(err.contains(&format!("{name}: no such file")), "{err}");
        assert!(!err.contains("os error"), "{err}");
        assert_eq!(
            err.to_lowercase().matches("no such file").count(),
            1,
            "{err}"
        );
    }
    let err = fails(vkvol().args(["convert", "/nonexistent/a.nrrd", "b.nrrd"]));
    assert_eq!(err.matches("no such file").count(), 1, "{err}");
}

#[test]
fn json_errors_name_the_file_and_position_once() {
    let d = dir("json");
    let scene = d.join("typo.json");
    std::fs::write(&scene, "{\n  \"render\": { \"stepp\": 0.01 }\n}\n").unwrap();
    let err = fails(vkvol().args(["render", "--reference"]).arg(&scene));
    assert!(err.contains("typo.json:2:"), "{err}");
    assert!(
        err.contains("`render.stepp`: unknown field `stepp`"),
        "{err}"
    );
    assert!(!err.contains("line") && !err.contains("(file)"), "{err}");
    // A bad value names the file and the key.
    let scene = small_scene(&d, "step.json", r#""render": {"step": 0}"#);
    let err = fails(vkvol().args(["render", "--reference"]).arg(&scene));
    assert!(
        err.contains("step.json") && err.contains("render.step"),
        "{err}"
    );
    // Binary data is not mistaken for a scene.
    let bin = d.join("data.json");
    std::fs::write(&bin, [0xff, 0xfe, 0x00, 0x81]).unwrap();
    let err = fails(vkvol().args(["render", "--reference"]).arg(&bin));
    assert!(err.contains("not a text file"), "{err}");
    assert!(!err.contains("UTF-8: stream"), "{err}");
}

#[test]
fn flags_are_named_as_flags() {
    let d = dir("flags");
    let err = fails(vkvol().args(["render", "--reference", "--method", "fancy"]));
    assert!(err.contains("--method: unknown method `fancy`"), "{err}");
    assert!(!err.contains("scene key"), "{err}");
    let scene = small_scene(&d, "s.json", "");
    let err = fails(
        vkvol()
            .arg("study")
            .arg(&scene)
            .args(["--steps", "0.04:0.01:3", "--out"])
            .arg(d.join("study")),
    );
    assert!(err.contains("--steps"), "{err}");
    assert!(!err.contains("scene key"), "{err}");
    let err = fails(
        vkvol()
            .arg("study")
            .arg(&scene)
            .args(["--methods", "iso-r0", "--out"])
            .arg(d.join("study")),
    );
    assert!(err.contains("--methods") && err.contains("`dvr`"), "{err}");
    assert!(!err.contains("Dvr") && !err.contains("scene key"), "{err}");
    let err = fails(vkvol().args(["render", "--reference", "--width", "0"]));
    assert!(err.contains("--width: 0 is outside"), "{err}");
    let err = fails(vkvol().args(["info", "--no-gpu", "x.raw", "--dims", "0,1,1"]));
    assert!(
        err.contains("--dims") && !err.contains("scene key"),
        "{err}"
    );
    let err = fails(vkvol().args(["render", "--reference", "--tf", "nosuch"]));
    assert!(err.contains("--tf") && err.contains("ct-bone"), "{err}");
}

#[test]
fn outputs_are_checked_before_any_work_and_never_left_partial() {
    let d = dir("outputs");
    let err = fails(vkvol().args(["render", "--out", "/no/such/dir/x.png"]));
    assert!(
        err.contains("/no/such/dir: the output folder does not exist"),
        "{err}"
    );
    let jpg = d.join("x.jpg");
    let err = fails(vkvol().arg("render").arg("--out").arg(&jpg));
    assert!(err.contains("unknown image format `.jpg`"), "{err}");
    assert!(!jpg.exists());
    // An animation format for one image, and one image format for an animation.
    let err = fails(vkvol().arg("render").arg("--out").arg(d.join("a.gif")));
    assert!(err.contains("--turntable"), "{err}");
    let err = fails(
        vkvol()
            .args(["render", "--turntable", "4", "--out"])
            .arg(d.join("a.png")),
    );
    assert!(err.contains("frames/%03d.png"), "{err}");
    let err = fails(vkvol().args(["render", "--save-scene", "/no/such/dir/s.json"]));
    assert!(err.contains("/no/such/dir"), "{err}");
    // A write that fails half way (a folder where the file should go) leaves no temp file.
    std::fs::create_dir_all(d.join("taken.png")).unwrap();
    let before = names(&d);
    let _ = fails(
        vkvol()
            .args(["render", "--reference", "--size", "8x8", "--out"])
            .arg(d.join("taken.png")),
    );
    assert_eq!(names(&d), before);
}

#[test]
fn bench_flags_are_checked() {
    let err = fails(vkvol().args(["bench", "--sizes", "0"]));
    assert!(err.contains("--sizes: 0 is outside [1, 16384]"), "{err}");
    assert!(!err.contains("Allocation"), "{err}");
    let err = fails(vkvol().args(["bench", "--only", "nosuch"]));
    assert!(err.contains("--only: no scene named `nosuch`"), "{err}");
    assert!(err.contains("marschner_lobb_256"), "{err}");
}

#[test]
fn a_png_that_is_not_an_atlas_is_refused() {
    let d = dir("png");
    let png = d.join("render.png");
    succeeds(
        vkvol()
            .args(["render", "--reference", "--size", "16x16", "--out"])
            .arg(&png),
    );
    let err = fails(vkvol().args(["render", "--reference"]).arg(&png));
    assert!(
        err.contains("not a slice atlas") && err.contains("_C_R"),
        "{err}"
    );
    let (out, _) = succeeds(vkvol().args(["info", "--no-gpu"]).arg(&png));
    assert!(out.contains("not a slice atlas"), "{out}");
}

#[test]
fn convert_refuses_to_overwrite_without_force() {
    let d = dir("convert");
    let vol = small_volume(&d);
    let mhd = d.join("out.mhd");
    succeeds(vkvol().arg("convert").arg(&vol).arg(&mhd));
    let raw_before = std::fs::read(d.join("out.raw")).unwrap();
    let err = fails(vkvol().arg("convert").arg(&vol).arg(&mhd));
    assert!(
        err.contains("already exist") && err.contains("--force"),
        "{err}"
    );
    // A .raw target would overwrite the .mhd's data file.
    let err = fails(vkvol().arg("convert").arg(&vol).arg(d.join("out.raw")));
    assert!(err.contains("out.raw already exists"), "{err}");
    assert_eq!(std::fs::read(d.join("out.raw")).unwrap(), raw_before);
    succeeds(vkvol().arg("convert").arg(&vol).arg(&mhd).arg("--force"));
    let err = fails(vkvol().arg("convert").arg(&vol).arg(d.join("out.xyz")));
    assert!(err.contains("unknown output format"), "{err}");
    // Only the outputs, no temporary folder.
    assert_eq!(names(&d), ["blob.nrrd", "out.mhd", "out.raw"]);
}

#[test]
fn flags_that_do_not_apply_warn_and_slow_renders_say_so() {
    let d = dir("warn");
    let (_, err) = succeeds(
        vkvol()
            .args(["render", "--reference", "--size", "8x8"])
            .args(["--gradient-filter", "exact", "--out"])
            .arg(d.join("g.png")),
    );
    assert!(
        err.contains("warning: --gradient-filter") && err.contains("`dvr`"),
        "{err}"
    );
    let scene = small_scene(&d, "fine.json", r#""render": {"step": 0.0005}"#);
    let (_, err) = succeeds(
        vkvol()
            .args(["render", "--reference", "--size", "4x4"])
            .arg(&scene)
            .arg("--out")
            .arg(d.join("fine.png")),
    );
    assert!(err.contains("samples per ray"), "{err}");
}

#[test]
fn the_teapot_has_178_slices() {
    let Some(v) = shared_volumes() else { return };
    let teapot = v.join("teapot_16_16.png");
    if !teapot.exists() {
        eprintln!("skipping: no teapot atlas");
        return;
    }
    let (out, _) = succeeds(vkvol().args(["info", "--no-gpu"]).arg(&teapot));
    assert!(out.contains("256x256x178"), "{out}");
}

#[test]
fn saved_scenes_resolve_from_where_they_are_saved() {
    let d = dir("save");
    let vol = small_volume(&d);
    std::fs::create_dir_all(d.join("scenes/deeper")).unwrap();
    std::fs::create_dir_all(d.join("elsewhere")).unwrap();
    let scene = d.join("scenes/a.json");
    std::fs::write(&scene, r#"{"volume": {"path": "../blob.nrrd"}}"#).unwrap();
    let saved = d.join("scenes/deeper/s.json");
    succeeds(
        vkvol()
            .args(["render", "--reference", "--size", "8x8"])
            .arg(&scene)
            .arg("--save-scene")
            .arg(&saved)
            .arg("--out")
            .arg(d.join("a.png")),
    );
    let text = std::fs::read_to_string(&saved).unwrap();
    assert!(text.contains("\"../../blob.nrrd\""), "{text}");
    succeeds(vkvol().current_dir(d.join("elsewhere")).args([
        "render",
        "--reference",
        "../scenes/deeper/s.json",
        "--out",
        "b.png",
    ]));
    assert!(vol.exists());
}

#[test]
fn transfer_function_presets_by_name() {
    let d = dir("tf");
    let (out, _) = succeeds(vkvol().args(["render", "--list-tf"]));
    for name in [
        "ramp",
        "banded",
        "skin-and-bone",
        "ct-bone",
        "ct-soft-tissue",
        "mri-brain",
    ] {
        assert!(out.contains(name), "{name}: {out}");
    }
    let scene = small_scene(
        &d,
        "p.json",
        r#""transfer_function": {"preset": "ct-bone"}"#,
    );
    let s = Scene::load(&scene).unwrap();
    assert_eq!(
        s.transfer_function,
        vkvol::transfer::presets::find("ct-bone").unwrap().tf
    );
    let bad = small_scene(&d, "q.json", r#""transfer_function": {"preset": "nope"}"#);
    let err = fails(vkvol().args(["render", "--reference"]).arg(&bad));
    assert!(err.contains("q.json:") && err.contains("`nope`"), "{err}");
    let mut frames = Vec::new();
    for tf in ["ramp", "rainbow"] {
        let out = d.join(format!("{tf}.png"));
        succeeds(
            vkvol()
                .args([
                    "render",
                    "--reference",
                    "--size",
                    "16x16",
                    "--tf",
                    tf,
                    "--out",
                ])
                .arg(&out),
        );
        frames.push(vkvol::frame::Frame::load_png(&out).unwrap());
    }
    assert!(frames[0] != frames[1], "--tf changed nothing");
}

#[test]
fn camera_flags_move_the_view() {
    let d = dir("camera");
    let render = |name: &str, flags: &[&str]| {
        let out = d.join(name);
        succeeds(
            vkvol()
                .args(["render", "--reference", "--size", "20x12"])
                .args(flags)
                .arg("--out")
                .arg(&out),
        );
        vkvol::frame::Frame::load_png(&out).unwrap()
    };
    let plain = render("plain.png", &[]);
    assert_eq!((plain.width, plain.height), (20, 12));
    let turned = render("turned.png", &["--azimuth", "90", "--elevation", "-20"]);
    let near = render("near.png", &["--zoom", "2"]);
    assert!(plain != turned, "--azimuth/--elevation changed nothing");
    assert!(plain != near, "--zoom changed nothing");
    let err = fails(vkvol().args(["render", "--reference", "--elevation", "89"]));
    assert!(
        err.contains("--elevation") && err.contains("up axis"),
        "{err}"
    );
    let err = fails(vkvol().args(["render", "--reference", "--zoom", "-1"]));
    assert!(err.contains("--zoom"), "{err}");
}

#[test]
fn animations_and_output_formats() {
    use image::AnimationDecoder;
    let d = dir("anim");
    let gif = d.join("spin.gif");
    let (_, err) = succeeds(
        vkvol()
            .args([
                "render",
                "--reference",
                "--size",
                "16x16",
                "--turntable",
                "3",
            ])
            .arg("--out")
            .arg(&gif),
    );
    assert!(err.contains("3/3"), "no progress: {err}");
    let file = std::io::BufReader::new(std::fs::File::open(&gif).unwrap());
    let frames = image::codecs::gif::GifDecoder::new(file)
        .unwrap()
        .into_frames()
        .collect_frames()
        .unwrap();
    assert_eq!(frames.len(), 3);
    // 120 degrees apart (the default scene looks the same every 90 degrees).
    assert!(
        frames[0].buffer() != frames[1].buffer(),
        "the turntable did not turn"
    );
    std::fs::create_dir_all(d.join("frames")).unwrap();
    succeeds(
        vkvol()
            .args([
                "render",
                "--reference",
                "--size",
                "8x8",
                "--sweep-clip",
                "3",
            ])
            .arg("--out")
            .arg(d.join("frames/%03d.png")),
    );
    assert_eq!(names(&d.join("frames")), ["000.png", "001.png", "002.png"]);

    // 16-bit PNG with the sRGB chunk; linear gives gAMA; EXR float; transparent alpha.
    let p16 = d.join("p16.png");
    succeeds(
        vkvol()
            .args([
                "render",
                "--reference",
                "--size",
                "8x8",
                "--bits",
                "16",
                "--out",
            ])
            .arg(&p16),
    );
    let img = image::open(&p16).unwrap();
    assert_eq!(img.color(), image::ColorType::Rgba16);
    let bytes = std::fs::read(&p16).unwrap();
    assert!(bytes.windows(4).any(|w| w == b"sRGB"));
    let lin = d.join("lin.png");
    succeeds(
        vkvol()
            .args([
                "render",
                "--reference",
                "--size",
                "8x8",
                "--color-space",
                "linear",
            ])
            .arg("--out")
            .arg(&lin),
    );
    let bytes = std::fs::read(&lin).unwrap();
    assert!(bytes.windows(4).any(|w| w == b"gAMA"));
    assert!(!bytes.windows(4).any(|w| w == b"sRGB"));
    let exr = d.join("f.exr");
    succeeds(
        vkvol()
            .args(["render", "--reference", "--size", "8x8", "--out"])
            .arg(&exr),
    );
    let img = image::open(&exr).unwrap();
    assert_eq!(img.color(), image::ColorType::Rgba32F);
    let t = d.join("t.png");
    succeeds(
        vkvol()
            .args([
                "render",
                "--reference",
                "--size",
                "16x16",
                "--transparent",
                "--out",
            ])
            .arg(&t),
    );
    let img = image::open(&t).unwrap().to_rgba8();
    assert_eq!(
        img.get_pixel(0, 0)[3],
        0,
        "the corner is background: transparent"
    );
    assert!(img.pixels().any(|p| p[3] > 0));
    let err = fails(
        vkvol()
            .args(["render", "--bits", "16", "--out"])
            .arg(d.join("x.exr")),
    );
    assert!(err.contains("--bits 16"), "{err}");
}

#[test]
fn gpu_render_of_a_volume_and_a_turntable_with_one_upload() {
    if common::gpu_skipped() {
        return;
    }
    let d = dir("gpu");
    let vol = small_volume(&d);
    let (out, _) = succeeds(
        vkvol()
            .args(["--validate", "render", "--size", "24x24"])
            .arg(&vol)
            .args(["--turntable", "3", "--out"])
            .arg(d.join("spin.gif")),
    );
    assert!(out.contains("3 frames"), "{out}");
    let (out, _) = succeeds(
        vkvol()
            .args(["--validate", "render", "--size", "24x24", "--bits", "16"])
            .arg(&vol)
            .arg("--out")
            .arg(d.join("v16.png")),
    );
    assert!(out.contains("wrote"), "{out}");
}

/// True when an X display is there (the viewer needs one); holds a connection to it for the
/// rest of the run, so the server does not reset between viewer processes.
fn display() -> bool {
    if std::env::var_os("DISPLAY").is_none_or(|d| d.is_empty())
        || std::env::var("VKVOL_SKIP_VIEWER").is_ok_and(|v| v == "1")
    {
        eprintln!("skipping viewer newcomer test: no DISPLAY (run under xvfb-run -a)");
        return false;
    }
    static HOLD: std::sync::OnceLock<Option<x11rb::rust_connection::RustConnection>> =
        std::sync::OnceLock::new();
    HOLD.get_or_init(|| {
        x11rb::rust_connection::RustConnection::connect(None)
            .ok()
            .map(|c| c.0)
    })
    .is_some()
}

#[test]
fn the_viewer_docks_its_panel_beside_the_render() {
    if common::gpu_skipped() || !display() {
        return;
    }
    let d = dir("viewer");
    let scene = small_scene(&d, "v.json", "");
    std::fs::write(
        &scene,
        r#"{"volume": {"synthetic": {"kind": "marschner_lobb", "n": 24}},
            "camera": {"width": 160, "height": 120}}"#,
    )
    .unwrap();
    let view = |name: &str, inputs: &[&str]| {
        let (shot, window) = (
            d.join(format!("{name}.png")),
            d.join(format!("{name}-w.png")),
        );
        let mut cmd = vkvol();
        cmd.arg("view").arg(&scene).args(["--frames", "2"]);
        for i in inputs {
            cmd.args(["--input", i]);
        }
        succeeds(
            cmd.arg("--screenshot")
                .arg(&shot)
                .arg("--screenshot-window")
                .arg(&window),
        );
        (
            vkvol::frame::Frame::load_png(&shot).unwrap(),
            vkvol::frame::Frame::load_png(&window).unwrap(),
        )
    };
    // The window opens with room for the panel: the render keeps the scene's size.
    let (shot, window) = view("open", &[]);
    assert_eq!((shot.width, shot.height), (160, 120));
    let panel = window.width - 160;
    assert!(
        panel > 100 && window.height == 120,
        "{}x{}",
        window.width,
        window.height
    );
    // The render area is the window right of the panel, shown 1:1.
    for y in [10, 60, 110] {
        for x in [5, 80, 150] {
            let (a, b) = (shot.at(x, y), window.at(panel + x, y));
            assert!(
                (0..3).all(|c| (a[c] - b[c]).abs() <= 1.0 / 255.0 + 1e-6),
                "pixel {x},{y}: {a:?} vs {b:?}"
            );
        }
    }
    // A wide window: the camera's size (so its aspect) follows the area beside the panel.
    let (shot, window) = view("wide", &["resize 1000 560"]);
    assert_eq!((window.width, window.height), (1000, 560));
    assert_eq!((shot.width, shot.height), (1000 - panel, 560));
    // Hidden panel: the render takes the whole window.
    let (shot, _) = view("hidden", &["resize 1000 560", "key h"]);
    assert_eq!((shot.width, shot.height), (1000, 560));
}
