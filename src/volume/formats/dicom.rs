//! DICOM series: a folder of slice files (or one file of it, or one multi-frame file) read with
//! dicom-rs (`dicom-object`, `dicom-pixeldata`) into one [`Volume`].
//!
//! - **Series**: every file in the folder with the `DICM` marker is read (other files are
//!   skipped and counted, so are DICOM files without an image); files are grouped by
//!   SeriesInstanceUID and listed by SeriesNumber then UID. A folder with several series needs
//!   [`LoadOptions::series`] (the UID or its 1-based place in the list); a path to one file picks
//!   that file's series.
//! - **Geometry** ([`geometry`]): slices are ordered by ImagePositionPatient projected on the
//!   slice normal (row x column of ImageOrientationPatient), never by name or InstanceNumber;
//!   the slice spacing comes from the positions; PixelSpacing is (row spacing, column spacing),
//!   so it gives (sy, sx). Duplicate or missing slices, uneven spacing (1%), mixed sizes,
//!   orientations or spacings and gantry tilt are errors: nothing is resampled. Multi-frame
//!   files take each frame's position from the functional groups.
//! - **Values**: stored values (BitsStored, sign-extended) times RescaleSlope plus
//!   RescaleIntercept (per slice) are the file units (HU for CT). Unsigned data of at most 16
//!   bits with one rescale for all slices keeps its stored values (8 or 16 bits); anything else
//!   (signed, per-slice rescale, 32-bit) is mapped into 16 bits by its range like the other
//!   signed formats. [`PatientFrame::value_from_stored`] says how to go back.
//! - **Orientation**: the volume keeps the file's voxel order (x along a row, y down the
//!   columns, z along the normal); [`PatientFrame::axes_lps`] and the first slice's position
//!   say where it is. The LPS to world mapping is [`PatientFrame`]'s.
//!
//! Transfer syntaxes: those dicom-rs decodes with the pure-Rust codecs built here (implicit and
//! explicit VR little endian, explicit VR big endian, deflate, RLE lossless, JPEG baseline,
//! extended and lossless); any other (JPEG 2000, JPEG-LS, JPEG XL, MPEG...) is an error that
//! names it. Allocation is bounded by the file sizes (see [`file`]).

mod file;
mod geometry;
mod vector;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub use file::looks_like;
pub use geometry::describe;

use crate::error::{Error, Result};
use crate::volume::{PatientFrame, SourceInfo, SourceType, Volume, Voxels, checked_voxel_count};

use super::LoadOptions;
use file::FileHeader;

/// One series of a folder, as listed by [`list_series`].
#[derive(Clone, Debug, PartialEq)]
pub struct SeriesSummary {
    /// SeriesInstanceUID (empty when the files have none).
    pub uid: String,
    /// SeriesNumber.
    pub number: Option<i64>,
    /// SeriesDescription.
    pub description: String,
    /// Modality.
    pub modality: String,
    /// Image files in the series.
    pub files: usize,
    /// Columns x rows of its first file.
    pub size: (u32, u32),
}

impl std::fmt::Display for SeriesSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let uid = if self.uid.is_empty() {
            "(no SeriesInstanceUID)"
        } else {
            &self.uid
        };
        write!(f, "{uid}")?;
        if let Some(n) = self.number {
            write!(f, " #{n}")?;
        }
        if !self.description.is_empty() {
            write!(f, " \"{}\"", self.description)?;
        }
        write!(
            f,
            " ({}, {} {}, {}x{})",
            if self.modality.is_empty() {
                "?"
            } else {
                &self.modality
            },
            self.files,
            if self.files == 1 { "file" } else { "files" },
            self.size.0,
            self.size.1
        )
    }
}

/// The headers of a folder's DICOM images, grouped by series in list order.
struct Scan {
    /// The folder.
    dir: PathBuf,
    /// Series in list order: (summary, its files' headers).
    series: Vec<(SeriesSummary, Vec<FileHeader>)>,
    /// Files without the DICM marker, and DICOM files without an image.
    skipped: (usize, usize),
    /// The series of the file the path named (when it named a file).
    named: Option<String>,
}

/// True when `path` is a folder or a file with the DICOM marker.
pub fn is_dicom(path: &Path) -> bool {
    if path.is_dir() {
        return true;
    }
    let mut head = [0u8; 132];
    std::fs::File::open(path)
        .and_then(|mut f| super::read_up_to(&mut f, &mut head))
        .is_ok_and(|n| looks_like(&head[..n]))
}

