//! What the viewer tests share (`tests/viewer.rs`, `tests/viewer_refine.rs`): the display they
//! need, held open for the whole run, a folder per test with the viewer scene in it, and the
//! `vkvol` binary run with its output shown.
//!
//! # One X connection held for the whole run
//!
//! An X server started without `-noreset` (Xvfb as `xvfb-run` starts it, and most display
//! servers' defaults) *resets* when its last client disconnects, and a client whose connection
//! arrives while the reset is under way is dropped: `XOpenDisplay` fails and winit reports
//! "Failed to open connection to X server". The tests run in parallel threads, each spawning
//! short-lived `vkvol view` processes, so "the last client just left" and "another one is
//! connecting" overlap now and then (6 failed runs in 30 before this fix, 0 in 30 after; a
//! shell loop of three parallel `xdpyinfo` clients against a plain Xvfb loses 5-9 of 180
//! connections, none with `-noreset` or with one long-lived client; see docs/testing.md).
//! [`have_display`] therefore opens one connection before the first test starts a viewer and
//! keeps it until the test process exits: the server always has a client, so it never resets
//! under the tests.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use vkvol::frame::Frame;

/// True when the tests should run; panics with how to run them when there is no display.
pub fn have_display() -> bool {
    if std::env::var("VKVOL_SKIP_VIEWER").is_ok_and(|v| v == "1") {
        eprintln!("skipping viewer test: VKVOL_SKIP_VIEWER=1");
        return false;
    }
    let display = std::env::var_os("DISPLAY").is_some_and(|d| !d.is_empty());
    assert!(
        display,
        "the viewer tests need an X display: run them under `xvfb-run -a` (`cargo suite` does), \
         or set VKVOL_SKIP_VIEWER=1 to skip them"
    );
    hold_the_display();
    true
}

/// Opens the connection that keeps the X server from resetting (module docs) on the first call;
/// later calls wait for that one. It lives in a static, so it closes when the process exits.
fn hold_the_display() {
    static KEEPER: OnceLock<x11rb::rust_connection::RustConnection> = OnceLock::new();
    KEEPER.get_or_init(|| {
        let (conn, _screen) =
            x11rb::rust_connection::RustConnection::connect(None).unwrap_or_else(|e| {
                panic!(
                    "cannot connect to the X display {:?} ({e}); the viewer tests need one",
                    std::env::var("DISPLAY").unwrap_or_default()
                )
            });
        conn
    });
}

/// A fresh folder `group/name` for one test's files, with the viewer scene written in it.
pub fn workdir(group: &str, name: &str) -> (PathBuf, PathBuf) {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(group)
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("test folder");
    let scene = dir.join("scene.json");
    std::fs::write(&scene, super::VIEWER_SCENE).expect("scene file");
    (dir, scene)
}

/// Runs `vkvol ARGS`, printing what it said.
pub fn vkvol(args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_vkvol"))
        .args(args)
        .output()
        .expect("run vkvol");
    eprintln!(
        "vkvol {}\n{}{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs `vkvol ARGS` and fails the test unless it succeeded.
pub fn vkvol_ok(args: &[&str]) -> Output {
    let out = vkvol(args);
    assert!(
        out.status.success(),
        "vkvol {} failed:\n{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

pub fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8 test path")
}

pub fn load(p: &Path) -> Frame {
    Frame::load_png(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}
