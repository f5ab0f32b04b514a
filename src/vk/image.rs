//! Images with their view and memory, and samplers.

use std::sync::Arc;

use ash::vk;
use gpu_allocator::MemoryLocation;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme};

use super::Device;
use super::census::{self, Kind};
use super::error::VkResultExt;
use crate::error::{Error, Result};

/// Image dimensionality and size.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageKind {
    /// A 1D image of width w.
    D1(u32),
    /// A 2D image.
    D2(u32, u32),
    /// A 3D image.
    D3(u32, u32, u32),
    /// An array of `layers` 2D images of w x h, filtered within a layer only.
    D2Array(u32, u32, u32),
}

impl ImageKind {
    /// The extent.
    pub fn extent(self) -> vk::Extent3D {
        let (width, height, depth) = match self {
            ImageKind::D1(w) => (w, 1, 1),
            ImageKind::D2(w, h) => (w, h, 1),
            ImageKind::D3(w, h, d) => (w, h, d),
            ImageKind::D2Array(w, h, _) => (w, h, 1),
        };
        vk::Extent3D {
            width,
            height,
            depth,
        }
    }

    fn types(self) -> (vk::ImageType, vk::ImageViewType) {
        match self {
            ImageKind::D1(_) => (vk::ImageType::TYPE_1D, vk::ImageViewType::TYPE_1D),
            ImageKind::D2(..) => (vk::ImageType::TYPE_2D, vk::ImageViewType::TYPE_2D),
            ImageKind::D3(..) => (vk::ImageType::TYPE_3D, vk::ImageViewType::TYPE_3D),
            ImageKind::D2Array(..) => (vk::ImageType::TYPE_2D, vk::ImageViewType::TYPE_2D_ARRAY),
        }
    }

    /// The number of array layers (1 but for [`ImageKind::D2Array`]).
    pub fn layers(self) -> u32 {
        match self {
            ImageKind::D2Array(_, _, layers) => layers,
            _ => 1,
        }
    }
}

/// How to create an [`Image`].
#[derive(Clone, Debug)]
pub struct ImageDesc<'a> {
    /// Debug name.
    pub name: &'a str,
    /// Size and dimensionality.
    pub kind: ImageKind,
    /// Texel format.
    pub format: vk::Format,
    /// Usage flags.
    pub usage: vk::ImageUsageFlags,
}

/// A device-local image with one mip level, one layer (or an array's) and a colour view.
pub struct Image {
    /// The handle.
    pub raw: vk::Image,
    /// Its view.
    pub view: vk::ImageView,
    /// Size and dimensionality.
    pub kind: ImageKind,
    /// Texel format.
    pub format: vk::Format,
    allocation: Option<Allocation>,
    device: Arc<Device>,
}

impl Image {
    /// Creates the image, binds memory and creates its view.
    ///
    /// # Errors
    /// [`Error::Vulkan`] or [`Error::Allocation`] (out of memory).
    pub fn new(device: &Arc<Device>, desc: &ImageDesc<'_>) -> Result<Image> {
        let (image_type, view_type) = desc.kind.types();
        let image_info = vk::ImageCreateInfo::default()
            .image_type(image_type)
            .format(desc.format)
            .extent(desc.kind.extent())
            .mip_levels(1)
            .array_layers(desc.kind.layers())
            .samples(vk::SampleCountFlags::TYPE_1)
            .tiling(vk::ImageTiling::OPTIMAL)
            .usage(desc.usage)
            .sharing_mode(vk::SharingMode::EXCLUSIVE)
            .initial_layout(vk::ImageLayout::UNDEFINED);
        // SAFETY: valid create info.
        let raw = unsafe { device.raw.create_image(&image_info, None) }.call("vkCreateImage")?;
        census::created(Kind::Image);
        // Wrapped at once: from here a failure destroys what exists through Drop.
        let mut image = Image {
            raw,
            view: vk::ImageView::null(),
            kind: desc.kind,
            format: desc.format,
            allocation: None,
            device: device.clone(),
        };
        device.set_name(raw, desc.name);
        // SAFETY: live image of this device.
        let requirements = unsafe { device.raw.get_image_memory_requirements(raw) };
        let allocation = device
            .allocator()
            .allocate(&AllocationCreateDesc {
                name: desc.name,
                requirements,
                location: MemoryLocation::GpuOnly,
                linear: false,
                allocation_scheme: AllocationScheme::GpuAllocatorManaged,
            })
            .map_err(|e| Error::Allocation {
                what: format!("image `{}` ({} bytes)", desc.name, requirements.size),
                reason: e.to_string(),
            })?;
        // SAFETY: the allocation satisfies the image's requirements.
        let bound = unsafe {
            device
                .raw
                .bind_image_memory(raw, allocation.memory(), allocation.offset())
        };
        census::allocated(allocation.size());
        image.allocation = Some(allocation);
        bound.call("vkBindImageMemory")?;
        let view_info = vk::ImageViewCreateInfo::default()
            .image(raw)
            .view_type(view_type)
            .format(desc.format)
            .subresource_range(color_range());
        // SAFETY: the image is live and bound.
        image.view =
            unsafe { device.raw.create_image_view(&view_info, None) }.call("vkCreateImageView")?;
        census::created(Kind::ImageView);
        device.set_name(image.view, &format!("{} view", desc.name));
        Ok(image)
    }

