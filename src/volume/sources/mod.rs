//! Paged brick sources (SPEC §8): the [`BrickSource`]s that read a volume one box at a time
//! without ever holding it whole, and [`open`], which opens the one a [`VolumeKey`] names.
//!
//! - [`FieldSource`]: an analytic field at any `n`, every level evaluated at its own voxel
//!   centres (so it holds all its levels itself);
//! - [`FileSource`]: uncompressed raw, NRRD (raw encoding) and NIfTI-1 `.nii`, read by
//!   positioned reads at the [`DataLayout`] the header gives; signed and float data map to
//!   16 bits by a min/max found in one streamed scan at open.
//!
//! Opening reads headers and file lengths only (plus that one scan for mapped data), so every
//! size check happens before a voxel is generated or read. The pyramid
//! ([`crate::volume::pyramid`]) builds the levels a source lacks. No Vulkan, no scene file.

mod field;
mod file;

pub use field::FieldSource;
pub use file::FileSource;

use std::fs::File;
use std::os::unix::fs::FileExt;
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::volume::Voxels;
use crate::volume::bricks::{BrickSource, Precision, Region};
use crate::volume::cache::VolumeKey;
use crate::volume::formats::DataLayout;

/// A source opened for paging, with the identity its pyramid's disk cache is keyed by.
pub struct Opened {
    /// The source.
    pub source: Arc<dyn BrickSource>,
    /// What makes its voxels these voxels: the canonical path with the file's length, mtime
    /// and layout, or the field's kind and size. Two opens with the same identity read the
    /// same voxels.
    pub identity: String,
}

/// Opens the paged source `key` names: a [`FieldSource`] for a field, a [`FileSource`] for a
/// file, a [`crate::volume::zarr::ZarrSource`] for OME-Zarr. `host_budget` bounds the memory
/// of the one scan mapped data need, and an OME-Zarr source's chunk cache holds its share of
/// it ([`crate::volume::budget::chunk_cache_share`]).
///
/// # Errors
/// As [`FieldSource::new`] and [`FileSource::open`].
pub fn open(key: &VolumeKey, host_budget: u64) -> Result<Opened> {
    match key {
        VolumeKey::Synthetic { kind, n, spacing } => {
            let source = FieldSource::new(*kind, *n, *spacing)?;
            Ok(Opened {
                identity: source.identity(),
                source: Arc::new(source),
            })
        }
        VolumeKey::File { path, options } if is_zarr(path) => {
            let pick = zarr_pick(options);
            let location = path.to_string_lossy();
            let source = crate::volume::zarr::open(&location, &pick)?;
            // The chunk cache lives inside the host budget, as its share.
            let share = crate::volume::budget::chunk_cache_share(host_budget);
            source.set_cache_budget(usize::try_from(share).unwrap_or(usize::MAX));
            Ok(Opened {
                identity: zarr_identity(path, &pick),
                source: Arc::new(source),
            })
        }
        VolumeKey::File { path, options } => {
            let source = FileSource::open(path, options, host_budget)?;
            Ok(Opened {
                identity: source.identity().to_string(),
                source: Arc::new(source),
            })
        }
    }
}

/// True for an OME-Zarr folder, array or URL: a source that holds its own levels.
pub fn is_zarr(path: &std::path::Path) -> bool {
    crate::volume::zarr::is_url(&path.to_string_lossy()) || crate::volume::zarr::looks_like(path)
}

/// The series, time point and channel `volume.load` picks from an OME-Zarr image.
pub fn zarr_pick(options: &crate::volume::formats::LoadOptions) -> crate::volume::zarr::Pick {
    crate::volume::zarr::Pick {
        series: options.series.clone(),
        t: options.t,
        c: options.c,
        array: None,
    }
}

/// What makes an OME-Zarr image's voxels these voxels for the pyramid's cache: its location,
/// the pick, and for a folder the modification time of its top metadata file (a server's
/// image is taken as fixed: its URL names it).
fn zarr_identity(path: &std::path::Path, pick: &crate::volume::zarr::Pick) -> String {
    let stamp = ["zarr.json", ".zattrs"]
        .iter()
        .find_map(|m| std::fs::metadata(path.join(m)).ok())
        .and_then(|m| m.modified().ok())
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map_or(0, |d| d.as_nanos());
    format!(
        "ome-zarr {} series {:?} t {:?} c {:?} mtime {stamp}",
        path.display(),
        pick.series,
        pick.t,
        pick.c
    )
}

/// A grid of voxels stored x fastest at a byte offset of an open file, `sample` bytes each:
/// the shape of a raw file's data and of the pyramid's cached levels.
pub(crate) struct Grid<'a> {
    /// The open file.
    pub file: &'a File,
    /// What errors call it.
    pub name: &'a str,
    /// The byte offset of voxel (0, 0, 0).
    pub offset: u64,
    /// Voxel counts.
    pub dims: [u32; 3],
    /// Bytes per sample in the file.
    pub sample: usize,
}

