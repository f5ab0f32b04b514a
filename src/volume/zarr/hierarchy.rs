//! Finding an image in a Zarr hierarchy: a node's metadata (v2 or v3), the series of a
//! `bioformats2raw.layout` root (picked as DICOM series are), the axes mapped to x, y, z, t and
//! c, and the checks that the levels halve as SPEC §8's do and that `t` and `c` are in range.

use serde_json::Value;

use super::chunks::{Axes, Level};
use super::metadata::{self, ArrayMeta, Image, key_error};
use super::store::Store;
use crate::error::{Error, Result};

/// The most metadata bytes read for one document.
const MAX_METADATA: u64 = 16 << 20;
/// The most `bioformats2raw.layout` series probed when `OME` does not list them.
const MAX_SERIES: usize = 4096;

/// Which image and which (t, c) of it: `volume.load.series`, `.t`, `.c`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Pick {
    /// A `bioformats2raw.layout` series: its name or its 1-based number.
    pub series: Option<String>,
    /// The time point (default 0).
    pub t: Option<u32>,
    /// The channel (default 0).
    pub c: Option<u32>,
    /// Start at this multiscales dataset (a path to one array of the image was given).
    pub array: Option<String>,
}

pub(super) fn read_json(store: &dyn Store, key: &str) -> Result<Option<Value>> {
    let Some(bytes) = store.get(key, MAX_METADATA)? else {
        return Ok(None);
    };
    serde_json::from_slice(&bytes)
        .map(Some)
        .map_err(|e| Error::volume(store.name_of(key), format!("not JSON: {e}")))
}

pub(super) fn child(parent: &str, name: &str) -> String {
    let name = name.trim_matches('/');
    if parent.is_empty() {
        name.to_string()
    } else {
        format!("{parent}/{name}")
    }
}

/// A node's metadata: `(zarr_format, attributes, is_array)`, `None` when nothing is there.
pub(super) fn node(store: &dyn Store, key: &str) -> Result<Option<(u8, Value, bool)>> {
    if let Some(v) = read_json(store, &child(key, "zarr.json"))? {
        let attrs = v.get("attributes").cloned().unwrap_or(Value::Null);
        let array = v.get("node_type").and_then(Value::as_str) == Some("array");
        return Ok(Some((3, attrs, array)));
    }
    let attrs = read_json(store, &child(key, ".zattrs"))?;
    let array = store.get(&child(key, ".zarray"), MAX_METADATA)?.is_some();
    let group = attrs.is_some() || store.get(&child(key, ".zgroup"), MAX_METADATA)?.is_some();
    if array || group {
        return Ok(Some((2, attrs.unwrap_or(Value::Null), array)));
    }
    Ok(None)
}

pub(super) fn array_meta(store: &dyn Store, key: &str, format: u8) -> Result<Option<ArrayMeta>> {
    let (file, parse): (_, fn(&Value, &str) -> Result<ArrayMeta>) = if format == 3 {
        (child(key, "zarr.json"), super::metadata_v3::parse_v3_array)
    } else {
        (child(key, ".zarray"), metadata::parse_v2_array)
    };
    match read_json(store, &file)? {
        None => Ok(None),
        Some(v) => parse(&v, &store.name_of(&file)).map(Some),
    }
}

/// The series to open under a `bioformats2raw.layout` root: `(key, index, count)`.
pub(super) fn pick_series(s: &dyn Store, wanted: Option<&str>) -> Result<(String, usize, usize)> {
    let listed = match node(s, "OME")? {
        Some((_, attrs, _)) => metadata::series_list(&attrs),
        None => None,
    };
    let names = match listed {
        Some(l) => l,
        None => {
            let mut names = Vec::new();
            while names.len() < MAX_SERIES && node(s, &names.len().to_string())?.is_some() {
                names.push(names.len().to_string());
            }
            names
        }
    };
    let count = names.len();
    let list = || {
        names
            .iter()
            .enumerate()
            .map(|(i, n)| format!("  {}: {n}", i + 1))
            .collect::<Vec<_>>()
            .join("\n")
    };
    let index = match wanted {
        None if count == 1 => 0,
        None if count == 0 => {
            return Err(Error::volume(
                s.root(),
                "bioformats2raw.layout root without series",
            ));
        }
        None => {
            return Err(Error::volume(
                s.root(),
                format!(
                    "{count} bioformats2raw series; pick one with `--series NAME|N` (in a scene: \
                     `volume.load.series`):\n{}",
                    list()
                ),
            ));
        }
        Some(w) => match names.iter().position(|n| n == w) {
            Some(i) => i,
            None => match w.parse::<usize>() {
                Ok(n) if (1..=count).contains(&n) => n - 1,
                _ => {
                    return Err(Error::volume(
                        s.root(),
                        format!("no series `{w}` here; the {count} series are:\n{}", list()),
                    ));
                }
            },
        },
    };
    Ok((names[index].clone(), index, count))
}

