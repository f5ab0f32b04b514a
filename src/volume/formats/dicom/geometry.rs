//! From the slices of one series to a volume's geometry: the orientation checks, the order
//! along the slice normal, the slice spacing from the positions, and the checks that refuse a
//! wrong stack (duplicate or missing slices, uneven spacing, gantry tilt, mixed sizes); and the
//! orientation in words for `vkvol info`. No pixel data.

use std::path::Path;

use super::file::FileHeader;
use super::vector::{dot, normal, unit};
use crate::error::{Error, Result};

/// Largest difference of direction cosines between slices of one stack.
const ORIENTATION_TOLERANCE: f64 = 1e-4;
/// Largest deviation of one gap from the series' spacing, as a fraction of it (positions are
/// decimal strings with a few digits: real series vary by well under 1%).
const GAP_TOLERANCE: f64 = 0.01;
/// Floor of every length tolerance, mm.
const LENGTH_FLOOR: f64 = 1e-4;

/// Where the slices go and the volume's frame.
#[derive(Debug)]
pub(super) struct Stack {
    /// (file index, frame index) of each slice, in volume order (z increasing along the normal).
    pub order: Vec<(usize, usize)>,
    /// Unit LPS directions of the voxel axes x (along a row), y (down a column), z (normal).
    pub axes_lps: [[f64; 3]; 3],
    /// LPS position of voxel (0, 0, 0).
    pub origin_lps: [f64; 3],
    /// Voxel spacing (column spacing, row spacing, slice spacing), mm.
    pub spacing: [f64; 3],
    /// Assumptions made, for the format line (`no PixelSpacing: 1 mm assumed`).
    pub notes: Vec<String>,
}

/// The file name for messages.
fn name(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// Checks that `files` (one series, at least one) form one regular stack and orders it.
///
/// # Errors
/// [`Error::Volume`] naming the offending file: mixed sizes, sample formats, orientations or
/// pixel spacings; a missing or malformed orientation or position; duplicate or missing slices;
/// uneven spacing; a tilted (sheared) stack.
pub(super) fn stack(files: &[FileHeader]) -> Result<Stack> {
    let first = &files[0];
    for f in files {
        if (f.rows, f.cols) != (first.rows, first.cols) {
            return Err(Error::volume(
                &f.path,
                format!(
                    "mixed image sizes in one series: this file is {}x{}, {} is {}x{} \
                     (columns x rows)",
                    f.cols,
                    f.rows,
                    name(&first.path),
                    first.cols,
                    first.rows
                ),
            ));
        }
        if (f.bits, f.signed, f.samples) != (first.bits, first.signed, first.samples) {
            return Err(Error::volume(
                &f.path,
                format!(
                    "mixed sample formats in one series: this file stores {:?} bits (allocated, \
                     stored, high), signed {}, {} samples; {} stores {:?}, signed {}, {}",
                    f.bits,
                    f.signed,
                    f.samples,
                    name(&first.path),
                    first.bits,
                    first.signed,
                    first.samples
                ),
            ));
        }
    }
    let slices: Vec<(usize, usize)> = files
        .iter()
        .enumerate()
        .flat_map(|(i, f)| (0..f.frames.len()).map(move |k| (i, k)))
        .collect();
    let frame = |(i, k): (usize, usize)| &files[i].frames[k];
    let path = |(i, _): (usize, usize)| files[i].path.as_path();
    let mut notes = Vec::new();

    let o = match frame(slices[0]).orientation {
        Some(o) => o,
        None if slices.len() == 1 => {
            notes.push("no ImageOrientationPatient: axial assumed".to_string());
            [1.0, 0.0, 0.0, 0.0, 1.0, 0.0]
        }
        None => {
            return Err(Error::volume(
                path(slices[0]),
                "no ImageOrientationPatient: the slices cannot be placed",
            ));
        }
    };
    let (row, col) = ([o[0], o[1], o[2]], [o[3], o[4], o[5]]);
    if (dot(row, row).sqrt() - 1.0).abs() > 1e-3
        || (dot(col, col).sqrt() - 1.0).abs() > 1e-3
        || dot(row, col).abs() > 1e-3
    {
        return Err(Error::volume(
            path(slices[0]),
            format!("ImageOrientationPatient {o:?} is not two orthogonal unit vectors"),
        ));
    }
    let (row, col) = (unit(row), unit(col));
    let n = normal(&o);
    let spacing_2d = frame(slices[0]).pixel_spacing;
    for &s in &slices {
        let f = frame(s);
        let other = f.orientation.unwrap_or(o);
        if other
            .iter()
            .zip(o)
            .any(|(a, b)| (a - b).abs() > ORIENTATION_TOLERANCE)
        {
            return Err(Error::volume(
                path(s),
                format!(
                    "mixed orientations in one series: ImageOrientationPatient {other:?} here, \
                     {o:?} in {}",
                    name(path(slices[0]))
                ),
            ));
        }
        let same_spacing = match (f.pixel_spacing, spacing_2d) {
            (Some(a), Some(b)) => a
                .iter()
                .zip(b)
                .all(|(x, y)| (x - y).abs() <= 1e-6 * y.abs()),
            (a, b) => a == b,
        };
        if !same_spacing {
            return Err(Error::volume(
                path(s),
                format!(
                    "mixed pixel spacings in one series: PixelSpacing {:?} here, {spacing_2d:?} \
                     in {}",
                    f.pixel_spacing,
                    name(path(slices[0]))
                ),
            ));
        }
    }
    // PixelSpacing is (between rows, between columns): y first.
    let [sy, sx] = match spacing_2d {
        Some(s) if s.iter().all(|v| v.is_finite() && *v > 0.0) => s,
        Some(s) => {
            return Err(Error::volume(
                path(slices[0]),
                format!("PixelSpacing {s:?} must be positive"),
            ));
        }
        None => {
            notes.push("no PixelSpacing: 1 mm assumed".to_string());
            [1.0, 1.0]
        }
    };

    if slices.len() == 1 {
        let f = &files[slices[0].0];
        let sz = match f.spacing_between.or(f.thickness).filter(|s| *s > 0.0) {
            Some(s) => s,
            None => {
                notes.push("one slice without a thickness: 1 mm assumed".to_string());
                1.0
            }
        };
        return Ok(Stack {
            order: slices.clone(),
            axes_lps: [row, col, n],
            origin_lps: frame(slices[0]).position.unwrap_or([0.0; 3]),
            spacing: [sx, sy, sz],
            notes,
        });
    }

    let mut placed = Vec::with_capacity(slices.len());
    for &s in &slices {
        let p = frame(s).position.ok_or_else(|| {
            Error::volume(
                path(s),
                "no ImagePositionPatient: the slice cannot be placed in the stack",
            )
        })?;
        placed.push((dot(p, n), p, s));
    }
    // Order along the normal, never by file name or InstanceNumber.
    placed.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.2.cmp(&b.2)));
    let gaps: Vec<f64> = placed.windows(2).map(|w| w[1].0 - w[0].0).collect();
    let mut sorted = gaps.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let at = |k: usize| {
        format!(
            "{} (at {:.4} mm along the normal)",
            name(path(placed[k].2)),
            placed[k].0
        )
    };
    if median <= LENGTH_FLOOR {
        return Err(Error::volume(
            path(placed[1].2),
            format!(
                "duplicate slices: most of the {} slices share a position, e.g. {} and {}",
                placed.len(),
                at(0),
                at(1)
            ),
        ));
    }
    let tolerance = (GAP_TOLERANCE * median).max(LENGTH_FLOOR);
    for (k, &gap) in gaps.iter().enumerate() {
        if (gap - median).abs() <= tolerance {
            continue;
        }
        let (a, b) = (at(k), at(k + 1));
        let here = path(placed[k + 1].2);
        let steps = (gap / median).round();
        let reason = if gap <= tolerance {
            format!("duplicate slice position: {a} and {b}")
        } else if steps >= 2.0 && (gap - steps * median).abs() <= tolerance * steps {
            format!(
                "{} slice(s) missing between {a} and {b}: a gap of {gap:.4} mm in a series \
                 spaced {median:.4} mm",
                steps - 1.0
            )
        } else {
            format!(
                "uneven slice spacing: a gap of {gap:.4} mm between {a} and {b}, the series is \
                 spaced {median:.4} mm (tolerance {tolerance:.4} mm); vkvol does not resample"
            )
        };
        return Err(Error::volume(here, reason));
    }
    for w in placed.windows(2) {
        let step = [0, 1, 2].map(|i| w[1].1[i] - w[0].1[i]);
        let along = dot(step, n);
        let across = [0, 1, 2].map(|i| step[i] - along * n[i]);
        let shift = dot(across, across).sqrt();
        if shift > tolerance {
            return Err(Error::volume(
                path(w[1].2),
                format!(
                    "gantry tilt (or a sheared stack): the slice origin moves {shift:.4} mm \
                     within the image plane from {} to this slice, {:.2} degrees off the slice \
                     normal; vkvol does not resample tilted series",
                    name(path(w[0].2)),
                    shift.atan2(along).to_degrees()
                ),
            ));
        }
    }
    let count = placed.len();
    let sz = (placed[count - 1].0 - placed[0].0) / (count - 1) as f64;
    Ok(Stack {
        order: placed.iter().map(|p| p.2).collect(),
        axes_lps: [row, col, n],
        origin_lps: placed[0].1,
        spacing: [sx, sy, sz],
        notes,
    })
}

