//! The reference at any level choice (SPEC §8): `render.lod` fixed or `"auto"`, rendered from
//! the levels themselves, unpaged, so every paged GPU image has a CPU image to equal.
//!
//! Every level spans the same box U (texel space `uvw * n_l - 0.5`, as [`Field`] does for the
//! level's own dims); a sample at distance `t` reads the level [`LodFrame::level`] picks, and
//! its gradient taps (iso, shaded DVR) read the same level. The step is unchanged. DVR, MIP,
//! isosurfaces and shaded DVR take levels; adaptive steps, pre-integration, the integral
//! error and precomputed gradients keep level 0 only and are refused at other levels.

use super::{Field, Reference};
use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::policy::lod::{Lod, LodFrame};
use crate::scene::{GradientSource, Scene};
use crate::volume::Volume;

/// The levels a reference samples and how it picks among them.
pub(super) struct LevelChoice<'a> {
    levels: Vec<&'a Volume>,
    lod: Lod,
    frame: LodFrame,
}

impl<'a> Reference<'a> {
    /// A reference of `scene` over a pyramid's `levels` (level 0 first, each level whole),
    /// choosing levels by `lod`. `Lod::Fixed(0)` is [`Reference::new`]'s image exactly.
    ///
    /// # Errors
    /// [`Error::Scene`] for no levels, or (at a choice other than level 0) a scene that asks
    /// for adaptive steps, pre-integration, an integral error or precomputed gradients.
    pub fn with_levels(scene: &'a Scene, levels: &[&'a Volume], lod: Lod) -> Result<Self> {
        let Some(&level0) = levels.first() else {
            return Err(Error::scene(
                "render.lod",
                "the reference needs at least level 0",
            ));
        };
        let r = &scene.render;
        let precomputed = r
            .shading
            .as_ref()
            .is_some_and(|s| s.gradients == GradientSource::Precomputed);
        let unsupported = [
            (r.adaptive_error > 0.0, "render.adaptive_error"),
            (r.preintegrated, "render.preintegrated"),
            (r.integral_error > 0.0, "render.integral_error"),
            (precomputed, "render.shading.gradients"),
        ];
        if lod != Lod::Fixed(0)
            && let Some((_, key)) = unsupported.iter().find(|(on, _)| *on)
        {
            return Err(Error::scene(
                *key,
                "not supported yet with render.lod other than 0 (the reference samples level 0 \
                 there)",
            ));
        }
        let mut reference = Reference::new(scene, level0);
        let half_world = level0.extent().map(|e| e * scene.model.scale);
        let frame = LodFrame::new(
            scene.camera.fov_y_deg,
            scene.camera.height,
            level0.dims,
            half_world,
            levels.len() as u32,
        );
        reference.lod = Some(LevelChoice {
            levels: levels.to_vec(),
            lod,
            frame,
        });
        Ok(reference)
    }

    /// The level a sample at world distance `t` from the eye reads (0 without levels).
    pub fn level_at(&self, t: f64) -> u32 {
        self.lod.as_ref().map_or(0, |c| c.frame.level(c.lod, t))
    }

    /// The density field a sample at distance `t` reads: its level's, or the reference's own
    /// field without levels.
    pub(super) fn field_at(&self, t: f64) -> Field<'a> {
        match &self.lod {
            None => self.field,
            Some(c) => Field::new(
                c.levels[c.frame.level(c.lod, t) as usize],
                self.scene.volume.window,
            ),
        }
    }
}

/// Renders `scene` from a pyramid's `levels` (level 0 first) with the level choice `lod`.
///
/// # Errors
/// As [`Reference::with_levels`].
pub fn render_levels(scene: &Scene, levels: &[&Volume], lod: Lod) -> Result<Frame> {
    Ok(Reference::with_levels(scene, levels, lod)?.render())
}
