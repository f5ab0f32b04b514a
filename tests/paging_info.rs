//! `vkvol info VOLUME` on the pyramid (issue 26): the levels, whether and why the volume would
//! be paged under the budgets (flags and environment), and a volume that must be paged is
//! described from its header without being loaded. Runs the binary without a GPU, but for the
//! pool the GPU budget holds on the device.

mod common;

use std::path::PathBuf;
use std::process::{Command, Output};

use vkvol::volume::formats;
use vkvol::volume::synthetic::{self, FieldKind};

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vkvol-paging-info-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn info(args: &[&str], env: &[(&str, &str)]) -> (Output, String) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_vkvol"));
    cmd.arg("info").args(args).arg("--no-gpu");
    cmd.env_remove("VKVOL_GPU_BUDGET_MIB")
        .env_remove("VKVOL_HOST_BUDGET_MIB");
    for (k, v) in env {
        cmd.env(k, v);
    }
    let out = cmd.output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out, text)
}

/// With a device, the pool the GPU budget holds for the pyramid, in the device's pool layout,
/// or the error saying what it would take.
#[test]
fn info_sizes_the_pool_on_the_device() {
    if common::gpu_skipped() {
        return;
    }
    let dir = temp_dir("pool");
    let path = dir.join("v.nrrd");
    // 16-bit, 4 x 3 x 2 bricks at level 0, 2 x 2 x 1 at level 1, 1 at level 2: 29.
    let v = synthetic::generate(FieldKind::Sphere, [128, 96, 40], [1.0; 3]).unwrap();
    formats::save(&v, &path).unwrap();
    let run = |mib: &str| {
        let out = Command::new(env!("CARGO_BIN_EXE_vkvol"))
            .args(["info", path.to_str().unwrap(), "--gpu-budget", mib])
            .env_remove("VKVOL_GPU_BUDGET_MIB")
            .output()
            .unwrap();
        assert!(out.status.success(), "{out:?}");
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let text = run("64");
    assert!(
        text.contains("pool:      29 slots of 36³") && text.contains("(all of them)"),
        "{text}"
    );
    let text = run("1");
    assert!(
        text.contains("pool:      GPU memory allocation failed") && text.contains("give at least"),
        "{text}"
    );
}

#[test]
fn info_shows_the_pyramid_and_the_paging_decision() {
    let dir = temp_dir("decide");
    let path = dir.join("v.nrrd");
    let v = synthetic::generate(FieldKind::Sphere, [128, 96, 40], [1.0; 3]).unwrap();
    formats::save(&v, &path).unwrap();
    let p = path.to_str().unwrap();
    let (out, text) = info(&[p], &[]);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("pyramid:   3 levels, 16-bit"), "{text}");
    let line = |key: &str| {
        text.lines()
            .find(|l| l.contains(key))
            .unwrap_or("")
            .to_string()
    };
    assert!(
        line("level 1:").contains("64x48x20  120.0 KiB  built and cached"),
        "{text}"
    );
    assert!(line("level 2:").contains("32x24x10"), "{text}");
    assert!(text.contains("paged:     no"), "{text}");
    assert!(
        text.contains("histogram:"),
        "a volume that fits is described in full: {text}"
    );
    // 960 KiB over a 1 MiB-per-unit budget cannot be made; 2 MiB of a wider one can.
    let (out, text) = info(&[p, "--host-budget", "1"], &[]);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("paged:     no"), "{text}");
    let big = dir.join("big.nrrd");
    formats::save(
        &synthetic::generate(FieldKind::Sphere, [128; 3], [1.0; 3]).unwrap(),
        &big,
    )
    .unwrap();
    let b = big.to_str().unwrap();
    let cache = dir.join("cache");
    let (out, text) = info(
        &[b, "--cache-dir", cache.to_str().unwrap()],
        &[("VKVOL_HOST_BUDGET_MIB", "2")],
    );
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("paged:     yes: its 4.0 MiB are over the host budget 2.0 MiB"),
        "{text}"
    );
    assert!(
        text.contains("not loaded") && !text.contains("histogram:"),
        "{text}"
    );
    assert!(
        text.contains(&format!("{}", cache.join("pyramid").display())),
        "{text}"
    );
    // Flags win over the environment.
    let (_, text) = info(
        &[b, "--host-budget", "8"],
        &[("VKVOL_HOST_BUDGET_MIB", "2")],
    );
    assert!(text.contains("paged:     no"), "{text}");
    let (_, text) = info(&[b, "--gpu-budget", "3"], &[]);
    assert!(text.contains("over the GPU budget 3.0 MiB"), "{text}");
}

#[test]
fn info_refuses_bad_budgets_and_short_files() {
    let dir = temp_dir("bad");
    let path = dir.join("v.nrrd");
    formats::save(
        &synthetic::generate(FieldKind::Sphere, [40; 3], [1.0; 3]).unwrap(),
        &path,
    )
    .unwrap();
    let p = path.to_str().unwrap();
    let (out, text) = info(&[p], &[("VKVOL_HOST_BUDGET_MIB", "lots")]);
    assert!(!out.status.success());
    assert!(
        text.contains("VKVOL_HOST_BUDGET_MIB") && text.contains("lots"),
        "{text}"
    );
    let (out, text) = info(&[p, "--gpu-budget", "0"], &[]);
    assert!(
        !out.status.success() && text.contains("--gpu-budget"),
        "{text}"
    );
    // A header promising 32 GiB with no data: refused from its length, nothing read.
    let huge = dir.join("huge.nrrd");
    std::fs::write(
        &huge,
        "NRRD0004\ntype: short\ndimension: 3\nsizes: 4096 4096 1024\nencoding: raw\n\n",
    )
    .unwrap();
    let (out, text) = info(&[huge.to_str().unwrap()], &[]);
    assert!(!out.status.success());
    assert!(
        text.contains("huge.nrrd") && text.contains("truncated"),
        "{text}"
    );
}
