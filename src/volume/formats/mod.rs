//! Volume file formats: readers for PVM (plain and DDS), PNG slice atlases, raw (with scivis
//! names, QVis `.dat` headers, gzip), NRRD, NIfTI-1, MetaImage and DICOM series; writers for
//! NRRD, raw, NIfTI-1 and MetaImage. One file per format; this one dispatches.
//!
//! [`load`] picks the format by magic bytes first (`DDS v3d`, `PVM`, `NRRD`, PNG, the NIfTI
//! header size, DICOM's `DICM`; a folder is a DICOM series) and by extension second; unknown
//! files are read as raw. Every reader checks
//! header dimensions with [`crate::volume::checked_voxel_count`] and against the bytes actually
//! present before it allocates, and answers malformed input with [`Error::Volume`] naming the
//! file and the problem. Loading holds at most the file bytes, the decoded voxels and one
//! conversion copy. No Vulkan, no rendering.

mod atlas;
mod convert;
pub mod dds;
pub mod dicom;
mod metaimage;
mod nifti;
mod nrrd;
mod pvm;
mod raw;

pub use atlas::{KNOWN_ATLASES, PLAIN_PNG};

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
pub use crate::voxel::{Endian, parse_type};

use crate::volume::{PatientFrame, SourceType, Volume};

/// Options that change how a file is read. The default reads every self-describing format as
/// it says; raw files need `dims` unless their name, a `.dat` beside them, or their size tells.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LoadOptions {
    /// Raw files: voxel counts (nx, ny, nz). Wins over the name and a `.dat` header.
    pub dims: Option<[u32; 3]>,
    /// Raw files: sample type (default from the name or `.dat`, else uint8).
    pub source_type: Option<SourceType>,
    /// Raw files: byte order (default little-endian).
    pub endian: Option<Endian>,
    /// Any format: voxel spacing, replacing the file's (atlases and raw files have none).
    pub spacing: Option<[f64; 3]>,
    /// Raw files: bytes to skip before the voxels (after decompression).
    pub header_skip: u64,
    /// Atlases: tile grid (columns, rows), replacing the `_CxR` name suffix.
    pub atlas_grid: Option<[u32; 2]>,
    /// Atlases: number of slices, replacing the "drop trailing all-zero tiles" rule.
    pub atlas_slices: Option<u32>,
    /// Atlases: the PNG channel holding the data (0 = red or gray, ..., 3 = alpha), replacing
    /// the detection.
    pub atlas_channel: Option<u8>,
    /// Box-filter factor on each axis; 0 and 1 both mean none (see [`downsample`]).
    pub downsample: u32,
    /// DICOM folders with several series: the SeriesInstanceUID or the 1-based number in
    /// [`dicom::list_series`]'s order.
    pub series: Option<String>,
    /// OME-Zarr images with a `t` axis: the time point (default 0).
    pub t: Option<u32>,
    /// OME-Zarr images with a `c` axis: the channel (default 0).
    pub c: Option<u32>,
}

/// Loads the volume at `path`, choosing the format by its content and name.
///
/// # Errors
/// [`Error::Io`] when the file cannot be read; [`Error::Volume`] when the format is unknown or
/// the file is malformed.
pub fn load(path: &Path, options: &LoadOptions) -> Result<Volume> {
    let mut volume = match sniff_format(path) {
        Format::Pvm => pvm::load_bytes(path, read(path)?)?,
        Format::Atlas => atlas::load(path, options)?,
        Format::Nrrd => nrrd::load(path)?,
        Format::Nifti => nifti::load(path)?,
        Format::MetaImage => metaimage::load(path)?,
        Format::QvisDat => raw::load_dat(path, options)?,
        Format::Raw => raw::load(path, options)?,
        Format::Dicom => dicom::load(path, options)?,
        Format::Zarr => crate::volume::zarr::load(
            &path.display().to_string(),
            &crate::volume::zarr::Pick {
                series: options.series.clone(),
                t: options.t,
                c: options.c,
                array: None,
            },
        )?,
    };
    let mut patient = volume.patient.take();
    if let Some(spacing) = options.spacing {
        volume = Volume::new(
            &path.display().to_string(),
            volume.dims,
            spacing,
            volume.voxels,
            volume.info,
        )
        .map_err(|e| convert::rename(e, path))?;
    }
    let k = options.downsample;
    if let Some(p) = patient.as_mut().filter(|_| k > 1) {
        moved_by_downsample(p, volume.dims, volume.spacing, k);
    }
    let mut volume = downsample(volume, k).map_err(|e| convert::rename(e, path))?;
    volume.patient = patient;
    Ok(volume)
}

