//! Scripted input for tests and demos: one command per line (`#` starts a comment).
//!
//! | command | effect |
//! | --- | --- |
//! | `drag X0 Y0 X1 Y1 [left\|right\|middle]` | press at (X0, Y0), move to (X1, Y1), release |
//! | `wheel N` | N wheel steps (positive zooms in) |
//! | `key K` | a key press: `r` reset camera, `i` isosurface on/off, `m` MIP on/off, `h` overlay |
//! | `resize W H` | ask for a W x H window and wait until it has that size |
//! | `frames N` | present N frames |
//! | `still` | waits until the view stops moving (no drag, and the wheel's settle time has passed), then presents one frame: a still frame at full scale, however long the frames before took |
//! | `screenshot FILE` | write the storage image (what `vkvol render` gives) as PNG |
//! | `save FILE` | save the current scene as JSON |
//! | `open FILE` | open a volume or scene, and wait until it is loaded |
//! | `minimize` | the window as minimized: asks the window manager to iconify it and feeds the event loop's `Resized(0x0)` path (see below); `frames N` then counts draws that draw nothing |
//! | `restore` | undoes `minimize`: the window's real size through the same path |
//! | `tf I D A` | moves point I of a piecewise linear transfer function to density D and opacity A, as the editor's drag does (the ends stay at 0 and 1, inner points between their neighbours) |
//! | `samples FILE` | appends the samples the shown image took (over all pixels) to FILE as a line, drawing it once more with per-pixel counts when its frame stored none (the viewer's frames count only once the image settles) |
//! | `refine-cap N` | progressive refinement (`--refine`) settles after at most N frames |
//! | `settle` | waits until progressive refinement has settled (at most 120 s) |
//! | `refine-status FILE` | appends a JSON line to FILE: frames accumulated, whether settled, the last change, frames presented |
//! | `estimate FILE` | waits (at most 120 s) for the settled view's error estimate and appends it to FILE as a JSON line: RMSE and p99 in 1/255, the fitted order |
//! | `stats FILE [LABEL]` | appends a JSON line to FILE: frames so far, RSS, the device memory and the census of live Vulkan objects ([`crate::vk::census`]); after the device is gone at exit, a last line labelled `exit` goes to the last FILE named |
//!
//! `minimize` does not wait for the window manager: under Xvfb without one, an iconify request
//! never arrives, and X11 reports no 0x0 size for an iconified window anyway (that is what
//! Windows does). So the script marks the window zero-sized itself, through the handler that a
//! real `Resized(0x0)` takes, until `restore` or the next real resize.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::vk::census::{self, Census, DeviceMemory};

/// Which button a scripted drag holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DragButton {
    /// Orbit.
    Left,
    /// Pan.
    Right,
    /// Pan.
    Middle,
}

/// One scripted input event.
#[derive(Clone, Debug, PartialEq)]
pub enum Command {
    /// Press, move, release.
    Drag {
        /// Press position (window pixels).
        from: (f64, f64),
        /// Release position.
        to: (f64, f64),
        /// The button held.
        button: DragButton,
    },
    /// Wheel steps; positive zooms in.
    Wheel(f64),
    /// A key press, by its character.
    Key(char),
    /// A window size to ask for.
    Resize(u32, u32),
    /// Frames to present.
    Frames(u32),
    /// Wait until the view stops moving, then present a frame.
    Still,
    /// Write the storage image here.
    Screenshot(PathBuf),
    /// Save the scene here.
    Save(PathBuf),
    /// Open this volume or scene.
    Open(PathBuf),
    /// Treat the window as minimized (zero-sized).
    Minimize,
    /// Back to the window's real size.
    Restore,
    /// Move a transfer-function point.
    TfPoint {
        /// The point's index.
        index: usize,
        /// Its new density (clamped between its neighbours).
        d: f64,
        /// Its new opacity.
        alpha: f64,
    },
    /// Append a stats line to this file, with this label.
    Stats(PathBuf, String),
    /// Append the shown image's sample count to this file.
    Samples(PathBuf),
    /// Cap progressive refinement at this many frames.
    RefineCap(u32),
    /// Wait until progressive refinement has settled.
    Settle,
    /// Append the refinement's state to this file.
    RefineStatus(PathBuf),
    /// Wait for the settled view's error estimate and append it to this file.
    Estimate(PathBuf),
}