fn scan(path: &Path) -> Result<Scan> {
    let (dir, named_file) = if path.is_dir() {
        (path.to_path_buf(), None)
    } else {
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        (dir.to_path_buf(), Some(path))
    };
    let mut entries: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map_err(|e| Error::io(&dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    entries.sort();
    let mut groups: BTreeMap<String, Vec<FileHeader>> = BTreeMap::new();
    let mut skipped = (0, 0);
    let mut named = None;
    for p in entries {
        if !is_dicom(&p) {
            skipped.0 += 1;
            continue;
        }
        let Some(header) = file::read_header(&p)? else {
            skipped.1 += 1;
            continue;
        };
        if named_file.is_some_and(|f| f.file_name() == p.file_name()) {
            named = Some(header.series_uid.clone());
        }
        groups
            .entry(header.series_uid.clone())
            .or_default()
            .push(header);
    }
    let mut series: Vec<(SeriesSummary, Vec<FileHeader>)> = groups
        .into_iter()
        .map(|(uid, files)| {
            let f = &files[0];
            let summary = SeriesSummary {
                uid,
                number: f.series_number,
                description: f.description.clone(),
                modality: f.modality.clone(),
                files: files.len(),
                size: (f.cols, f.rows),
            };
            (summary, files)
        })
        .collect();
    series.sort_by(|a, b| (a.0.number, &a.0.uid).cmp(&(b.0.number, &b.0.uid)));
    if series.is_empty() {
        return Err(Error::volume(
            &dir,
            format!(
                "no DICOM images here ({} other files, {} DICOM files without an image)",
                skipped.0, skipped.1
            ),
        ));
    }
    Ok(Scan {
        dir,
        series,
        skipped,
        named,
    })
}

/// The series in `path`'s folder (or `path` itself when it is a folder), in the order the
/// 1-based [`LoadOptions::series`] numbers refer to.
///
/// # Errors
/// [`Error::Io`] when the folder cannot be read; [`Error::Volume`] when a DICOM file in it is
/// malformed or the folder holds no DICOM image.
pub fn list_series(path: &Path) -> Result<Vec<SeriesSummary>> {
    Ok(scan(path)?.series.into_iter().map(|(s, _)| s).collect())
}

/// Picks the series `wanted` names (UID or 1-based number), or the only one, or the series of
/// the named file.
fn pick(scan: &Scan, wanted: Option<&str>) -> Result<usize> {
    let list = || {
        scan.series
            .iter()
            .enumerate()
            .map(|(i, (s, _))| format!("  {}: {s}", i + 1))
            .collect::<Vec<_>>()
            .join("\n")
    };
    let count = scan.series.len();
    match wanted.map(str::trim) {
        Some(w) => {
            if let Some(i) = scan.series.iter().position(|(s, _)| s.uid == w) {
                return Ok(i);
            }
            match w.parse::<usize>() {
                Ok(n) if (1..=count).contains(&n) => Ok(n - 1),
                _ => Err(Error::volume(
                    &scan.dir,
                    format!("no series `{w}` here; the {count} series are:\n{}", list()),
                )),
            }
        }
        None => match (&scan.named, count) {
            (Some(uid), _) => Ok(scan
                .series
                .iter()
                .position(|(s, _)| &s.uid == uid)
                .unwrap_or(0)),
            (None, 1) => Ok(0),
            (None, _) => Err(Error::volume(
                &scan.dir,
                format!(
                    "{count} DICOM series in one folder; pick one with `--series UID|N` (in a \
                     scene: `volume.load.series`):\n{}",
                    list()
                ),
            )),
        },
    }
}

/// Loads the series at `path` (a folder, or one file of the series).
///
/// # Errors
/// [`Error::Io`] when a file cannot be read; [`Error::Volume`] naming the file and the problem
/// for malformed files, unsupported transfer syntaxes, an ambiguous or unknown series, or a
/// stack that is not one regular volume (see the module docs).
pub fn load(path: &Path, options: &LoadOptions) -> Result<Volume> {
    let scan = scan(path)?;
    let chosen = pick(&scan, options.series.as_deref())?;
    let (summary, files) = &scan.series[chosen];
    let stack = geometry::stack(files)?;
    let first = &files[0];
    if first.samples != 1 {
        return Err(Error::volume(
            &first.path,
            format!(
                "{} samples per pixel ({}): only grayscale images make a volume",
                first.samples, first.photometric
            ),
        ));
    }
    let dims = [first.cols, first.rows, stack.order.len() as u32];
    let name = scan.dir.display().to_string();
    let count = checked_voxel_count(&name, dims)? as usize;
    let plane = first.cols as usize * first.rows as usize;

    // Stored values (exact in f32 up to 24 bits) and each slice's rescale.
    let mut stored = vec![0f32; count];
    let mut rescale = vec![(1.0, 0.0); dims[2] as usize];
    let mut slot = vec![Vec::new(); files.len()];
    for (z, &(f, k)) in stack.order.iter().enumerate() {
        slot[f].push((k, z));
    }
    for (f, frames) in slot.iter().enumerate() {
        let values = file::read_stored(&files[f])?;
        for &(k, z) in frames {
            let src = &values[k * plane..(k + 1) * plane];
            stored[z * plane..(z + 1) * plane].copy_from_slice(src);
            rescale[z] = files[f].frames[k].rescale;
        }
    }
    let (allocated, bits_stored, _) = first.bits;
    let source_type = match (allocated, first.signed) {
        (8, false) => SourceType::U8,
        (8, true) => SourceType::I8,
        (16, false) => SourceType::U16,
        (16, true) => SourceType::I16,
        (_, false) => SourceType::U32,
        (_, true) => SourceType::I32,
    };
    let one_rescale = rescale.iter().all(|r| *r == rescale[0]);
    let (voxels, value_range, value_from_stored) =
        if one_rescale && !first.signed && allocated <= 16 {
            let (slope, intercept) = rescale[0];
            let (lo, hi) = stored
                .iter()
                .fold((f32::MAX, f32::MIN), |(lo, hi), &v| (lo.min(v), hi.max(v)));
            let (a, b) = (
                f64::from(lo) * slope + intercept,
                f64::from(hi) * slope + intercept,
            );
            let voxels = if allocated == 8 {
                Voxels::U8(stored.iter().map(|&v| v as u8).collect())
            } else {
                Voxels::U16(stored.iter().map(|&v| v as u16).collect())
            };
            (voxels, (a.min(b), a.max(b)), (slope, intercept))
        } else {
            let value =
                |i: usize| f64::from(stored[i]) * rescale[i / plane].0 + rescale[i / plane].1;
            let (lo, hi) = (0..count).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), i| {
                let v = value(i);
                (lo.min(v), hi.max(v))
            });
            let span = hi - lo;
            let data: Vec<u16> = (0..count)
                .map(|i| {
                    if span > 0.0 {
                        (65535.0 * (value(i) - lo) / span)
                            .round()
                            .clamp(0.0, 65535.0) as u16
                    } else {
                        0
                    }
                })
                .collect();
            (Voxels::U16(data), (lo, hi), (span / 65535.0, lo))
        };
    drop(stored);

    let mut format = format!(
        "DICOM series ({}, {}, {} {}",
        if summary.modality.is_empty() {
            "?"
        } else {
            &summary.modality
        },
        first.transfer_syntax.1,
        files.len(),
        if files.len() == 1 { "file" } else { "files" }
    );
    if files.iter().any(|f| f.frames.len() > 1) {
        format.push_str(&format!(", {} frames", dims[2]));
    }
    if bits_stored != allocated {
        format.push_str(&format!(", {bits_stored} of {allocated} bits stored"));
    }
    if first.photometric == "MONOCHROME1" {
        format.push_str(", MONOCHROME1: low values display bright");
    }
    if files.iter().any(|f| f.legacy_frames) {
        format.push_str(", frames placed by SpacingBetweenSlices");
    }
    for note in &stack.notes {
        format.push_str(&format!(", {note}"));
    }
    let (skipped_other, skipped_nonimage) = scan.skipped;
    if skipped_other + skipped_nonimage > 0 {
        format.push_str(&format!(
            ", {skipped_other} non-DICOM and {skipped_nonimage} non-image files skipped"
        ));
    }
    if scan.series.len() > 1 {
        format.push_str(&format!(", series {} of {}", chosen + 1, scan.series.len()));
    }
    format.push(')');
    let unit = if !first.rescale_type.is_empty() {
        first.rescale_type.clone()
    } else if summary.modality == "CT" {
        "HU".to_string()
    } else {
        String::new()
    };
    let mut credits = vec![format!("series {summary}")];
    if first.photometric == "MONOCHROME1" {
        credits.push("MONOCHROME1: the values are not inverted".into());
    }
    let info = SourceInfo {
        format,
        source_type,
        value_range,
        credits,
    };
    let mut volume = Volume::new(&name, dims, stack.spacing, voxels, info)
        .map_err(|e| super::convert::rename(e, &scan.dir))?;
    volume.patient = Some(PatientFrame {
        axes_lps: stack.axes_lps,
        origin_lps: stack.origin_lps,
        value_from_stored,
        unit,
        window: first.window,
    });
    Ok(volume)
}