/// Where a file's voxels lie on disk, read from its header alone: what a paged source needs to
/// read any box by positioned reads. Uncompressed raw, NRRD (raw encoding) and NIfTI-1 `.nii`
/// have one; compressed and slice-based formats do not.
#[derive(Clone, Debug, PartialEq)]
pub struct DataLayout {
    /// The file holding the voxels (a detached NRRD's data file, a `.dat`'s raw file).
    pub data_path: PathBuf,
    /// The byte offset of voxel (0, 0, 0).
    pub offset: u64,
    /// Voxel counts.
    pub dims: [u32; 3],
    /// The sample type in the file.
    pub source_type: SourceType,
    /// The samples' byte order.
    pub endian: Endian,
    /// NIfTI's `(scl_slope, scl_inter)` when not the identity.
    pub scale: Option<(f64, f64)>,
    /// Voxel spacing (the options' when they give one).
    pub spacing: [f64; 3],
    /// The format's name for `vkvol info`.
    pub format: String,
}

impl DataLayout {
    /// Checks the data file holds what the header says (exactly, for raw files, whose size is
    /// all they have); gives the voxel bytes. Reads the file's length only.
    ///
    /// # Errors
    /// [`Error::Volume`] naming the data file when it is shorter (or, raw, of another length);
    /// [`Error::Io`] when its length cannot be read.
    pub fn check_length(&self) -> Result<u64> {
        let name = self.data_path.display().to_string();
        let len = std::fs::metadata(&self.data_path)
            .map_err(|e| Error::io(&self.data_path, e))?
            .len();
        let needed = paged_data_bytes(&self.data_path, self.dims, self.source_type)?;
        let end = self.offset.saturating_add(needed);
        let [nx, ny, nz] = self.dims;
        if len < end || (self.format == "raw" && len != end) {
            let what = if len < end { "truncated: " } else { "" };
            return Err(Error::volume(
                &name,
                format!(
                    "{what}the header says {nx}x{ny}x{nz} {} ({needed} bytes from byte {}), \
                     the file has {len} bytes",
                    self.source_type.name(),
                    self.offset,
                ),
            ));
        }
        Ok(needed)
    }
}

/// The [`DataLayout`] of the volume file at `path`, reading only its header (and the length of
/// its data file): no voxel is read, so this is where every size check of a paged file
/// happens.
///
/// # Errors
/// [`Error::Volume`] naming the file for a format that cannot be read in bricks (PVM, atlases,
/// MetaImage, DICOM, anything gzipped), for `--downsample`, and for a malformed header;
/// [`Error::Io`] when the file cannot be read.
pub fn data_layout(path: &Path, options: &LoadOptions) -> Result<DataLayout> {
    let format = sniff_format(path);
    let mut layout = match format {
        Format::Nrrd => nrrd::layout(path)?,
        Format::Nifti => nifti::layout(path)?,
        Format::Raw => raw::layout(path, options, false)?,
        Format::QvisDat => raw::layout(path, options, true)?,
        other => {
            return Err(Error::volume(
                path,
                format!(
                    "{} files cannot be read in bricks: convert to .nrrd, .raw or .nii \
                     (vkvol convert) to page it",
                    other.name()
                ),
            ));
        }
    };
    if options.downsample > 1 {
        return Err(Error::volume(
            path,
            "--downsample and paging do not combine: the pyramid's levels already halve it",
        ));
    }
    if let Some(spacing) = options.spacing {
        layout.spacing = spacing;
    }
    Ok(layout)
}

/// The bytes `dims` samples of `ty` take, checked for overflow only (paged volumes have no
/// voxel limit: they are never held whole).
pub(crate) fn paged_data_bytes(path: &Path, dims: [u32; 3], ty: SourceType) -> Result<u64> {
    crate::volume::paged_voxel_count(&path.display().to_string(), dims)?
        .checked_mul(ty.size() as u64)
        .ok_or_else(|| Error::volume(path, "voxel byte count overflows"))
}