/// x, y, z by axis name (space axes in order z, y, x when unnamed), t and c by type or name.
pub(super) fn map_axes(image: &Image, file: &str, pick: &Pick) -> Result<Axes> {
    let mut axes = Axes {
        space: [None; 3],
        t: None,
        c: None,
        t_at: u64::from(pick.t.unwrap_or(0)),
        c_at: u64::from(pick.c.unwrap_or(0)),
    };
    for (i, a) in image.axes.iter().enumerate() {
        let key = format!("multiscales[0].axes[{i}]");
        let slot = match (a.kind.as_str(), a.name.as_str()) {
            ("time", _) | ("", "t") => &mut axes.t,
            ("channel", _) | ("", "c") => &mut axes.c,
            ("space", "x") | ("", "x") => &mut axes.space[0],
            ("space", "y") | ("", "y") => &mut axes.space[1],
            ("space", "z") | ("", "z") => &mut axes.space[2],
            (kind, name) => {
                return Err(key_error(
                    file,
                    &key,
                    format!("axis `{name}` of type `{kind}`: x, y, z, t and c are supported"),
                ));
            }
        };
        if slot.replace(i).is_some() {
            return Err(key_error(file, &key, format!("a second `{}` axis", a.name)));
        }
    }
    for (j, name) in ["x", "y"].iter().enumerate() {
        if axes.space[j].is_none() {
            return Err(key_error(
                file,
                "multiscales[0].axes",
                format!("no space axis `{name}`"),
            ));
        }
    }
    Ok(axes)
}

/// Every level halves the one before, and t and c are in range. SPEC §8 builds levels by
/// `ceil(n / 2)`; a file's own levels are used as they are, and writers that round odd sides
/// down (bioformats2raw: `floor(n / 2)`, never under 1) are accepted too.
pub(super) fn check_levels(levels: &[Level], axes: &Axes, file: &str) -> Result<()> {
    let shape = &levels[0].meta.shape;
    for (slot, at, key) in [(axes.t, axes.t_at, "t"), (axes.c, axes.c_at, "c")] {
        let n = slot.map_or(1, |a| shape[a]);
        if at >= n {
            return Err(Error::volume(
                file,
                format!(
                    "`volume.load.{key}` {at} is out of range: the image has {n} (0 to {})",
                    n - 1
                ),
            ));
        }
    }
    for (i, pair) in levels.windows(2).enumerate() {
        let (a, b) = (pair[0].dims, pair[1].dims);
        let want = a.map(|n| n.div_ceil(2));
        let halves = (0..3).all(|k| b[k] == want[k] || (b[k] == a[k] / 2 && b[k] >= 1));
        if !halves {
            return Err(key_error(
                file,
                &format!("multiscales[0].datasets[{}]", i + 1),
                format!(
                    "level {} is {}x{}x{}, but levels must halve (ceil(n / 2) or floor(n / 2) per axis) from \
                     {}x{}x{} to {}x{}x{}",
                    i + 1,
                    b[0],
                    b[1],
                    b[2],
                    a[0],
                    a[1],
                    a[2],
                    want[0],
                    want[1],
                    want[2]
                ),
            ));
        }
        for (slot, key) in [(axes.t, "t"), (axes.c, "c")] {
            if let Some(ax) = slot
                && pair[1].meta.shape[ax] != pair[0].meta.shape[ax]
            {
                return Err(key_error(
                    file,
                    &format!("multiscales[0].datasets[{}]", i + 1),
                    format!("the `{key}` axis changes size between levels"),
                ));
            }
        }
    }
    Ok(())
}