    /// The image's extent.
    pub fn extent(&self) -> vk::Extent3D {
        self.kind.extent()
    }
}

/// The whole colour subresource of a one-level image, every layer.
pub fn color_range() -> vk::ImageSubresourceRange {
    vk::ImageSubresourceRange {
        aspect_mask: vk::ImageAspectFlags::COLOR,
        base_mip_level: 0,
        level_count: 1,
        base_array_layer: 0,
        layer_count: vk::REMAINING_ARRAY_LAYERS,
    }
}

impl Drop for Image {
    fn drop(&mut self) {
        // SAFETY: the owner guarantees the GPU is done with the image; view before image,
        // memory after both.
        unsafe {
            if self.view != vk::ImageView::null() {
                self.device.raw.destroy_image_view(self.view, None);
                census::destroyed(Kind::ImageView);
            }
            self.device.raw.destroy_image(self.raw, None);
            census::destroyed(Kind::Image);
        }
        if let Some(allocation) = self.allocation.take() {
            census::freed(allocation.size());
            let _ = self.device.allocator().free(allocation);
        }
    }
}

/// A sampler.
pub struct Sampler {
    /// The handle.
    pub raw: vk::Sampler,
    device: Arc<Device>,
}

impl Sampler {
    /// A linear-filtering, clamp-to-edge sampler with normalized coordinates and no mipmaps:
    /// SPEC §2's trilinear rule and §4's LUT lookup.
    ///
    /// # Errors
    /// [`Error::Vulkan`].
    pub fn linear_clamp(device: &Arc<Device>) -> Result<Sampler> {
        let sampler_info = vk::SamplerCreateInfo::default()
            .mag_filter(vk::Filter::LINEAR)
            .min_filter(vk::Filter::LINEAR)
            .mipmap_mode(vk::SamplerMipmapMode::NEAREST)
            .address_mode_u(vk::SamplerAddressMode::CLAMP_TO_EDGE)
            .address_mode_v(vk::SamplerAddressMode::CLAMP_TO_EDGE)
            .address_mode_w(vk::SamplerAddressMode::CLAMP_TO_EDGE)
            .max_lod(0.0);
        // SAFETY: valid create info.
        let raw =
            unsafe { device.raw.create_sampler(&sampler_info, None) }.call("vkCreateSampler")?;
        census::created(Kind::Sampler);
        device.set_name(raw, "linear clamp sampler");
        Ok(Sampler {
            raw,
            device: device.clone(),
        })
    }
}

impl Drop for Sampler {
    fn drop(&mut self) {
        // SAFETY: the owner guarantees no pending work uses the sampler.
        unsafe { self.device.raw.destroy_sampler(self.raw, None) };
        census::destroyed(Kind::Sampler);
    }
}
