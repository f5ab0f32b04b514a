//! Trilinear density with exact f64 weights (SPEC §2); for accuracy studies, optionally the
//! analytic field a synthetic volume was sampled from.

use glam::DVec3;

use crate::volume::Volume;
use crate::volume::synthetic::FieldKind;

/// A volume seen as a continuous density field over U.
#[derive(Clone, Copy)]
pub struct Field<'a> {
    volume: &'a Volume,
    window: [f64; 2],
    /// Evaluate this field exactly instead of interpolating the voxels (studies of the
    /// methods' order on a density that is smooth along every ray; no GPU pass can do this).
    analytic: Option<FieldKind>,
}

impl<'a> Field<'a> {
    /// The field of `volume` through `window`.
    pub fn new(volume: &'a Volume, window: [f64; 2]) -> Self {
        Field {
            volume,
            window,
            analytic: None,
        }
    }

    /// The analytic field `kind` through `window`, on `volume`'s box (its voxels unused).
    pub fn analytic(volume: &'a Volume, window: [f64; 2], kind: FieldKind) -> Self {
        Field {
            volume,
            window,
            analytic: Some(kind),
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
            let f = x.floor();
            w[a] = x - f;
            let max = (n[a] - 1) as i64;
            let lo = f as i64;
            i0[a] = lo.clamp(0, max) as u32;
            i1[a] = (lo + 1).clamp(0, max) as u32;
        }
        let v = |x: u32, y: u32, z: u32| self.volume.at(x, y, z);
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
