//! Scripted input for tests and demos: one command per line (`#` starts a comment).
//!
//! | command | effect |
//! | --- | --- |
//! | `drag X0 Y0 X1 Y1 [left\|right\|middle]` | press at (X0, Y0), move to (X1, Y1), release |
//! | `wheel N` | N wheel steps (positive zooms in) |
//! | `key K` | a key press: `r` reset camera, `i` isosurface on/off, `m` MIP on/off, `h` overlay |
//! | `resize W H` | ask for a W x H window and wait until it has that size |
//! | `frames N` | present N frames |
//! | `screenshot FILE` | write the storage image (what `vkvol render` gives) as PNG |
//! | `save FILE` | save the current scene as JSON |
//! | `open FILE` | open a volume or scene, and wait until it is loaded |

use std::path::PathBuf;

use crate::error::{Error, Result};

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
    /// Write the storage image here.
    Screenshot(PathBuf),
    /// Save the scene here.
    Save(PathBuf),
    /// Open this volume or scene.
    Open(PathBuf),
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
        other => {
            return Err(bad(
                line_no,
                line,
                &format!(
                    "unknown command `{other}` (drag, wheel, key, resize, frames, screenshot, save, open)"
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
                      open v.pvm\n\n";
        let c = parse(script).unwrap();
        assert_eq!(c.len(), 9);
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
        ] {
            let e = parse(text).unwrap_err().to_string();
            assert!(e.contains(needle), "{text}: {e}");
        }
    }
}
