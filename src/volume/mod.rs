//! Volumes: dimensions, spacing, voxels in their own precision, and where they came from.
//!
//! A [`Volume`] is what every renderer consumes: `dims` voxels with x fastest, a physical
//! `spacing`, and the voxels as unsigned 8- or 16-bit integers (the GPU texture formats R8_UNORM
//! and R16_UNORM). Signed and float data are mapped into 16 bits by their scanned min and max, as
//! SPEC §2 says. File formats live in [`formats`], analytic fields in [`synthetic`], histograms and
//! hashes in [`stats`], the shared LRU cache in [`cache`]. No Vulkan.

pub mod bricks;
pub mod budget;
pub mod cache;
pub mod formats;
pub mod pyramid;
pub mod sources;
pub mod stats;
pub mod synthetic;
pub mod zarr;

pub use crate::voxel::SourceType;

use crate::error::{Error, Result};

/// The largest voxel count we accept from any header (2^34 = 16 Gi voxels): past this a
/// header is lying or the volume would not fit any device anyway.
pub const MAX_VOXELS: u64 = 1 << 34;

/// The voxels, in the precision the texture will have.
#[derive(Clone, Debug, PartialEq)]
pub enum Voxels {
    /// 8-bit data, uploaded as R8_UNORM; density = v / 255.
    U8(Vec<u8>),
    /// 16-bit data, uploaded as R16_UNORM; density = v / 65535.
    U16(Vec<u16>),
}

impl Voxels {
    /// Number of voxels.
    pub fn len(&self) -> usize {
        match self {
            Voxels::U8(v) => v.len(),
            Voxels::U16(v) => v.len(),
        }
    }

    /// True when there are no voxels.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Bytes per voxel (1 or 2).
    pub fn bytes_per_voxel(&self) -> usize {
        match self {
            Voxels::U8(_) => 1,
            Voxels::U16(_) => 2,
        }
    }

    /// The voxel at linear index `i`, normalized to [0, 1] by its type's range.
    #[inline]
    pub fn normalized(&self, i: usize) -> f64 {
        match self {
            Voxels::U8(v) => f64::from(v[i]) / 255.0,
            Voxels::U16(v) => f64::from(v[i]) / 65535.0,
        }
    }

    /// The raw bytes in little-endian order, x fastest (what the GPU upload and the SHA-256 use).
    pub fn to_le_bytes(&self) -> Vec<u8> {
        match self {
            Voxels::U8(v) => v.clone(),
            Voxels::U16(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
        }
    }
}

/// A volume: what one scene renders.
#[derive(Clone, Debug)]
pub struct Volume {
    /// Voxel counts (nx, ny, nz), x fastest in memory.
    pub dims: [u32; 3],
    /// Physical voxel spacing (sx, sy, sz), all finite and > 0.
    pub spacing: [f64; 3],
    /// The voxels, `dims[0] * dims[1] * dims[2]` of them.
    pub voxels: Voxels,
    /// Where the voxels came from.
    pub info: SourceInfo,
    /// Where the voxels sit in the patient and what their values mean; `None` for formats that
    /// do not say (everything but DICOM today).
    pub patient: Option<PatientFrame>,
    /// How the file says to show its channel (OME-Zarr `omero`); `None` for formats that do
    /// not say.
    pub display: Option<ChannelDisplay>,
}

/// A channel's display settings from the file (OME-Zarr `omero.channels[c]`): applied by the
/// viewer to a volume file opened without a scene, as a DICOM window is
/// ([`crate::apply_volume_defaults`]).
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelDisplay {
    /// `window.start`, `window.end` in file units.
    pub window_file: Option<(f64, f64)>,
    /// That window as the scene's `volume.window` (normalized values).
    pub window: Option<[f64; 2]>,
    /// `color` (hex RRGGBB) as RGB in [0, 1].
    pub color: Option<[f64; 3]>,
}

impl ChannelDisplay {
    /// From a file's window (file units; `to_density` maps a file value to the normalized value
    /// the volume holds) and colour (`RRGGBB`, a `#` allowed). A reversed or empty window, or a
    /// colour that is not six hex digits, is left out.
    pub fn from_file(
        window: Option<(f64, f64)>,
        color: Option<&str>,
        to_density: impl Fn(f64) -> f64,
    ) -> ChannelDisplay {
        let density = window.and_then(|(a, b)| {
            let (d0, d1) = (to_density(a), to_density(b));
            (d0.is_finite() && d1.is_finite() && d1 > d0).then_some([d0, d1])
        });
        ChannelDisplay {
            window_file: window,
            window: density,
            color: color.and_then(parse_hex_rgb),
        }
    }
}

/// `RRGGBB` (or `#RRGGBB`) as RGB in [0, 1].
fn parse_hex_rgb(text: &str) -> Option<[f64; 3]> {
    let hex = text.trim().trim_start_matches('#');
    if hex.len() != 6 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    let channel = |i: usize| {
        u8::from_str_radix(&hex[i..i + 2], 16)
            .ok()
            .map(|v| f64::from(v) / 255.0)
    };
    Some([channel(0)?, channel(2)?, channel(4)?])
}

/// A volume's place in the patient's LPS frame (DICOM: x to the patient's left, y to the
/// posterior, z to the head, in mm) and the meaning of its stored values.
///
/// The scene's world is `(L, S, A)`: world x is the patient's left, world y their head and world
/// z their front, so the default camera (on +z, up +y) looks at the face of a patient standing
/// upright, with their left on the image's right, as when facing them.
#[derive(Clone, Debug, PartialEq)]
pub struct PatientFrame {
    /// Unit LPS directions of one step along the voxel index axes x, y, z (a right-handed set).
    pub axes_lps: [[f64; 3]; 3],
    /// LPS position (mm) of the centre of voxel (0, 0, 0).
    pub origin_lps: [f64; 3],
    /// `(a, b)`: a stored voxel `s` (the 8/16-bit value the texture holds) means `a s + b` in
    /// file units (Hounsfield units for CT).
    pub value_from_stored: (f64, f64),
    /// The file units' name (`HU` for CT, else empty).
    pub unit: String,
    /// The file's default window `(center, width)`, in file units.
    pub window: Option<(f64, f64)>,
}

/// World axes in LPS: world x = L, world y = S, world z = A = -P (a proper rotation).
const WORLD_FROM_LPS: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]];