/// Reads one sample of `ty` in `endian` order as f64 (the loaders' own reader).
pub fn sample_reader(ty: SourceType, endian: Endian) -> fn(&[u8]) -> f64 {
    convert::sample_reader(ty, endian)
}

/// SPEC §2's 16-bit mapping of a signed or float sample by the scanned min `lo` and `span`
/// (the loaders' own rule, so a paged file maps its voxels exactly as a loaded one).
pub fn map_to_u16(v: f64, lo: f64, span: f64) -> u16 {
    convert::map_to_u16(v, lo, span)
}

/// Up to `limit` bytes from the start of `path` (fewer when the file is shorter).
pub(crate) fn read_head(path: &Path, limit: usize) -> Result<Vec<u8>> {
    let mut file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut head = vec![0u8; limit];
    let n = read_up_to(&mut file, &mut head).map_err(|e| Error::io(path, e))?;
    head.truncate(n);
    Ok(head)
}

/// Voxel (0, 0, 0) after a box filter by `k` is the centre of the first block: half a block
/// minus half a voxel along each axis (as far as the axis reaches).
fn moved_by_downsample(p: &mut PatientFrame, dims: [u32; 3], spacing: [f64; 3], k: u32) {
    for i in 0..3 {
        let span = f64::from(k.min(dims[i]).saturating_sub(1)) / 2.0 * spacing[i];
        for (o, a) in p.origin_lps.iter_mut().zip(p.axes_lps[i]) {
            *o += span * a;
        }
    }
}

/// Box-filters `volume` by `k` on each axis (`k <= 1` returns it unchanged). The new size is
/// `ceil(n / k)` per axis: a block cut short by the edge averages the voxels it has. The
/// spacing is multiplied by `k`; averages round to nearest.
///
/// # Errors
/// Only if the result is not a valid volume (it always is for a valid input).
pub fn downsample(volume: Volume, k: u32) -> Result<Volume> {
    convert::downsample(volume, k)
}

/// Writes `volume` to `path`, choosing the format by extension: `.nrrd` (attached, raw
/// encoding), `.nhdr` (with a `.raw` beside it), `.raw` (with a QVis `.dat` beside it), `.nii`
/// or `.nii.gz`, `.mha` (data inside) or `.mhd` (with a `.raw` beside it). Voxels are written in
/// their stored 8/16-bit type, little-endian.
///
/// # Errors
/// [`Error::Volume`] for an unknown extension, [`Error::Io`] when writing fails.
pub fn save(volume: &Volume, path: &Path) -> Result<()> {
    save_with(volume, path, Endian::Little)
}

/// [`save`] with a chosen byte order for 16-bit voxels.
///
/// # Errors
/// As [`save`].
pub fn save_with(volume: &Volume, path: &Path, endian: Endian) -> Result<()> {
    let name = lower_name(path);
    if name.ends_with(".nrrd") {
        nrrd::save(volume, path, endian, false)
    } else if name.ends_with(".nhdr") {
        nrrd::save(volume, path, endian, true)
    } else if name.ends_with(".raw") {
        raw::save(volume, path, endian)
    } else if name.ends_with(".nii") || name.ends_with(".nii.gz") {
        nifti::save(volume, path, endian)
    } else if name.ends_with(".mha") || name.ends_with(".mhd") {
        metaimage::save(volume, path, endian)
    } else {
        Err(Error::volume(
            path,
            "unknown output format: use .nrrd, .nhdr, .raw, .nii, .nii.gz, .mha or .mhd",
        ))
    }
}

/// The formats [`load`] knows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// PVM, plain or DDS-compressed.
    Pvm,
    /// A PNG slice atlas (or a single PNG slice).
    Atlas,
    /// NRRD, attached (`.nrrd`) or detached (`.nhdr`).
    Nrrd,
    /// NIfTI-1 (`.nii`, `.nii.gz`).
    Nifti,
    /// MetaImage (`.mha`, `.mhd`).
    MetaImage,
    /// A QVis `.dat` header naming a raw file.
    QvisDat,
    /// Headerless raw voxels, optionally gzipped.
    Raw,
    /// A DICOM series: a folder, or one file of it.
    Dicom,
    /// OME-Zarr: a folder with `zarr.json` or `.zattrs` (or one array of one), or a URL.
    Zarr,
}

