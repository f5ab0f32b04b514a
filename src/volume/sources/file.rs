//! Uncompressed volume files read in boxes by positioned reads (raw, NRRD raw encoding,
//! NIfTI-1 `.nii`): the file is never held whole.

use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::Path;

use super::{Grid, file_identity, level_of};
use crate::error::{Error, Result};
use crate::volume::bricks::{BrickSource, Precision, Region};
use crate::volume::formats::{self, DataLayout, Endian, LoadOptions, map_to_u16, sample_reader};
use crate::volume::{SourceInfo, SourceType, Voxels};

/// Bytes one read of the min/max scan takes at most (less under a small host budget).
const SCAN_CHUNK: u64 = 16 << 20;

/// How a file's samples become stored values, as the loaders map them (SPEC §2).
#[derive(Clone, Copy)]
enum Mapping {
    /// 8-bit: as is.
    U8,
    /// Unsigned 16-bit: as is, in the file's byte order.
    U16(Endian),
    /// Anything else: `round(65535 (v - lo) / span)` of the scaled sample.
    Scaled {
        read: fn(&[u8]) -> f64,
        slope: f64,
        inter: f64,
        lo: f64,
        span: f64,
    },
}

impl Mapping {
    fn stored(&self, c: &[u8]) -> u16 {
        match *self {
            Mapping::U8 => u16::from(c[0]),
            Mapping::U16(Endian::Little) => u16::from_le_bytes([c[0], c[1]]),
            Mapping::U16(Endian::Big) => u16::from_be_bytes([c[0], c[1]]),
            Mapping::Scaled {
                read,
                slope,
                inter,
                lo,
                span,
            } => map_to_u16(read(c) * slope + inter, lo, span),
        }
    }
}

/// A volume file read in boxes (SPEC §8): one level, the file's.
pub struct FileSource {
    name: String,
    file: File,
    layout: DataLayout,
    levels: [[u32; 3]; 1],
    mapping: Mapping,
    info: SourceInfo,
    identity: String,
}

impl FileSource {
    /// Opens `path` for paged reads: its header gives the layout, the file's length is checked
    /// against it before any voxel is read, and signed or float data are scanned once (in reads
    /// of at most `host_budget / 8` bytes, 16 MiB at most) for the min and max they map by.
    ///
    /// # Errors
    /// As [`formats::data_layout`] and [`DataLayout::check_length`]; [`Error::Io`] when the
    /// file cannot be opened.
    pub fn open(path: &Path, options: &LoadOptions, host_budget: u64) -> Result<FileSource> {
        let layout = formats::data_layout(path, options)?;
        let data = &layout.data_path;
        let name = data.display().to_string();
        let file = File::open(data).map_err(|e| Error::io(data, e))?;
        let meta = file.metadata().map_err(|e| Error::io(data, e))?;
        let ty = layout.source_type;
        // The length before any read: a file shorter than its header is refused here.
        let needed = layout.check_length()?;
        let (slope, inter) = layout.scale.unwrap_or((1.0, 0.0));
        let scaled = |lo: f64, hi: f64| {
            let (a, b) = (lo * slope + inter, hi * slope + inter);
            (a.min(b), a.max(b))
        };
        let (mapping, value_range) = match ty {
            SourceType::U8 => (Mapping::U8, scaled(0.0, 255.0)),
            SourceType::U16 => (Mapping::U16(layout.endian), scaled(0.0, 65535.0)),
            _ => {
                let read = sample_reader(ty, layout.endian);
                let chunk = (host_budget / 8).clamp(1 << 16, SCAN_CHUNK);
                let (lo, hi) = scan(&file, &name, &layout, needed, chunk, |c| {
                    read(c) * slope + inter
                })?;
                let mapping = Mapping::Scaled {
                    read,
                    slope,
                    inter,
                    lo,
                    span: hi - lo,
                };
                (mapping, (lo, hi))
            }
        };
        let precision = if ty == SourceType::U8 { "8" } else { "16" };
        let info = SourceInfo {
            format: format!("{}, paged ({precision}-bit bricks)", layout.format),
            source_type: ty,
            value_range,
            credits: Vec::new(),
        };
        Ok(FileSource {
            identity: file_identity(&layout, &meta),
            levels: [layout.dims],
            name,
            file,
            layout,
            mapping,
            info,
        })
    }

    /// What the pyramid's cache is keyed by: the file, its length and mtime, its layout.
    pub fn identity(&self) -> &str {
        &self.identity
    }

    /// Where the voxels lie in the file.
    pub fn layout(&self) -> &DataLayout {
        &self.layout
    }
}

/// The min and max of the finite samples (through `value`) of the data, read in chunks of at
/// most `chunk` bytes; (0, 0) when none is finite, as the loaders say.
fn scan(
    file: &File,
    name: &str,
    layout: &DataLayout,
    needed: u64,
    chunk: u64,
    value: impl Fn(&[u8]) -> f64,
) -> Result<(f64, f64)> {
    let size = layout.source_type.size() as u64;
    let chunk = (chunk / size).max(1) * size;
    let mut buf = vec![0u8; chunk.min(needed) as usize];
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut done = 0u64;
    while done < needed {
        let n = (needed - done).min(chunk) as usize;
        let pos = layout.offset + done;
        file.read_exact_at(&mut buf[..n], pos).map_err(|e| {
            Error::volume(
                name,
                format!("reading {n} bytes at byte {pos} for the value range: {e}"),
            )
        })?;
        for v in buf[..n].chunks_exact(size as usize).map(&value) {
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        done += n as u64;
    }
    Ok(if lo <= hi { (lo, hi) } else { (0.0, 0.0) })
}

impl BrickSource for FileSource {
    fn name(&self) -> &str {
        &self.name
    }

    fn spacing(&self) -> [f64; 3] {
        self.layout.spacing
    }

    fn precision(&self) -> Precision {
        match self.mapping {
            Mapping::U8 => Precision::U8,
            _ => Precision::U16,
        }
    }

    fn levels(&self) -> &[[u32; 3]] {
        &self.levels
    }

    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn read_region(&self, region: &Region, out: &mut Voxels) -> Result<()> {
        let dims = level_of(&self.name, &self.levels, region)?;
        let grid = Grid {
            file: &self.file,
            name: &self.name,
            offset: self.layout.offset,
            dims,
            sample: self.layout.source_type.size(),
        };
        let mapping = self.mapping;
        grid.read(region, self.precision(), |c| mapping.stored(c), out)
    }
}