/// The orientation in words: the LPS letters the voxel axes point to, the slice plane (axial,
/// coronal, sagittal or oblique) and the stacking direction, e.g. `LPS (x to the patient's
/// left, y to posterior, z to head): axial slices, stacked feet to head`.
pub fn describe(axes_lps: &[[f64; 3]; 3]) -> String {
    // (letter, words) for +/- each LPS axis.
    const TOWARD: [[(char, &str); 2]; 3] = [
        [('L', "left"), ('R', "right")],
        [('P', "posterior"), ('A', "anterior")],
        [('S', "head"), ('I', "feet")],
    ];
    let dominant = |v: [f64; 3]| {
        let i = (0..3)
            .max_by(|&a, &b| v[a].abs().total_cmp(&v[b].abs()))
            .unwrap_or(0);
        (i, usize::from(v[i] < 0.0), v[i].abs())
    };
    let mut code = String::new();
    let mut words = Vec::new();
    for (axis, v) in ["x", "y", "z"].iter().zip(axes_lps) {
        let (i, s, _) = dominant(*v);
        code.push(TOWARD[i][s].0);
        words.push(format!("{axis} to {}", TOWARD[i][s].1));
    }
    let (i, s, c) = dominant(axes_lps[2]);
    let plane = ["sagittal", "coronal", "axial"][i];
    let from = TOWARD[i][1 - s].1;
    let to = TOWARD[i][s].1;
    let angle = c.clamp(-1.0, 1.0).acos().to_degrees();
    let plane = if angle > 0.5 {
        format!("oblique slices ({angle:.1} degrees from {plane})")
    } else {
        format!("{plane} slices")
    };
    format!(
        "{code}-ish (voxel {}): {plane}, stacked {from} to {to}",
        words.join(", ")
    )
}