impl PatientFrame {
    /// The rotation taking the unit cube's axes to the scene's world: column `i` is the world
    /// direction of voxel axis `i` (`WORLD_FROM_LPS * axes_lps`).
    pub fn world_from_unit_rotation(&self) -> [[f64; 3]; 3] {
        let mut r = [[0.0; 3]; 3];
        for (row, w) in r.iter_mut().zip(WORLD_FROM_LPS) {
            for (col, axis) in row.iter_mut().zip(self.axes_lps) {
                *col = (0..3).map(|k| w[k] * axis[k]).sum();
            }
        }
        r
    }

    /// The scene's `model.rotation_deg` (about X, then Y, then Z) that stands the volume in the
    /// world as [`PatientFrame`] describes.
    pub fn rotation_deg(&self) -> [f64; 3] {
        let r = self.world_from_unit_rotation();
        // R = Rz(c) Ry(b) Rx(a): r[2][0] = -sin b; at |sin b| = 1 only a + c or a - c is fixed.
        let sb = (-r[2][0]).clamp(-1.0, 1.0);
        let (a, b, c) = if sb.abs() > 1.0 - 1e-12 {
            (0.0, sb.asin(), (-r[0][1]).atan2(r[1][1]))
        } else {
            (r[2][1].atan2(r[2][2]), sb.asin(), r[1][0].atan2(r[0][0]))
        };
        [a, b, c].map(|v| {
            let d = v.to_degrees();
            // Keep printed angles free of -0 and 1e-15 noise.
            let d = (d * 1e9).round() / 1e9;
            if d == 0.0 { 0.0 } else { d }
        })
    }

    /// The file's window `[center - width / 2, center + width / 2]` as the scene's
    /// `volume.window` (stored values over `max_stored`), if the file has one.
    pub fn density_window(&self, max_stored: f64) -> Option<[f64; 2]> {
        let (center, width) = self.window?;
        let (a, b) = self.value_from_stored;
        if a == 0.0 || width <= 0.0 {
            return None;
        }
        let (lo, hi) = (center - width / 2.0, center + width / 2.0);
        let to_density = |v: f64| (v - b) / a / max_stored;
        let (d0, d1) = (to_density(lo), to_density(hi));
        Some([d0.min(d1), d0.max(d1)])
    }
}

/// Facts about a volume's origin, for `vkvol info` and for mapping values back to file units.
#[derive(Clone, Debug)]
pub struct SourceInfo {
    /// The format's name (`PVM3`, `NRRD`, `synthetic sphere`, ...).
    pub format: String,
    /// The type the file stored.
    pub source_type: SourceType,
    /// Min and max of the file's values, in file units (before any mapping to 8/16 bits).
    pub value_range: (f64, f64),
    /// Credits, descriptions and comments the file carries, one string each.
    pub credits: Vec<String>,
}

