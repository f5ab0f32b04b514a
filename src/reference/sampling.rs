//! Trilinear density with exact f64 weights (SPEC §2); for accuracy studies, optionally the
//! analytic field a synthetic volume was sampled from.

use std::sync::OnceLock;

use glam::DVec3;

use crate::volume::synthetic::FieldKind;
use crate::volume::{Volume, Voxels};

/// A volume seen as a continuous density field over U.
#[derive(Clone, Copy)]
pub struct Field<'a> {
    volume: &'a Volume,
    window: [f64; 2],
    /// Evaluate this field exactly instead of interpolating the voxels (studies of the
    /// methods' order on a density that is smooth along every ray; no GPU pass can do this).
    analytic: Option<FieldKind>,
    /// [`normalized_values`] of the volume's voxel type.
    values: &'static [f64],
}

impl<'a> Field<'a> {
    /// The field of `volume` through `window`.
    pub fn new(volume: &'a Volume, window: [f64; 2]) -> Self {
        Field {
            volume,
            window,
            analytic: None,
            values: normalized_values(&volume.voxels),
        }
    }

    /// The analytic field `kind` through `window`, on `volume`'s box (its voxels unused).
    pub fn analytic(volume: &'a Volume, window: [f64; 2], kind: FieldKind) -> Self {
        Field {
            volume,
            window,
            analytic: Some(kind),
            values: normalized_values(&volume.voxels),
        }
    }

    /// The underlying volume.
    pub fn volume(&self) -> &'a Volume {
        self.volume
    }

    /// Voxel counts of the underlying volume.
    pub fn dims(&self) -> [u32; 3] {
        self.volume.dims
    }

    /// Trilinear interpolation of the normalized voxel values at `u` in U, clamped to the edge
    /// texels: texel space `x = (u + 1) / 2 * n - 0.5`.
    pub fn value(&self, u: DVec3) -> f64 {
        if let Some(kind) = self.analytic {
            return kind.eval(u.to_array());
        }
        let n = self.volume.dims;
        let mut i0 = [0u32; 3];
        let mut i1 = [0u32; 3];
        let mut w = [0.0; 3];
        for a in 0..3 {
            let size = f64::from(n[a]);
            let x = (u[a] + 1.0) * 0.5 * size - 0.5;
            let lo = floor_i64(x);
            w[a] = x - lo as f64;
            let max = (n[a] - 1) as i64;
            i0[a] = lo.clamp(0, max) as u32;
            i1[a] = (lo + 1).clamp(0, max) as u32;
        }
        // `Volume::at`, with the voxel type matched once per sample instead of per voxel and
        // the division by the type's range read from a table of the same quotients.
        let volume = self.volume;
        let values = self.values;
        let v = |x: u32, y: u32, z: u32| match &volume.voxels {
            Voxels::U8(v) => values[usize::from(v[volume.index(x, y, z)])],
            Voxels::U16(v) => values[usize::from(v[volume.index(x, y, z)])],
        };
        let lerp = |a: f64, b: f64, t: f64| a + t * (b - a);
        let c00 = lerp(v(i0[0], i0[1], i0[2]), v(i1[0], i0[1], i0[2]), w[0]);
        let c10 = lerp(v(i0[0], i1[1], i0[2]), v(i1[0], i1[1], i0[2]), w[0]);
        let c01 = lerp(v(i0[0], i0[1], i1[2]), v(i1[0], i0[1], i1[2]), w[0]);
        let c11 = lerp(v(i0[0], i1[1], i1[2]), v(i1[0], i1[1], i1[2]), w[0]);
        lerp(lerp(c00, c10, w[1]), lerp(c01, c11, w[1]), w[2])
    }

    /// The density `d`: the interpolated value through the window, clamped to [0, 1].
    pub fn density(&self, u: DVec3) -> f64 {
        let [lo, hi] = self.window;
        ((self.value(u) - lo) / (hi - lo)).clamp(0.0, 1.0)
    }
}

/// Every stored value's normalized value, `Voxels::normalized`'s quotient, by stored value:
/// built once per voxel type.
fn normalized_values(voxels: &Voxels) -> &'static [f64] {
    static U8: OnceLock<Vec<f64>> = OnceLock::new();
    static U16: OnceLock<Vec<f64>> = OnceLock::new();
    match voxels {
        Voxels::U8(_) => U8.get_or_init(|| {
            let v = Voxels::U8((0..=u8::MAX).collect());
            (0..v.len()).map(|i| v.normalized(i)).collect()
        }),
        Voxels::U16(_) => U16.get_or_init(|| {
            let v = Voxels::U16((0..=u16::MAX).collect());
            (0..v.len()).map(|i| v.normalized(i)).collect()
        }),
    }
}

/// `x.floor() as i64`, without libm's `floor` call (the reference's hottest lines): the cast
/// truncates, one down where that rounded up. Exact for every `|x| < 2^53`; positions in U
/// keep texel coordinates far inside that.
fn floor_i64(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) > x { t - 1 } else { t }
}

#[cfg(test)]
mod tests {
    use super::floor_i64;

    #[test]
    fn floor_i64_is_floor() {
        for x in [
            -2.5, -2.0, -1.0, -0.5, -1e-300, -0.0, 0.0, 1e-300, 0.5, 1.0, 63.5, 64.0, 1e12,
        ] {
            assert_eq!(floor_i64(x), x.floor() as i64, "{x}");
        }
        let mut x = -70.0;
        while x < 70.0 {
            assert_eq!(floor_i64(x), x.floor() as i64, "{x}");
            x += 0.0137;
        }
    }
}
