//! Descriptor set layouts, descriptor sets and compute pipelines built from embedded SPIR-V.

use std::sync::Arc;

use ash::vk;

use super::Device;
use super::census::{self, Kind};
use super::error::VkResultExt;
use crate::error::{Error, Result};

/// A descriptor set layout: the binding table a pass declares.
pub struct SetLayout {
    /// The handle.
    pub raw: vk::DescriptorSetLayout,
    /// `(binding, type)` in binding order.
    pub bindings: Vec<(u32, vk::DescriptorType)>,
    device: Arc<Device>,
}

impl SetLayout {
    /// A layout with one descriptor of each `(binding, type)`, visible to compute.
    ///
    /// # Errors
    /// [`Error::Vulkan`].
    pub fn new(
        device: &Arc<Device>,
        name: &str,
        bindings: &[(u32, vk::DescriptorType)],
    ) -> Result<SetLayout> {
        let layout_bindings: Vec<_> = bindings
            .iter()
            .map(|&(binding, ty)| {
                vk::DescriptorSetLayoutBinding::default()
                    .binding(binding)
                    .descriptor_type(ty)
                    .descriptor_count(1)
                    .stage_flags(vk::ShaderStageFlags::COMPUTE)
            })
            .collect();
        let layout_info = vk::DescriptorSetLayoutCreateInfo::default().bindings(&layout_bindings);
        // SAFETY: valid create info.
        let raw = unsafe { device.raw.create_descriptor_set_layout(&layout_info, None) }
            .call("vkCreateDescriptorSetLayout")?;
        census::created(Kind::SetLayout);
        device.set_name(raw, name);
        Ok(SetLayout {
            raw,
            bindings: bindings.to_vec(),
            device: device.clone(),
        })
    }
}

impl Drop for SetLayout {
    fn drop(&mut self) {
        // SAFETY: pipelines and sets made from it hold no reference at the Vulkan level once
        // created; the owner drops it after them anyway.
        unsafe {
            self.device
                .raw
                .destroy_descriptor_set_layout(self.raw, None)
        };
        census::destroyed(Kind::SetLayout);
    }
}

/// A descriptor pool holding exactly one set of a [`SetLayout`].
pub struct DescriptorSet {
    /// The set.
    pub raw: vk::DescriptorSet,
    pool: vk::DescriptorPool,
    device: Arc<Device>,
}

impl DescriptorSet {
    /// Allocates one set of `layout`.
    ///
    /// # Errors
    /// [`Error::Vulkan`].
    pub fn new(device: &Arc<Device>, layout: &SetLayout) -> Result<DescriptorSet> {
        let sizes: Vec<_> = layout
            .bindings
            .iter()
            .map(|&(_, ty)| vk::DescriptorPoolSize {
                ty,
                descriptor_count: 1,
            })
            .collect();
        let pool_info = vk::DescriptorPoolCreateInfo::default()
            .max_sets(1)
            .pool_sizes(&sizes);
        // SAFETY: valid create info.
        let pool = unsafe { device.raw.create_descriptor_pool(&pool_info, None) }
            .call("vkCreateDescriptorPool")?;
        census::created(Kind::DescriptorPool);
        let mut set = DescriptorSet {
            raw: vk::DescriptorSet::null(),
            pool,
            device: device.clone(),
        };
        let layouts = [layout.raw];
        let alloc_info = vk::DescriptorSetAllocateInfo::default()
            .descriptor_pool(pool)
            .set_layouts(&layouts);
        // SAFETY: the pool has room for exactly this set.
        set.raw = unsafe { device.raw.allocate_descriptor_sets(&alloc_info) }
            .call("vkAllocateDescriptorSets")?[0];
        census::created(Kind::DescriptorSet);
        Ok(set)
    }

    /// Points `binding` at an image view (sampled or storage, per `ty`) in `layout`.
    pub fn write_image(
        &self,
        binding: u32,
        ty: vk::DescriptorType,
        view: vk::ImageView,
        layout: vk::ImageLayout,
    ) {
        let info = [vk::DescriptorImageInfo::default()
            .image_view(view)
            .image_layout(layout)];
        let write = vk::WriteDescriptorSet::default()
            .dst_set(self.raw)
            .dst_binding(binding)
            .descriptor_type(ty)
            .image_info(&info);
        // SAFETY: the caller updates only while no submitted work uses the set.
        unsafe { self.device.raw.update_descriptor_sets(&[write], &[]) };
    }

    /// Points `binding` at a sampler.
    pub fn write_sampler(&self, binding: u32, sampler: vk::Sampler) {
        let info = [vk::DescriptorImageInfo::default().sampler(sampler)];
        let write = vk::WriteDescriptorSet::default()
            .dst_set(self.raw)
            .dst_binding(binding)
            .descriptor_type(vk::DescriptorType::SAMPLER)
            .image_info(&info);
        // SAFETY: as in `write_image`.
        unsafe { self.device.raw.update_descriptor_sets(&[write], &[]) };
    }

