//! The pre-integration table on the GPU (binding 8, read by `glsl/dvr_preint.comp`).
//!
//! The table is built on the CPU ([`PreintTable::build`], about 0.1 s for 256² entries on two
//! cores; the time of the last build is kept for the CLI to print) and uploaded as a 2D RGBA32F
//! texture sampled with the linear clamp sampler. It is rebuilt only when its key changes: the
//! baked LUT, the step and the reference step. Owns nothing but the texture and its key.

use std::sync::Arc;
use std::time::Instant;

use crate::vk::raw as vk;

use super::upload::upload_image;
use super::{LUT_FORMAT, Renderer};
use crate::error::Result;
use crate::scene::Scene;
use crate::transfer::Lut;
use crate::transfer::preint::{PREINT_SIZE, PreintTable};
use crate::vk::{DescriptorSet, Device, Image, ImageDesc, ImageKind};

/// The table texture and what it was built from.
pub(super) struct PreintTexture {
    image: Image,
    /// `(LUT, step, reference_step)` of the uploaded table; `None` before the first build.
    key: Option<(Lut, f64, f64)>,
    /// Milliseconds the last CPU build took.
    build_ms: Option<f64>,
}

impl PreintTexture {
    /// Creates the texture (contents undefined until the first upload) and points binding 8
    /// of `set` at it.
    pub(super) fn new(device: &Arc<Device>, set: &DescriptorSet) -> Result<PreintTexture> {
        let side = PREINT_SIZE as u32;
        let image = Image::new(
            device,
            &ImageDesc {
                name: "pre-integration table",
                kind: ImageKind::D2(side, side),
                // The LUT's format: its sampled, filtered and transfer-dst support was checked.
                format: LUT_FORMAT,
                usage: vk::ImageUsageFlags::SAMPLED | vk::ImageUsageFlags::TRANSFER_DST,
            },
        )?;
        // Binding 8: the table, read only by the pre-integrated pass.
        set.write_image(
            8,
            vk::DescriptorType::SAMPLED_IMAGE,
            image.view,
            vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
        );
        Ok(PreintTexture {
            image,
            key: None,
            build_ms: None,
        })
    }
}

impl Renderer {
    /// Builds and uploads the pre-integration table for `scene` unless the one on the GPU was
    /// built from the same LUT, step and reference step.
    pub(super) fn update_preint(&mut self, scene: &Scene) -> Result<()> {
        let r = &scene.render;
        let (step, reference_step) = (r.step, r.absorption_reference_step());
        let lut = scene.transfer_function.bake();
        let fresh = self
            .preint
            .key
            .as_ref()
            .is_some_and(|(l, s, rs)| *l == lut && *s == step && *rs == reference_step);
        if fresh {
            return Ok(());
        }
        let start = Instant::now();
        let table = PreintTable::build(&lut, step, reference_step);
        self.preint.build_ms = Some(start.elapsed().as_secs_f64() * 1e3);
        let texels = table.to_f32();
        upload_image(
            &self.device,
            &mut self.commands,
            &self.preint.image,
            bytemuck::cast_slice(&texels),
        )?;
        self.preint.key = Some((lut, step, reference_step));
        Ok(())
    }

    /// Milliseconds the last pre-integration table build took on the CPU (`None` before the
    /// first pre-integrated render).
    pub fn preint_build_ms(&self) -> Option<f64> {
        self.preint.build_ms
    }
}