/// One `stats` line (JSON): what a soak compares over time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// The script's label (`exit` for the line written after the device is gone).
    pub label: String,
    /// Frames presented so far.
    pub presented: u64,
    /// Draws that drew nothing because the window was zero-sized.
    pub skipped: u64,
    /// Resident set size, bytes (`VmRSS` of `/proc/self/status`; 0 where there is none).
    pub rss_bytes: u64,
    /// Validation messages reported so far (0 without `--validate`).
    pub validation_messages: u64,
    /// What the allocator holds from the driver (`None` once the device is gone).
    pub device_memory: Option<DeviceMemory>,
    /// Live Vulkan objects.
    pub census: Census,
}

impl Stats {
    /// The line for `label` now.
    pub fn now(
        label: &str,
        (presented, skipped): (u64, u64),
        device: Option<&crate::vk::Device>,
    ) -> Stats {
        Stats {
            label: label.to_string(),
            presented,
            skipped,
            rss_bytes: rss_bytes(),
            validation_messages: device.map_or(0, |d| d.validation_log().len() as u64),
            device_memory: device.map(census::device_memory),
            census: census::snapshot(),
        }
    }

    /// Appends the line to `path`.
    ///
    /// # Errors
    /// [`Error::Io`].
    pub fn append(&self, path: &Path) -> Result<()> {
        let line = serde_json::to_string(self).map_err(|e| Error::Viewer(e.to_string()))?;
        append_line(path, &line)
    }
}

/// Appends `line` and a newline to the file at `path` (created if missing).
///
/// # Errors
/// [`Error::Io`].
pub fn append_line(path: &Path, line: &str) -> Result<()> {
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| Error::io(path, e))?;
    file.write_all(format!("{line}\n").as_bytes())
        .map_err(|e| Error::io(path, e))
}

/// This process's resident set size in bytes: `VmRSS` from `/proc/self/status` (the same
/// counter as the second field of `/proc/self/statm`, already in bytes, so no page size is
/// needed); 0 where the file does not exist.
pub fn rss_bytes() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}

fn bad(line_no: usize, line: &str, why: &str) -> Error {
    Error::Viewer(format!("script line {line_no} `{line}`: {why}"))
}

/// Parses one line; `None` for blank and comment lines.
///
/// # Errors
/// [`Error::Viewer`] naming the line and what is wrong with it.
pub fn parse_line(line_no: usize, line: &str) -> Result<Option<Command>> {
    let text = line.split('#').next().unwrap_or("").trim();
    let words: Vec<&str> = text.split_whitespace().collect();
    let Some((&verb, args)) = words.split_first() else {
        return Ok(None);
    };
    let number = |i: usize| -> Result<f64> {
        let w = args
            .get(i)
            .ok_or_else(|| bad(line_no, line, "missing a number"))?;
        w.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| bad(line_no, line, &format!("`{w}` is not a number")))
    };
    let count = |i: usize, lo: u32, hi: u32| -> Result<u32> {
        let v = number(i)?;
        if v.fract() != 0.0 || v < f64::from(lo) || v > f64::from(hi) {
            return Err(bad(
                line_no,
                line,
                &format!("{v} is not a whole number in [{lo}, {hi}]"),
            ));
        }
        Ok(v as u32)
    };
    let path = || -> Result<PathBuf> {
        match args {
            [p] => Ok(PathBuf::from(p)),
            _ => Err(bad(line_no, line, "expects one file name")),
        }
    };
    let command = match verb {
        "drag" => {
            let button = match args.get(4).copied() {
                None | Some("left") => DragButton::Left,
                Some("right") => DragButton::Right,
                Some("middle") => DragButton::Middle,
                Some(other) => {
                    return Err(bad(
                        line_no,
                        line,
                        &format!("button `{other}` is not left, right or middle"),
                    ));
                }
            };
            Command::Drag {
                from: (number(0)?, number(1)?),
                to: (number(2)?, number(3)?),
                button,
            }
        }
        "wheel" => Command::Wheel(number(0)?),
        "key" => match args {
            [k] if k.chars().count() == 1 => {
                Command::Key(k.chars().next().unwrap_or(' ').to_ascii_lowercase())
            }
            _ => return Err(bad(line_no, line, "expects one character, e.g. `key r`")),
        },
        "resize" => Command::Resize(count(0, 1, 8192)?, count(1, 1, 8192)?),
        "frames" => Command::Frames(count(0, 0, 100_000)?),
        "screenshot" => Command::Screenshot(path()?),
        "save" => Command::Save(path()?),
        "open" => Command::Open(path()?),
        "samples" => Command::Samples(path()?),
        "refine-cap" => Command::RefineCap(count(0, 1, super::refine::MAX_FRAMES)?),
        "settle" if !args.is_empty() => {
            return Err(bad(line_no, line, "takes no arguments"));
        }
        "settle" => Command::Settle,
        "refine-status" => Command::RefineStatus(path()?),
        "estimate" => Command::Estimate(path()?),
        "minimize" | "restore" | "still" if !args.is_empty() => {
            return Err(bad(line_no, line, "takes no arguments"));
        }
        "minimize" => Command::Minimize,
        "restore" => Command::Restore,
        "still" => Command::Still,
        "tf" => {
            if args.len() != 3 {
                return Err(bad(line_no, line, "expects `tf INDEX DENSITY OPACITY`"));
            }
            let (d, alpha) = (number(1)?, number(2)?);
            if !(0.0..=1.0).contains(&d) || !(0.0..=1.0).contains(&alpha) {
                return Err(bad(line_no, line, "density and opacity must be in [0, 1]"));
            }
            Command::TfPoint {
                index: count(0, 0, 1023)? as usize,
                d,
                alpha,
            }
        }
        "stats" => match args {
            [p] => Command::Stats(PathBuf::from(p), String::new()),
            [p, label] => Command::Stats(PathBuf::from(p), (*label).to_string()),
            _ => return Err(bad(line_no, line, "expects `stats FILE [LABEL]`")),
        },
        other => {
            return Err(bad(
                line_no,
                line,
                &format!(
                    "unknown command `{other}` (drag, wheel, key, resize, frames, still, \
                     screenshot, save, open, minimize, restore, tf, stats)"
                ),
            ));
        }
    };
    Ok(Some(command))
}

