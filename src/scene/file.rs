//! Scene files on disk: JSON errors as `file:line:column` with the dotted key, and volume
//! paths made relative to where a scene is saved. No Vulkan.

use std::path::{Path, PathBuf};

use super::Scene;
use crate::error::{Error, Result};

impl Scene {
    /// Writes the scene as JSON to `path` with its volume path rewritten to resolve from
    /// `path`'s folder (relative when both share a folder below the root, else absolute). Written to a temporary
    /// name beside `path` and renamed, so a failure leaves no partial file.
    ///
    /// # Errors
    /// [`Error::Io`] when the folder does not exist or the file cannot be written.
    pub fn save(&self, path: &Path) -> Result<()> {
        crate::output::write_atomically(path, self.json_for(path)?.as_bytes())
    }

    /// The JSON [`Scene::save`] writes to `path`.
    ///
    /// # Errors
    /// [`Error::Io`] when a path cannot be made absolute.
    pub fn json_for(&self, path: &Path) -> Result<String> {
        let mut scene = self.clone();
        if let Some(volume) = self.volume_path() {
            let volume = absolute_clean(&volume)?;
            let dir = absolute_clean(path.parent().unwrap_or(Path::new(".")))?;
            scene.volume.path = Some(relative_to(&volume, &dir).unwrap_or(volume));
        }
        Ok(scene.to_json())
    }
}

/// A serde_json error as [`Error::SceneFile`]: the position once, as `file:line:column`.
pub(super) fn json_error(name: &Path, text: &str, e: &serde_json::Error) -> Error {
    let text_of_error = e.to_string();
    let suffix = format!(" at line {} column {}", e.line(), e.column());
    let message = text_of_error
        .strip_suffix(&suffix)
        .unwrap_or(&text_of_error);
    // serde names an unknown field but not where it is: add the dotted key.
    let reason = match key_at(text, e.line(), e.column()) {
        Some(key) if e.classify() == serde_json::error::Category::Data => {
            format!("`{key}`: {message}")
        }
        _ => message.to_string(),
    };
    Error::SceneFile {
        path: name.to_path_buf(),
        line: e.line(),
        column: e.column(),
        reason,
    }
}

/// `path` made absolute, with `.` and `..` removed lexically.
pub(super) fn absolute_clean(path: &Path) -> Result<PathBuf> {
    let absolute = std::path::absolute(path).map_err(|e| Error::io(path, e))?;
    let mut out = PathBuf::new();
    for part in absolute.components() {
        match part {
            std::path::Component::CurDir => {}
            std::path::Component::ParentDir => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    Ok(out)
}

/// `path` relative to the folder `dir` (both absolute and clean); `None` when they share
/// nothing below the root (another drive, or only `/`).
pub(super) fn relative_to(path: &Path, dir: &Path) -> Option<PathBuf> {
    let a: Vec<_> = path.components().collect();
    let b: Vec<_> = dir.components().collect();
    let common = a.iter().zip(&b).take_while(|(x, y)| x == y).count();
    // Sharing only the root (`/`): an absolute path says more than `../../..`.
    if common <= 1 {
        return None;
    }
    let mut out = PathBuf::new();
    for _ in common..b.len() {
        out.push("..");
    }
    for part in &a[common..] {
        out.push(part);
    }
    Some(out)
}

/// The dotted key (`render.stepp`, `transfer_function.points[2]`) of the value or key that
/// ends at `line`:`column` (1-based, as serde_json reports) in `text`, by a small scan of the
/// JSON's nesting. `None` at the top level or when the text ends first.
pub(super) fn key_at(text: &str, line: usize, column: usize) -> Option<String> {
    // Where the error points: serde_json's column counts bytes of that line.
    let mut offset = 0;
    for (i, l) in text.split_inclusive('\n').enumerate() {
        if i + 1 == line {
            offset += column.min(l.len());
            break;
        }
        offset += l.len();
    }
    let bytes = &text.as_bytes()[..offset.min(text.len())];
    // One frame per open object (the last key seen) or array (the element index).
    enum Frame {
        Object(Option<String>),
        Array(usize),
    }
    let mut stack: Vec<Frame> = Vec::new();
    let mut i = 0;
    let mut last_string: Option<String> = None;
    while i < bytes.len() {
        match bytes[i] {
            b'"' => {
                let start = i + 1;
                i += 1;
                while i < bytes.len() && bytes[i] != b'"' {
                    i += if bytes[i] == b'\\' { 2 } else { 1 };
                }
                let end = i.min(bytes.len());
                last_string = Some(String::from_utf8_lossy(&bytes[start..end]).into_owned());
                if end == bytes.len() {
                    // The error is inside this string (an unknown key): it is the key.
                    if let Some(Frame::Object(key)) = stack.last_mut() {
                        *key = last_string.take();
                    }
                }
            }
            b':' => {
                if let Some(Frame::Object(key)) = stack.last_mut() {
                    *key = last_string.take();
                }
            }
            b'{' => stack.push(Frame::Object(None)),
            b'[' => stack.push(Frame::Array(0)),
            b'}' | b']' => {
                stack.pop();
            }
            b',' => match stack.last_mut() {
                Some(Frame::Array(n)) => *n += 1,
                Some(Frame::Object(key)) => *key = None,
                None => {}
            },
            _ => {}
        }
        i += 1;
    }
    // A string that ends just before the error and took no `:` yet is a key (serde_json
    // reports an unknown field right after it).
    if let (Some(key), Some(Frame::Object(slot @ None))) = (last_string, stack.last_mut()) {
        *slot = Some(key);
    }
    let mut out = String::new();
    for frame in &stack {
        match frame {
            Frame::Object(Some(key)) => {
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(key);
            }
            Frame::Object(None) => {}
            Frame::Array(n) => out.push_str(&format!("[{n}]")),
        }
    }
    (!out.is_empty()).then_some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_key_under_an_error() {
        let text = "{\n  \"render\": { \"mode\": \"dvr\", \"stepp\": 0.01 }\n}";
        // serde_json reports unknown fields at the end of the key.
        let col = text.lines().nth(1).unwrap().find("stepp").unwrap() + 6;
        assert_eq!(key_at(text, 2, col).as_deref(), Some("render.stepp"));
        let text =
            r#"{"transfer_function": {"points": [{"d": 0, "rgba": [0,0,0,0]}, {"d": "x"}]}}"#;
        let col = text.find("\"x\"").unwrap() + 3;
        assert_eq!(
            key_at(text, 1, col).as_deref(),
            Some("transfer_function.points[1].d")
        );
        assert_eq!(key_at("{}", 1, 1), None);
    }

    #[test]
    fn relative_paths_climb_to_the_common_folder() {
        let p = relative_to(Path::new("/a/b/v.pvm"), Path::new("/a/c/d")).unwrap();
        assert_eq!(p, PathBuf::from("../../b/v.pvm"));
        assert_eq!(relative_to(Path::new("/a/v.pvm"), Path::new("/b")), None);
    }
}