impl Grid<'_> {
    /// Reads `region` (clamped to the edge per voxel) into `out` in `precision`, each sample's
    /// bytes turned into a stored value by `convert`. Per z-plane of the box, one positioned
    /// read spanning all its rows when that reads at most [`SPAN_SLACK`] times the bytes needed
    /// (plus 64 KiB), else one read per row: few system calls for narrow levels, few wasted
    /// bytes for wide ones.
    ///
    /// # Errors
    /// [`Error::Volume`] naming the file when a read fails or comes up short (a file
    /// truncated while open).
    pub fn read(
        &self,
        region: &Region,
        precision: Precision,
        convert: impl Fn(&[u8]) -> u16,
        out: &mut Voxels,
    ) -> Result<()> {
        let clamp = |v: i64, n: u32| v.clamp(0, i64::from(n) - 1) as u64;
        let [nx, ny, _] = self.dims.map(u64::from);
        let span = |a: usize| {
            let lo = clamp(region.origin[a], self.dims[a]);
            let hi = clamp(
                region.origin[a] + i64::from(region.size[a]) - 1,
                self.dims[a],
            );
            (lo, hi)
        };
        let (xa, xb) = span(0);
        let (ya, yb) = span(1);
        let sample = self.sample;
        let row_len = (xb - xa + 1) as usize;
        let rows = (yb - ya + 1) as usize;
        let needed = rows * row_len * sample;
        let plane_bytes = ((yb - ya) * nx) as usize * sample + row_len * sample;
        let one_read = plane_bytes <= SPAN_SLACK * needed + (64 << 10);
        let mut bytes = vec![
            0u8;
            if one_read {
                plane_bytes
            } else {
                row_len * sample
            }
        ];
        let mut values = vec![0u16; rows * row_len];
        let read_at = |bytes: &mut [u8], vz: u64, vy: u64| -> Result<()> {
            let pos = self.offset + ((vz * ny + vy) * nx + xa) * sample as u64;
            self.file.read_exact_at(bytes, pos).map_err(|e| {
                let why = if e.kind() == std::io::ErrorKind::UnexpectedEof {
                    "the file ends early: was it truncated while open?".to_string()
                } else {
                    crate::error::io_reason(&e)
                };
                Error::volume(
                    self.name,
                    format!("reading {} bytes at byte {pos}: {why}", bytes.len()),
                )
            })
        };
        let mut load_plane = |vz: u64, values: &mut [u16]| -> Result<()> {
            for (r, row) in values.chunks_exact_mut(row_len).enumerate() {
                let src = if one_read {
                    if r == 0 {
                        read_at(&mut bytes, vz, ya)?;
                    }
                    &bytes[r * nx as usize * sample..][..row_len * sample]
                } else {
                    read_at(&mut bytes, vz, ya + r as u64)?;
                    &bytes[..]
                };
                for (v, c) in row.iter_mut().zip(src.chunks_exact(sample)) {
                    *v = convert(c);
                }
            }
            Ok(())
        };
        let mut buf = precision.buffer(region.count());
        // Each output x's voxel in a row, clamped to the edge: the same for every row.
        let xs: Vec<usize> = (0..i64::from(region.size[0]))
            .map(|x| (clamp(region.origin[0] + x, self.dims[0]) - xa) as usize)
            .collect();
        let mut loaded = None;
        for z in 0..i64::from(region.size[2]) {
            let vz = clamp(region.origin[2] + z, self.dims[2]);
            if loaded != Some(vz) {
                load_plane(vz, &mut values)?;
                loaded = Some(vz);
            }
            for y in 0..i64::from(region.size[1]) {
                let vy = clamp(region.origin[1] + y, self.dims[1]);
                let row = &values[(vy - ya) as usize * row_len..][..row_len];
                match &mut buf {
                    Voxels::U8(b) => b.extend(xs.iter().map(|&i| row[i] as u8)),
                    Voxels::U16(b) => b.extend(xs.iter().map(|&i| row[i])),
                }
            }
        }
        *out = buf;
        Ok(())
    }
}

/// A plane of a box is read in one call when that reads at most this many times the bytes the
/// box needs (plus 64 KiB): past it, one read per row wastes less.
const SPAN_SLACK: usize = 8;

/// The level a region names, checked against the levels a source holds.
///
/// # Errors
/// [`Error::Volume`] naming `name` for a level past `levels` or an empty region.
pub(crate) fn level_of(name: &str, levels: &[[u32; 3]], region: &Region) -> Result<[u32; 3]> {
    match levels.get(region.level as usize) {
        Some(&dims) if region.count() > 0 => Ok(dims),
        _ => Err(Error::volume(
            name,
            format!(
                "region {:?} at level {} is not one this source holds ({} level(s))",
                region.size,
                region.level,
                levels.len()
            ),
        )),
    }
}

/// What a data layout's identity is made of: the file (canonical), its length and mtime, and
/// where and how the voxels lie in it.
pub(crate) fn file_identity(layout: &DataLayout, meta: &std::fs::Metadata) -> String {
    let mtime = meta
        .modified()
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map_or(0, |d| d.as_nanos());
    let path = std::fs::canonicalize(&layout.data_path).unwrap_or(layout.data_path.clone());
    format!(
        "file {} len {} mtime {mtime} offset {} dims {:?} type {} endian {:?} scale {:?}",
        path.display(),
        meta.len(),
        layout.offset,
        layout.dims,
        layout.source_type.name(),
        layout.endian,
        layout.scale
    )
}
