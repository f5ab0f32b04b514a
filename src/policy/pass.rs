//! The passes by name: what both the renderer (which builds one pipeline per pass) and the
//! reference (which follows the same skipping rules per pass) call a pass. No Vulkan.

use crate::scene::{Mode, Scene};

/// A compute pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Pass {
    /// Direct volume rendering.
    Dvr,
    /// Maximum intensity projection.
    Mip,
    /// First-hit isosurface with Phong lighting (SPEC §6).
    Iso,
    /// The sampling ceiling: the DVR rays' samples and nothing else.
    Ceiling,
    /// Direct volume rendering with pre-integrated classification (SPEC §4).
    DvrPreint,
}

impl Pass {
    /// The pass for a scene: its mode's, or the pre-integrated DVR pass when
    /// `render.preintegrated` is on.
    pub fn for_scene(scene: &Scene) -> Pass {
        match scene.render.mode {
            Mode::Dvr if scene.render.preintegrated => Pass::DvrPreint,
            Mode::Dvr => Pass::Dvr,
            Mode::Mip => Pass::Mip,
            Mode::Iso => Pass::Iso,
        }
    }

    /// The shader's file stem.
    pub fn name(self) -> &'static str {
        match self {
            Pass::Dvr => "dvr",
            Pass::Mip => "mip",
            Pass::Iso => "iso",
            Pass::Ceiling => "ceiling",
            Pass::DvrPreint => "dvr_preint",
        }
    }

    /// Whether the pass can skip empty bricks. The ceiling samples everything by definition;
    /// pre-integration composites the segments at a skipped run's two ends (its own mask:
    /// `policy::skipping`).
    pub fn skips(self) -> bool {
        matches!(self, Pass::Dvr | Pass::DvrPreint | Pass::Mip | Pass::Iso)
    }
}