    /// Points `binding` at a whole buffer.
    pub fn write_buffer(&self, binding: u32, ty: vk::DescriptorType, buffer: vk::Buffer) {
        let info = [vk::DescriptorBufferInfo::default()
            .buffer(buffer)
            .offset(0)
            .range(vk::WHOLE_SIZE)];
        let write = vk::WriteDescriptorSet::default()
            .dst_set(self.raw)
            .dst_binding(binding)
            .descriptor_type(ty)
            .buffer_info(&info);
        // SAFETY: as in `write_image`.
        unsafe { self.device.raw.update_descriptor_sets(&[write], &[]) };
    }
}

impl Drop for DescriptorSet {
    fn drop(&mut self) {
        // SAFETY: no pending work uses the set; destroying the pool frees it.
        unsafe { self.device.raw.destroy_descriptor_pool(self.pool, None) };
        census::destroyed(Kind::DescriptorPool);
        if self.raw != vk::DescriptorSet::null() {
            census::destroyed(Kind::DescriptorSet);
        }
    }
}

/// The specialization constant ID of the passes' `FLAG_*` bits (`scene_flags` in
/// `glsl/common.glsl`; `build.rs` makes the constant).
pub const SPEC_FLAGS: u32 = 0;

/// The push constants every compute pipeline takes: the index of the parameter block the passes
/// read (always 0: `glsl/common.glsl` says why it is pushed).
pub const PUSH_CONSTANT_BYTES: u32 = 4;

/// A compute pipeline and its layout.
pub struct ComputePipeline {
    /// The pipeline.
    pub raw: vk::Pipeline,
    /// Its layout: one descriptor set and [`PUSH_CONSTANT_BYTES`] of push constants.
    pub layout: vk::PipelineLayout,
    device: Arc<Device>,
}

impl ComputePipeline {
    /// Builds a pipeline from SPIR-V bytes (entry point `main`) over one set layout, with
    /// specialization constant [`SPEC_FLAGS`] set to `flags` (a module without it ignores it).
    ///
    /// # Errors
    /// [`Error::Vulkan`]; malformed SPIR-V bytes give an I/O-style [`Error::Vulkan`] with
    /// `ERROR_INVALID_SHADER_NV`.
    pub fn new(
        device: &Arc<Device>,
        name: &str,
        spirv: &[u8],
        set_layout: &SetLayout,
        flags: u32,
    ) -> Result<ComputePipeline> {
        let code =
            ash::util::read_spv(&mut std::io::Cursor::new(spirv)).map_err(|_| Error::Vulkan {
                call: "ash::util::read_spv",
                result: vk::Result::ERROR_INVALID_SHADER_NV.into(),
            })?;
        let layouts = [set_layout.raw];
        let push = [vk::PushConstantRange::default()
            .stage_flags(vk::ShaderStageFlags::COMPUTE)
            .offset(0)
            .size(PUSH_CONSTANT_BYTES)];
        let layout_info = vk::PipelineLayoutCreateInfo::default()
            .set_layouts(&layouts)
            .push_constant_ranges(&push);
        // SAFETY: valid create info.
        let layout = unsafe { device.raw.create_pipeline_layout(&layout_info, None) }
            .call("vkCreatePipelineLayout")?;
        census::created(Kind::PipelineLayout);
        let mut pipeline = ComputePipeline {
            raw: vk::Pipeline::null(),
            layout,
            device: device.clone(),
        };
        device.set_name(layout, &format!("{name} layout"));
        let module_info = vk::ShaderModuleCreateInfo::default().code(&code);
        // SAFETY: `code` is SPIR-V words produced by build.rs and validated by naga.
        let module = unsafe { device.raw.create_shader_module(&module_info, None) }
            .call("vkCreateShaderModule")?;
        let entries = [vk::SpecializationMapEntry::default()
            .constant_id(SPEC_FLAGS)
            .offset(0)
            .size(std::mem::size_of::<u32>())];
        let data = flags.to_ne_bytes();
        let specialization = vk::SpecializationInfo::default()
            .map_entries(&entries)
            .data(&data);
        let stage = vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::COMPUTE)
            .module(module)
            .name(c"main")
            .specialization_info(&specialization);
        let pipeline_info = vk::ComputePipelineCreateInfo::default()
            .stage(stage)
            .layout(layout);
        // SAFETY: module and layout are live for the call.
        let created = unsafe {
            device
                .raw
                .create_compute_pipelines(vk::PipelineCache::null(), &[pipeline_info], None)
        };
        // SAFETY: a module may be destroyed once pipelines from it are created.
        unsafe { device.raw.destroy_shader_module(module, None) };
        pipeline.raw = created
            .map_err(|(_, result)| Error::Vulkan {
                call: "vkCreateComputePipelines",
                result: result.into(),
            })?
            .into_iter()
            .next()
            .unwrap_or_default();
        if pipeline.raw != vk::Pipeline::null() {
            census::created(Kind::Pipeline);
        }
        device.set_name(pipeline.raw, name);
        Ok(pipeline)
    }
}

impl Drop for ComputePipeline {
    fn drop(&mut self) {
        // SAFETY: no pending work uses the pipeline.
        unsafe {
            if self.raw != vk::Pipeline::null() {
                self.device.raw.destroy_pipeline(self.raw, None);
                census::destroyed(Kind::Pipeline);
            }
            self.device.raw.destroy_pipeline_layout(self.layout, None);
        }
        census::destroyed(Kind::PipelineLayout);
    }
}