impl Volume {
    /// Builds a volume, checking that the voxel count matches the dimensions and the spacing is
    /// sane.
    ///
    /// # Errors
    /// [`Error::Volume`] naming `name` when a dimension is zero, the count does not match, or a
    /// spacing is not finite and positive.
    pub fn new(
        name: &str,
        dims: [u32; 3],
        spacing: [f64; 3],
        voxels: Voxels,
        info: SourceInfo,
    ) -> Result<Self> {
        let count = checked_voxel_count(name, dims)?;
        if count != voxels.len() as u64 {
            return Err(Error::volume(
                name,
                format!(
                    "{}x{}x{} needs {count} voxels, got {}",
                    dims[0],
                    dims[1],
                    dims[2],
                    voxels.len()
                ),
            ));
        }
        if let Some(s) = spacing.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
            return Err(Error::volume(
                name,
                format!("spacing {s} must be finite and > 0"),
            ));
        }
        Ok(Volume {
            dims,
            spacing,
            voxels,
            info,
            patient: None,
            display: None,
        })
    }

    /// Linear index of voxel (x, y, z).
    #[inline]
    pub fn index(&self, x: u32, y: u32, z: u32) -> usize {
        let [nx, ny, _] = self.dims;
        (x as usize) + (nx as usize) * ((y as usize) + (ny as usize) * (z as usize))
    }

    /// Normalized voxel value at (x, y, z), in [0, 1].
    #[inline]
    pub fn at(&self, x: u32, y: u32, z: u32) -> f64 {
        self.voxels.normalized(self.index(x, y, z))
    }

    /// The box half-extent `e = n s / max(n s)` (SPEC §2): the longest side has half-length 1.
    pub fn extent(&self) -> [f64; 3] {
        let size = [0, 1, 2].map(|i| f64::from(self.dims[i]) * self.spacing[i]);
        let longest = size.iter().cloned().fold(0.0, f64::max);
        size.map(|s| s / longest)
    }

    /// Bytes the 3D texture takes on the GPU.
    pub fn gpu_bytes(&self) -> u64 {
        self.voxels.len() as u64 * self.voxels.bytes_per_voxel() as u64
    }
}

/// `nx * ny * nz` as u64, or an error when a dimension is zero or the product passes
/// [`MAX_VOXELS`].
///
/// # Errors
/// [`Error::Volume`] naming `name`.
pub fn checked_voxel_count(name: &str, dims: [u32; 3]) -> Result<u64> {
    let count = nonzero_product(name, dims)?;
    let Some(count) = count.filter(|&c| c <= MAX_VOXELS) else {
        let count = count.map_or_else(|| "more than 2^64".to_string(), |c| c.to_string());
        return Err(Error::volume(
            name,
            format!(
                "dimensions {}x{}x{} give {count} voxels, more than the limit {MAX_VOXELS}",
                dims[0], dims[1], dims[2]
            ),
        ));
    };
    Ok(count)
}

/// `nx * ny * nz` for a paged volume: like [`checked_voxel_count`] but without
/// [`MAX_VOXELS`] (a paged volume is never held whole), only u64 overflow.
///
/// # Errors
/// [`Error::Volume`] naming `name` for a zero dimension or an overflow.
pub fn paged_voxel_count(name: &str, dims: [u32; 3]) -> Result<u64> {
    nonzero_product(name, dims)?.ok_or_else(|| Error::volume(name, "voxel count overflows 64 bits"))
}

/// `nx * ny * nz`, `None` past u64 (three u32 factors can pass it); an error for a zero
/// dimension.
fn nonzero_product(name: &str, dims: [u32; 3]) -> Result<Option<u64>> {
    if dims.contains(&0) {
        return Err(Error::volume(
            name,
            format!(
                "dimensions {}x{}x{} contain a zero",
                dims[0], dims[1], dims[2]
            ),
        ));
    }
    Ok(dims
        .iter()
        .try_fold(1u64, |acc, &d| acc.checked_mul(u64::from(d))))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(x: [f64; 3], y: [f64; 3]) -> PatientFrame {
        let z = [
            x[1] * y[2] - x[2] * y[1],
            x[2] * y[0] - x[0] * y[2],
            x[0] * y[1] - x[1] * y[0],
        ];
        PatientFrame {
            axes_lps: [x, y, z],
            origin_lps: [0.0; 3],
            value_from_stored: (1.0, 0.0),
            unit: String::new(),
            window: None,
        }
    }

    /// The angles give back the rotation through the scene's own model math (Rz Ry Rx), also
    /// where Y turns by 90 degrees (sagittal rows along A-P).
    #[test]
    fn rotation_deg_rebuilds_the_patient_rotation() {
        let (c, s) = (0.6, 0.8);
        let cases = [
            frame([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]),   // axial
            frame([1.0, 0.0, 0.0], [0.0, 0.0, -1.0]),  // coronal
            frame([0.0, 1.0, 0.0], [0.0, 0.0, -1.0]),  // sagittal
            frame([0.0, -1.0, 0.0], [0.0, 0.0, -1.0]), // sagittal, rows to anterior
            frame([c, s, 0.0], [-s, c, 0.0]),          // axial, turned
            frame([c, 0.0, s], [0.0, 1.0, 0.0]),       // oblique
        ];
        for p in cases {
            let [a, b, g] = p.rotation_deg().map(f64::to_radians);
            let m = glam::DMat3::from_rotation_z(g)
                * glam::DMat3::from_rotation_y(b)
                * glam::DMat3::from_rotation_x(a);
            let r = p.world_from_unit_rotation();
            for (i, row) in r.iter().enumerate() {
                for (j, v) in row.iter().enumerate() {
                    assert!(
                        (m.col(j)[i] - v).abs() < 1e-9,
                        "{:?}: {m:?} vs {r:?}",
                        p.axes_lps
                    );
                }
            }
        }
    }
}