/// Parses every line of `text` (a script file, or `--input` arguments joined by newlines).
///
/// # Errors
/// The first bad line, as [`parse_line`].
pub fn parse(text: &str) -> Result<Vec<Command>> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if let Some(c) = parse_line(i + 1, line)? {
            out.push(c);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_command() {
        let script = "# a test\ndrag 100 100 150 120\ndrag 1 2 3 4 right\nwheel -1.5\nkey I\n\
                      resize 400 300\nframes 5 # trailing comment\nscreenshot a.png\nsave s.json\n\
                      open v.pvm\n\nminimize\nrestore\ntf 2 0.4 0.25\nstats s.jsonl warm\nstats s.jsonl\nsamples n.txt\n";
        let c = parse(script).unwrap();
        assert_eq!(c.len(), 15);
        assert_eq!(
            c[0],
            Command::Drag {
                from: (100.0, 100.0),
                to: (150.0, 120.0),
                button: DragButton::Left
            }
        );
        assert!(matches!(
            c[1],
            Command::Drag {
                button: DragButton::Right,
                ..
            }
        ));
        assert_eq!(c[2], Command::Wheel(-1.5));
        assert_eq!(c[3], Command::Key('i'));
        assert_eq!(c[4], Command::Resize(400, 300));
        assert_eq!(c[5], Command::Frames(5));
        assert_eq!(c[9], Command::Minimize);
        assert_eq!(c[10], Command::Restore);
        assert_eq!(
            c[11],
            Command::TfPoint {
                index: 2,
                d: 0.4,
                alpha: 0.25
            }
        );
        assert_eq!(c[12], Command::Stats("s.jsonl".into(), "warm".into()));
        assert_eq!(c[13], Command::Stats("s.jsonl".into(), String::new()));
        assert_eq!(c[14], Command::Samples("n.txt".into()));
    }

    #[test]
    fn errors_name_the_line() {
        for (text, needle) in [
            ("frames 5\nwheel x", "line 2"),
            ("jump 1", "unknown command"),
            ("resize 0 10", "[1, 8192]"),
            ("drag 1 2 3", "missing a number"),
            ("key ab", "one character"),
            ("frames 2.5", "whole number"),
            ("wheel inf", "not a number"),
            ("minimize now", "no arguments"),
            ("tf 1 0.5", "tf INDEX"),
            ("tf 1 1.5 0.2", "[0, 1]"),
            ("tf -1 0.5 0.2", "whole number"),
            ("stats", "stats FILE"),
        ] {
            let e = parse(text).unwrap_err().to_string();
            assert!(e.contains(needle), "{text}: {e}");
        }
    }
}
