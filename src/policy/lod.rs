//! Level-of-detail choice (SPEC §8): which level of a volume's pyramid a sample reads.
//!
//! `render.lod` is a fixed level or `"auto"`; `"auto"` takes, for a sample at world distance `t`
//! from the eye, `clamp(floor(log2(w(t) / v0)) + lod_bias, 0, last)` with `w(t) = 2 t
//! tan(fov_y / 2) / height` the world width of a pixel at `t` and `v0` the world size of a
//! level-0 voxel along its shortest side. The GPU evaluates the same formula in f32
//! (`glsl/`), the reference here in f64.

/// How a scene picks levels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lod {
    /// Level `min(l, last)` everywhere (`0`: the unpaged image).
    Fixed(u32),
    /// SPEC §8's distance rule with the scene's integer bias.
    Auto {
        /// `render.lod_bias`.
        bias: i32,
    },
}

impl Default for Lod {
    fn default() -> Self {
        Lod::Fixed(0)
    }
}

/// What the distance rule needs to know of a frame: the pixel's angular size and level 0's
/// voxel size in the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LodFrame {
    /// `2 tan(fov_y / 2) / height`: a pixel's world width per unit of distance.
    pub pixel_per_distance: f64,
    /// `v0`: the world size of a level-0 voxel along its shortest side.
    pub voxel_world: f64,
    /// The last level's index.
    pub last: u32,
}

impl LodFrame {
    /// The frame for a camera of `fov_y_deg` and `height` pixels over a volume whose level 0
    /// has `dims` voxels and a world box of half-sizes `half_world` (`scale * e` per axis, SPEC
    /// §2), with `levels` levels.
    pub fn new(
        fov_y_deg: f64,
        height: u32,
        dims: [u32; 3],
        half_world: [f64; 3],
        levels: u32,
    ) -> Self {
        let voxel_world = (0..3)
            .map(|i| 2.0 * half_world[i] / f64::from(dims[i].max(1)))
            .fold(f64::INFINITY, f64::min);
        LodFrame {
            pixel_per_distance: 2.0 * (fov_y_deg.to_radians() / 2.0).tan()
                / f64::from(height.max(1)),
            voxel_world,
            last: levels.saturating_sub(1),
        }
    }

    /// The level a sample at world distance `t` from the eye reads under `lod`.
    pub fn level(&self, lod: Lod, t: f64) -> u32 {
        match lod {
            Lod::Fixed(l) => l.min(self.last),
            Lod::Auto { bias } => {
                let ratio = t * self.pixel_per_distance / self.voxel_world;
                // log2 of 0 (a sample at the eye) is -inf: level 0, as the clamp says.
                let l = ratio.log2().floor() + f64::from(bias);
                if l.is_nan() || l <= 0.0 {
                    0
                } else {
                    (l as u64).min(u64::from(self.last)) as u32
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auto_doubles_its_level_with_distance() {
        // 512 px at 90 degrees: a pixel is 2 / 512 per unit distance; 256 voxels over 2 world
        // units: v0 = 1/128. w(t) / v0 = t / 2: level 0 below t = 4, 1 from 4, 2 from 8.
        let f = LodFrame::new(90.0, 512, [256; 3], [1.0; 3], 4);
        let auto = Lod::Auto { bias: 0 };
        assert_eq!(f.level(auto, 0.0), 0);
        assert_eq!(f.level(auto, 3.99), 0);
        assert_eq!(f.level(auto, 4.01), 1);
        assert_eq!(f.level(auto, 8.01), 2);
        assert_eq!(f.level(auto, 1e9), 3);
        assert_eq!(f.level(Lod::Auto { bias: 1 }, 3.99), 1);
        assert_eq!(f.level(Lod::Auto { bias: -5 }, 100.0), 0);
        assert_eq!(f.level(Lod::Fixed(7), 0.0), 3);
    }
}
