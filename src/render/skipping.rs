//! Empty-space skipping: the occupancy grid and the empty-brick mask.
//!
//! `minmax.comp` computes, once per uploaded volume, each brick's (min, max) normalized value
//! including a one-voxel apron. The host keeps that small grid and derives the mask from it
//! whenever the transfer function, window, threshold or pass changes: a brick is empty when no
//! sample whose position lies in it can add anything. With a prefix sum of the LUT's alpha, the
//! test is O(1) per brick. The passes then jump over empty bricks, staying on the sample lattice
//! `t0 + (k + j) step`, so the image is the same as without skipping (the tests hold it to
//! exactly the same).

use crate::scene::{Classification, Scene};
use crate::transfer::{LUT_SIZE, Lut};

use super::Pass;

/// Voxels per brick side (16 beat 8 on 4 of 5 benchmark scenes: `docs/perf.md`).
pub const BRICK_SIDE: u32 = 16;

/// Bricks per axis for a volume of `dims` voxels.
pub fn grid_dims(dims: [u32; 3]) -> [u32; 3] {
    dims.map(|n| n.div_ceil(BRICK_SIDE))
}

/// The occupancy grid: (min, max) normalized value of each brick, x fastest.
#[derive(Clone, Debug, PartialEq)]
pub struct BrickGrid {
    /// Bricks per axis.
    pub dims: [u32; 3],
    /// Per brick (min, max), in [0, 1].
    pub ranges: Vec<[f32; 2]>,
}

/// What decides the mask; a new mask is built only when this changes.
#[derive(Clone, Debug, PartialEq)]
pub struct MaskKey {
    pass: Pass,
    classification: Classification,
    threshold: f64,
    window: [f64; 2],
    alpha: Vec<f64>,
}

impl MaskKey {
    /// The key of `scene` rendered with `pass`.
    pub fn new(scene: &Scene, pass: Pass, lut: &Lut) -> MaskKey {
        MaskKey {
            pass,
            classification: scene.render.classification,
            threshold: scene.render.threshold,
            window: scene.volume.window,
            alpha: lut.entries.iter().map(|e| e[3]).collect(),
        }
    }
}

impl BrickGrid {
    /// The mask for `key`: 1 for a brick where no sample can add anything, else 0.
    pub fn empty_mask(&self, key: &MaskKey) -> Vec<u32> {
        // prefix[i] = sum of alpha over entries 0..i.
        let mut prefix = Vec::with_capacity(LUT_SIZE + 1);
        prefix.push(0.0);
        for a in &key.alpha {
            prefix.push(prefix[prefix.len() - 1] + a.max(0.0));
        }
        // The window exactly as the shaders apply it, in f32: `clamp((v - lo) * scale, 0, 1)`.
        // Every sample interpolates voxels of its brick, so its density lies in the range of
        // the brick's min and max mapped this way (the map is monotonic).
        let [lo, hi] = key.window;
        let (lo32, scale32) = (lo as f32, (1.0 / (hi - lo)) as f32);
        let density = |v: f32| f64::from(((v - lo32) * scale32).clamp(0.0, 1.0));
        self.ranges
            .iter()
            .map(|&[v_min, v_max]| {
                let d_max = density(v_max);
                // Samples at or below the threshold add nothing, in every pass.
                if d_max <= key.threshold {
                    return 1;
                }
                let only_threshold = matches!(key.pass, Pass::Mip | Pass::Iso | Pass::Ceiling)
                    || key.classification == Classification::Gray;
                if only_threshold {
                    // MIP and isosurfaces look at d alone; gray opacity is d, > 0 above it.
                    return 0;
                }
                let d_min = density(v_min).max(key.threshold);
                // LUT(d) interpolates entries floor(x) and floor(x) + 1 at x = d N - 0.5; one
                // more entry below covers a sampler that rounds x down by a sub-texel step.
                let n = LUT_SIZE as f64;
                let first =
                    ((d_min * n - 0.5).clamp(0.0, n - 1.0).floor() as usize).saturating_sub(1);
                let last =
                    ((d_max * n - 0.5).clamp(0.0, n - 1.0).floor() as usize + 1).min(LUT_SIZE - 1);
                u32::from(prefix[last + 1] - prefix[first] == 0.0)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transfer::TransferFunction;

    /// Transparent up to d = 0.5, then a ramp to opaque white.
    fn opaque_above_half() -> TransferFunction {
        let point = |d, a| crate::transfer::Point { d, rgba: [a; 4] };
        TransferFunction::Points(vec![point(0.0, 0.0), point(0.5, 0.0), point(1.0, 1.0)])
    }

    fn key(scene: &Scene, pass: Pass) -> MaskKey {
        MaskKey::new(scene, pass, &scene.transfer_function.bake())
    }

    #[test]
    fn grid_rounds_up() {
        let b = BRICK_SIDE;
        assert_eq!(grid_dims([b, b + 1, 18 * b + 13]), [1, 2, 19]);
    }

    #[test]
    fn mask_follows_tf_alpha_and_threshold() {
        let grid = BrickGrid {
            dims: [3, 1, 1],
            ranges: vec![[0.0, 0.0], [0.1, 0.3], [0.6, 0.9]],
        };
        let mut scene = Scene::builtin_default();
        // Opaque only above 0.5: the first two bricks are empty, the third is not.
        scene.transfer_function = opaque_above_half();
        assert_eq!(grid.empty_mask(&key(&scene, Pass::Dvr)), vec![1, 1, 0]);
        // MIP ignores the TF's alpha: only the threshold counts.
        assert_eq!(grid.empty_mask(&key(&scene, Pass::Mip)), vec![1, 0, 0]);
        scene.render.threshold = 0.95;
        assert_eq!(grid.empty_mask(&key(&scene, Pass::Mip)), vec![1, 1, 1]);
        // The identity ramp's LUT is opaque even at 0 (entry 0 holds d = 0.5 / 256), but
        // d = 0 is at the threshold 0 and adds nothing: only the all-zero brick is empty.
        scene.render.threshold = 0.0;
        scene.transfer_function = TransferFunction::default();
        assert_eq!(grid.empty_mask(&key(&scene, Pass::Dvr)), vec![1, 0, 0]);
    }

    #[test]
    fn a_range_touching_an_opaque_entry_is_not_empty() {
        // Alpha is zero up to d = 0.5 exactly, then rises: a brick reaching 0.5 can see the
        // first non-zero LUT entry through interpolation.
        let grid = BrickGrid {
            dims: [1, 1, 1],
            ranges: vec![[0.0, 0.5]],
        };
        let mut scene = Scene::builtin_default();
        scene.transfer_function = opaque_above_half();
        assert_eq!(grid.empty_mask(&key(&scene, Pass::Dvr)), vec![0]);
    }
}