impl Format {
    /// A short human-readable name.
    pub fn name(self) -> &'static str {
        match self {
            Format::Pvm => "PVM",
            Format::Atlas => "PNG slice atlas",
            Format::Nrrd => "NRRD",
            Format::Nifti => "NIfTI-1",
            Format::MetaImage => "MetaImage",
            Format::QvisDat => "QVis .dat + raw",
            Format::Raw => "raw",
            Format::Dicom => "DICOM series",
            Format::Zarr => "OME-Zarr",
        }
    }
}

/// Which reader [`load`] will use for `path`: magic bytes first, then the extension, raw when
/// nothing matches (also when the file cannot be read: [`load`] then reports the I/O error).
pub fn sniff_format(path: &Path) -> Format {
    if crate::volume::zarr::is_url(&path.to_string_lossy()) || crate::volume::zarr::looks_like(path)
    {
        return Format::Zarr;
    }
    if path.is_dir() {
        return Format::Dicom;
    }
    let mut head = [0u8; 348];
    let n = std::fs::File::open(path)
        .and_then(|mut f| read_up_to(&mut f, &mut head))
        .unwrap_or(0);
    let head = &head[..n];
    let name = lower_name(path);
    if head.starts_with(b"DDS ") || head.starts_with(b"PVM") {
        Format::Pvm
    } else if head.starts_with(b"NRRD") {
        Format::Nrrd
    } else if head.starts_with(b"\x89PNG") {
        Format::Atlas
    } else if dicom::looks_like(head) || name.ends_with(".dcm") {
        Format::Dicom
    } else if nifti::looks_like(head) || name.ends_with(".nii") || name.ends_with(".nii.gz") {
        Format::Nifti
    } else if name.ends_with(".nhdr") || name.ends_with(".nrrd") {
        Format::Nrrd
    } else if name.ends_with(".mha") || name.ends_with(".mhd") {
        Format::MetaImage
    } else if name.ends_with(".dat") {
        Format::QvisDat
    } else if name.ends_with(".pvm") {
        Format::Pvm
    } else if name.ends_with(".png") {
        Format::Atlas
    } else {
        Format::Raw
    }
}

/// Reads as many bytes as fit `buf` (fewer at the end of the file).
fn read_up_to(file: &mut impl std::io::Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match file.read(&mut buf[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
}

/// Reads the whole file.
fn read(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

/// The file name, lowercase (for extension checks).
fn lower_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_aliases_of_nrrd_metaimage_and_qvis() {
        let cases: &[(&[&str], SourceType)] = &[
            (
                &[
                    "uchar",
                    "unsigned char",
                    "uint8",
                    "uint8_t",
                    "MET_UCHAR",
                    "UCHAR",
                ],
                SourceType::U8,
            ),
            (
                &["signed char", "int8", "int8_t", "MET_CHAR"],
                SourceType::I8,
            ),
            (
                &[
                    "ushort",
                    "unsigned short",
                    "unsigned short int",
                    "uint16",
                    "uint16_t",
                    "USHORT",
                ],
                SourceType::U16,
            ),
            (
                &[
                    "short",
                    "short int",
                    "signed short",
                    "signed short int",
                    "int16",
                    "int16_t",
                    "MET_SHORT",
                ],
                SourceType::I16,
            ),
            (
                &["uint", "unsigned int", "uint32", "uint32_t", "MET_UINT"],
                SourceType::U32,
            ),
            (
                &["int", "signed int", "int32", "int32_t", "MET_INT"],
                SourceType::I32,
            ),
            (&["float", "float32", "MET_FLOAT", "FLOAT"], SourceType::F32),
            (&["double", "float64", "MET_DOUBLE"], SourceType::F64),
        ];
        for (names, ty) in cases {
            for name in *names {
                assert_eq!(parse_type(name), Some(*ty), "{name}");
            }
        }
        assert_eq!(parse_type("longlong"), None);
        assert_eq!(parse_type("MET_LONG"), None);
    }
}
