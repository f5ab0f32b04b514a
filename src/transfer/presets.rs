//! Transfer-function presets by name, read from the data file `presets.json` beside this file
//! (embedded at build time, so the binary needs no files). Used by `vkvol render --tf NAME`,
//! `--list-tf`, the scene form `"transfer_function": {"preset": "ct-bone"}` and the viewer's
//! preset buttons. No Vulkan.

use std::sync::OnceLock;

use serde::Deserialize;

use super::{Interval, Point, TransferFunction};

/// The data file, embedded.
const PRESETS_JSON: &str = include_str!("presets.json");

/// One named preset.
#[derive(Clone, Debug, PartialEq)]
pub struct Preset {
    /// The name used on the command line and in scenes (`ct-bone`).
    pub name: String,
    /// One line on what it shows.
    pub description: String,
    /// The transfer function.
    pub tf: TransferFunction,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[allow(dead_code)] // documentation inside the data file
    about: String,
    presets: Vec<Entry>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Entry {
    name: String,
    description: String,
    #[serde(default)]
    points: Option<Vec<Point>>,
    #[serde(default)]
    intervals: Option<Vec<Interval>>,
}

/// Parses the data file; an entry needs exactly one of `points` and `intervals` and must
/// validate. A unit test checks the embedded file, so at run time this cannot fail.
fn parse(text: &str) -> Result<Vec<Preset>, String> {
    let file: File = serde_json::from_str(text).map_err(|e| e.to_string())?;
    file.presets
        .into_iter()
        .map(|e| {
            let tf = match (e.points, e.intervals) {
                (Some(p), None) => TransferFunction::Points(p),
                (None, Some(i)) => TransferFunction::Intervals(i),
                _ => return Err(format!("preset `{}`: give points or intervals", e.name)),
            };
            tf.validate()
                .map_err(|err| format!("preset `{}`: {err}", e.name))?;
            Ok(Preset {
                name: e.name,
                description: e.description,
                tf,
            })
        })
        .collect()
}

/// Every preset, in the data file's order.
pub fn all() -> &'static [Preset] {
    static PRESETS: OnceLock<Vec<Preset>> = OnceLock::new();
    PRESETS.get_or_init(|| parse(PRESETS_JSON).unwrap_or_default())
}

/// The preset called `name` (case-insensitive; `_` and spaces count as `-`).
pub fn find(name: &str) -> Option<&'static Preset> {
    let key = |s: &str| s.trim().to_ascii_lowercase().replace(['_', ' '], "-");
    let wanted = key(name);
    all().iter().find(|p| key(&p.name) == wanted)
}

/// The preset names, comma-separated (for error messages).
pub fn names() -> String {
    all()
        .iter()
        .map(|p| p.name.as_str())
        .collect::<Vec<_>>()
        .join(", ")
}

/// The transfer function of preset `name`, or a message naming the known ones.
///
/// # Errors
/// A one-line message when no preset has that name.
pub fn lookup(name: &str) -> Result<TransferFunction, String> {
    find(name).map(|p| p.tf.clone()).ok_or_else(|| {
        format!(
            "no transfer-function preset `{name}`: use one of {}",
            names()
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_data_file_parses_and_every_preset_validates() {
        let presets = parse(PRESETS_JSON).unwrap();
        assert!(presets.len() >= 8);
        for name in [
            "ramp",
            "banded",
            "skin-and-bone",
            "ct-bone",
            "ct-soft-tissue",
            "mri-brain",
            "lab-intervals",
        ] {
            assert!(find(name).is_some(), "{name}");
        }
        assert_eq!(find("ramp").unwrap().tf, TransferFunction::default());
        assert_eq!(
            find("banded").unwrap().tf,
            TransferFunction::default_banded()
        );
        assert!(find("CT_Bone").is_some());
        let e = lookup("nosuch").unwrap_err();
        assert!(e.contains("ct-bone"), "{e}");
    }
}
