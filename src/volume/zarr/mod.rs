//! OME-Zarr (NGFF 0.4 on Zarr v2, 0.5 on Zarr v3): read from a folder or a web server, as a
//! paged [`BrickSource`] ([`ZarrSource`]) or whole as a [`Volume`] ([`load`]), and written by
//! [`writer`].
//!
//! One file per concern: [`metadata`] (the JSON documents), [`codecs`] and `blosc` (chunk
//! bytes), [`sharding`] (shard indexes), [`store`] and [`http`] (where keys live), `chunks`
//! (one chunk to one block), [`source`] (the image and its reads), [`writer`]. No Vulkan.

pub mod blosc;
mod chunks;
pub mod codecs;
mod hierarchy;
pub mod http;
pub mod metadata;
pub mod metadata_v3;
pub mod raw_slabs;
pub mod sharding;
pub mod source;
pub mod store;
pub mod writer;

use std::path::Path;
use std::sync::Arc;

pub use hierarchy::Pick;
pub use source::ZarrSource;

use crate::error::{Error, Result};
use crate::volume::bricks::{BrickSource, Region};
use crate::volume::{Volume, checked_voxel_count};

/// True for an `http://` or `https://` location.
pub fn is_url(location: &str) -> bool {
    let l = location.to_ascii_lowercase();
    l.starts_with("http://") || l.starts_with("https://")
}

/// True when `path` is a Zarr node: a folder holding `zarr.json`, `.zattrs`, `.zgroup` or
/// `.zarray`.
pub fn looks_like(path: &Path) -> bool {
    path.is_dir()
        && ["zarr.json", ".zattrs", ".zgroup", ".zarray"]
            .iter()
            .any(|f| path.join(f).is_file())
}

/// Whether the node at `path` is one array (then the image is its parent folder).
fn is_array(path: &Path) -> bool {
    path.join(".zarray").is_file()
        || std::fs::read(path.join("zarr.json"))
            .ok()
            .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
            .is_some_and(|v| v.get("node_type").and_then(|t| t.as_str()) == Some("array"))
}

/// Opens the image at `location`: a folder (the image, a `bioformats2raw.layout` root, or one
/// array of an image: the levels then start at it) or an `http(s)://` URL of an image or root.
///
/// # Errors
/// As [`ZarrSource::open`].
pub fn open(location: &str, pick: &Pick) -> Result<ZarrSource> {
    if is_url(location) {
        let store = http::HttpStore::new(location, http::HttpOptions::default());
        return ZarrSource::open(Arc::new(store), pick);
    }
    let path = Path::new(location);
    let mut pick = pick.clone();
    let root = if is_array(path) {
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
        pick.array = name;
        path.parent().unwrap_or(path).to_path_buf()
    } else {
        path.to_path_buf()
    };
    ZarrSource::open(Arc::new(store::FileStore::new(root)), &pick)
}

/// Loads level 0 of the image at `location` whole, as every unpaged command does.
///
/// # Errors
/// As [`open`], and [`Error::Volume`] when level 0 passes [`crate::volume::MAX_VOXELS`].
pub fn load(location: &str, pick: &Pick) -> Result<Volume> {
    let source = open(location, pick)?;
    let dims = source.levels()[0];
    checked_voxel_count(location, dims)?;
    let mut voxels = source.precision().buffer(0);
    let region = Region {
        level: 0,
        origin: [0; 3],
        size: dims,
    };
    source.read_region(&region, &mut voxels)?;
    let mut info = source.info().clone();
    // The picked channel's omero window and colour, the window mapped as the voxels were.
    let (lo, hi) = info.value_range;
    let to_density = |v: f64| match info.source_type {
        crate::volume::SourceType::U8 => v / 255.0,
        crate::volume::SourceType::U16 => v / 65535.0,
        _ => (v - lo) / (hi - lo),
    };
    let display = source
        .image
        .channels
        .get(pick.c.unwrap_or(0) as usize)
        .map(|c| {
            crate::volume::ChannelDisplay::from_file(c.window, c.color.as_deref(), to_density)
        });
    if matches!(
        info.source_type,
        crate::volume::SourceType::U8 | crate::volume::SourceType::U16
    ) && let Some((lo, hi)) = crate::volume::stats::stored_range(&voxels)
    {
        info.value_range = (f64::from(lo), f64::from(hi));
    }
    let mut volume = Volume::new(location, dims, source.spacing(), voxels, info)
        .map_err(|e| Error::volume(location, e.to_string()))?;
    volume.display = display;
    Ok(volume)
}

/// The OME-Zarr lines of `vkvol info` for the image at `location`: empty when it is not
/// OME-Zarr.
///
/// # Errors
/// As [`open`].
pub fn describe(location: &Path, pick: &Pick) -> Result<Vec<String>> {
    let text = location.display().to_string();
    if !is_url(&text) && !looks_like(location) {
        return Ok(vec![]);
    }
    Ok(info_lines(&open(&text, pick)?))
}

/// The OME-Zarr lines of `vkvol info`: version, axes, dtype, levels with dims and spacing,
/// chunks, shards, codecs, fill value, channels, translation, size on disk.
pub fn info_lines(source: &ZarrSource) -> Vec<String> {
    let mut lines = vec![format!("zarr:      {}", source.info().format)];
    let axes: Vec<String> = source
        .image
        .axes
        .iter()
        .map(|a| match &a.unit {
            Some(u) => format!("{} ({}, {u})", a.name, a.kind),
            None => format!("{} ({})", a.name, a.kind),
        })
        .collect();
    lines.push(format!("axes:      {}", axes.join(", ")));
    let ax = source.axes();
    lines.push(format!(
        "picked:    t = {} c = {} (volume.load.t / .c)",
        ax.t_at, ax.c_at
    ));
    let l0 = &source.level_arrays()[0].meta;
    lines.push(format!(
        "dtype:     {}, fill value {}",
        l0.dtype.name(),
        l0.fill
    ));
    for (i, (level, d)) in source
        .level_arrays()
        .iter()
        .zip(&source.image.datasets)
        .enumerate()
    {
        let m = &level.meta;
        let [nx, ny, nz] = level.dims;
        let chain = match &m.chain.shard {
            Some(s) => &s.chain,
            None => &m.chain,
        };
        let codecs: Vec<String> = chain.compressors.iter().map(|c| c.name()).collect();
        let chunking = match &m.chain.shard {
            Some(s) => format!("chunks {:?} in shards {:?}", s.inner, m.chunks),
            None => format!("chunks {:?}", m.chunks),
        };
        lines.push(format!(
            "level {i}:   {nx}x{ny}x{nz} `{}` shape {:?} scale {:?}, {chunking}, codecs [{}]",
            d.path,
            m.shape,
            d.scale,
            if codecs.is_empty() {
                "none".to_string()
            } else {
                codecs.join(", ")
            }
        ));
    }
    for (i, c) in source.image.channels.iter().enumerate() {
        lines.push(format!(
            "channel {i}: {} colour {} window {}",
            c.label.as_deref().unwrap_or("(no label)"),
            c.color.as_deref().unwrap_or("(none)"),
            c.window
                .map_or_else(|| "(none)".to_string(), |(a, b)| format!("{a} .. {b}"))
        ));
    }
    if let Some(t) = source.translation {
        lines.push(format!("translation: {} {} {} (x y z)", t[0], t[1], t[2]));
    }
    if let Some(bytes) = source.store().size_on_disk() {
        lines.push(format!("on disk:   {bytes} bytes"));
    }
    lines
}
