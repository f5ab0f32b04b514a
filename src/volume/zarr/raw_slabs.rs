//! A headerless raw file as a one-level [`BrickSource`] read by positioned reads, so `vkvol
//! convert big.raw out.ome.zarr` streams a file larger than RAM: the writer asks for slabs and
//! only those are read. 8- and 16-bit unsigned samples only (they need no value scan); the
//! converter loads everything else whole. This is the one function the coordinator switches to
//! the pyramid branch's positioned-read file source when both land.

use std::io::{Read, Seek, SeekFrom};
use std::path::Path;
use std::sync::Mutex;

use crate::error::{Error, Result};
use crate::volume::bricks::{BrickSource, Precision, Region, copy_clamped};
use crate::volume::{SourceInfo, SourceType, Voxels, checked_voxel_count};
use crate::voxel::Endian;

/// A raw file of `dims` voxels of u8 or u16.
pub struct RawSlabs {
    file: Mutex<std::fs::File>,
    name: String,
    levels: [[u32; 3]; 1],
    spacing: [f64; 3],
    precision: Precision,
    endian: Endian,
    skip: u64,
    info: SourceInfo,
}

/// The raw file at `path` as a streamed source, when it can be one (a plain, uncompressed
/// file of u8 or u16 holding at least the voxels `dims` needs); `Ok(None)` otherwise.
///
/// # Errors
/// [`Error::Io`] when the file cannot be opened; [`Error::Volume`] for bad dims.
pub fn raw_slab_source(
    path: &Path,
    dims: [u32; 3],
    ty: SourceType,
    endian: Endian,
    skip: u64,
    spacing: [f64; 3],
) -> Result<Option<RawSlabs>> {
    let precision = match ty {
        SourceType::U8 => Precision::U8,
        SourceType::U16 => Precision::U16,
        _ => return Ok(None),
    };
    let name = path.display().to_string();
    let count = checked_voxel_count(&name, dims)?;
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let mut magic = [0u8; 2];
    let gz = (&file).read_exact(&mut magic).is_ok() && magic == [0x1f, 0x8b];
    let needed = count * precision.bytes() as u64 + skip;
    if gz || len < needed {
        return Ok(None);
    }
    Ok(Some(RawSlabs {
        file: Mutex::new(file),
        name,
        levels: [dims],
        spacing,
        precision,
        endian,
        skip,
        info: SourceInfo {
            format: "raw (streamed)".into(),
            source_type: ty,
            value_range: (0.0, if ty == SourceType::U8 { 255.0 } else { 65535.0 }),
            credits: vec![],
        },
    }))
}

impl BrickSource for RawSlabs {
    fn name(&self) -> &str {
        &self.name
    }

    fn spacing(&self) -> [f64; 3] {
        self.spacing
    }

    fn precision(&self) -> Precision {
        self.precision
    }

    fn levels(&self) -> &[[u32; 3]] {
        &self.levels
    }

    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn read_region(&self, region: &Region, out: &mut Voxels) -> Result<()> {
        let dims = self.levels[0];
        if region.level != 0 || region.count() == 0 {
            return Err(Error::volume(&self.name, "a raw file holds level 0 only"));
        }
        // Read the z-rows the box spans (clamped), whole planes, then cut the box out.
        let z0 = region.origin[2].clamp(0, i64::from(dims[2]) - 1) as u64;
        let z1 = (region.origin[2] + i64::from(region.size[2]) - 1).clamp(0, i64::from(dims[2]) - 1)
            as u64;
        let plane = u64::from(dims[0]) * u64::from(dims[1]);
        let bpv = self.precision.bytes() as u64;
        let mut bytes = vec![0u8; ((z1 - z0 + 1) * plane * bpv) as usize];
        {
            let mut f = self
                .file
                .lock()
                .map_err(|_| Error::volume(&self.name, "file lock poisoned"))?;
            f.seek(SeekFrom::Start(self.skip + z0 * plane * bpv))
                .and_then(|_| f.read_exact(&mut bytes))
                .map_err(|e| Error::volume(&self.name, format!("reading z {z0}..={z1}: {e}")))?;
        }
        let slab = [dims[0], dims[1], (z1 - z0 + 1) as u32];
        let local = Region {
            level: 0,
            origin: [
                region.origin[0],
                region.origin[1],
                region.origin[2] - z0 as i64,
            ],
            size: region.size,
        };
        let endian = self.endian;
        copy_clamped(
            slab,
            &local,
            out,
            |i| match bpv {
                1 => u16::from(bytes[i]),
                _ => match endian {
                    Endian::Little => u16::from_le_bytes([bytes[2 * i], bytes[2 * i + 1]]),
                    Endian::Big => u16::from_be_bytes([bytes[2 * i], bytes[2 * i + 1]]),
                },
            },
            self.precision,
        );
        Ok(())
    }
}
