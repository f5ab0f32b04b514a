//! The README's first command on a machine without Vulkan (issue 29): `vkvol render` draws with
//! the CPU reference renderer and says so in one line with the command that installs the GPU
//! path; `--device reference` picks it on purpose; `view` says how to get Vulkan.
//!
//! Vulkan is hidden from the child process by pointing the loader's driver lists at nothing
//! (`VK_DRIVER_FILES`, and the older `VK_ICD_FILENAMES`): the loader loads, finds no driver, and
//! `vkCreateInstance` answers `VK_ERROR_INCOMPATIBLE_DRIVER`, as on a machine with
//! `libvulkan1` but no `mesa-vulkan-drivers`. (Without `libvulkan1` at all the loader itself
//! fails to open: that path was checked on a bare Debian chroot, `docs/frontdoor/bare.md`.)

use std::path::PathBuf;
use std::process::Command;

use vkvol::frame::Frame;
use vkvol::scene::Scene;

/// `vkvol` with no Vulkan driver visible.
fn vkvol_without_vulkan() -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_vkvol"));
    let nothing = dir().join("no-such-driver.json");
    cmd.env("VK_DRIVER_FILES", &nothing)
        .env("VK_ICD_FILENAMES", &nothing)
        .env_remove("VKVOL_DEVICE");
    cmd
}

fn dir() -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("no_vulkan");
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The built-in default scene at `size`, from the reference in this process.
fn expected(size: u32) -> Frame {
    let mut scene = Scene::builtin_default();
    scene.camera.width = size;
    scene.camera.height = size;
    let volume = vkvol::load_scene_volume(&scene).unwrap();
    vkvol::reference::render(&scene, &volume)
}

/// Runs `cmd`; (success, stdout, stderr).
fn run(cmd: &mut Command) -> (bool, String, String) {
    let out = cmd.output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn render_without_vulkan_draws_the_reference_image_and_says_so_in_one_line() {
    let out = dir().join("fallback.png");
    let _ = std::fs::remove_file(&out);
    let (ok, stdout, stderr) = run(vkvol_without_vulkan()
        .args(["render", "--size", "64x64", "--out"])
        .arg(&out));
    assert!(ok, "render failed without Vulkan: {stderr}");
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "one line on stderr, got: {stderr:?}");
    let line = lines[0];
    for words in [
        "no Vulkan",
        "CPU reference renderer",
        "apt-get install -y mesa-vulkan-drivers libvulkan1",
    ] {
        assert!(line.contains(words), "`{words}` missing from: {line}");
    }
    assert!(stdout.contains("(CPU reference)"), "{stdout}");
    let got = Frame::load_png(&out).unwrap();
    let want = expected(64);
    // PNG bytes are round(255 v) of the same f64 render: equal to within the rounding.
    let d = vkvol::frame::compare(&got, &want, 0.5 / 255.0 + 1e-6).unwrap();
    assert!(d.max_abs <= 0.5 / 255.0 + 1e-6, "{d}");
    assert!(
        want.pixels.iter().any(|p| p[3] > 0.1),
        "the default scene drew nothing: the comparison would not mean anything"
    );
}

#[test]
fn device_reference_picks_the_cpu_on_purpose_without_a_message() {
    let (a, b) = (dir().join("on-purpose.png"), dir().join("fallback-b.png"));
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_vkvol"));
    let (ok, _, stderr) = run(cmd
        .env_remove("VKVOL_DEVICE")
        .args([
            "--device",
            "reference",
            "render",
            "--size",
            "48x48",
            "--out",
        ])
        .arg(&a));
    assert!(ok && stderr.is_empty(), "{stderr}");
    let (ok, _, stderr) = run(vkvol_without_vulkan()
        .args(["render", "--size", "48x48", "--out"])
        .arg(&b));
    assert!(ok, "{stderr}");
    assert_eq!(
        std::fs::read(&a).unwrap(),
        std::fs::read(&b).unwrap(),
        "--device reference and the fallback are the same renderer"
    );
}

#[test]
fn a_device_named_or_validation_asked_for_is_an_error_not_a_fallback() {
    let out = dir().join("named.png");
    for flags in [&["--device", "llvmpipe"][..], &["--validate"][..]] {
        let (ok, _, stderr) = run(vkvol_without_vulkan()
            .args(flags)
            .args(["render", "--size", "16x16", "--out"])
            .arg(&out));
        assert!(
            !ok,
            "{flags:?}: a user who named the GPU path gets an error"
        );
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
        assert!(stderr.starts_with("vkvol: error:"), "{stderr}");
    }
}

#[test]
fn view_without_vulkan_says_how_to_get_it() {
    let (ok, _, stderr) = run(vkvol_without_vulkan().args(["--device", "reference", "view"]));
    assert!(!ok);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.contains("the viewer needs Vulkan"), "{stderr}");
    if std::env::var_os("DISPLAY").is_none() {
        eprintln!("view without a driver: skipped, no DISPLAY (the viewer checks it first)");
        return;
    }
    let (ok, _, stderr) = run(vkvol_without_vulkan().args(["view", "--frames", "1"]));
    assert!(!ok);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("the viewer needs Vulkan")
            && stderr.contains("apt-get install -y mesa-vulkan-drivers libvulkan1"),
        "{stderr}"
    );
}
