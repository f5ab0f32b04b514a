//! The window's surface and swapchain: format and present-mode choice, acquisition and
//! presentation. An out-of-date or suboptimal swapchain is a value ([`Acquired::NeedsRecreate`],
//! [`Presented::NeedsRecreate`]), never an error; a zero-sized window gives no swapchain.

use std::ffi::CStr;
use std::sync::Arc;

use ash::vk;
use raw_window_handle::{RawDisplayHandle, RawWindowHandle};

use super::Device;
use super::census::{self, Kind};
use super::device::DeviceDesc;
use super::error::VkResultExt;
use crate::error::{Error, Result};

/// The instance extensions a window on `display` needs (surface and platform surface).
///
/// # Errors
/// [`Error::MissingFeature`] for a windowing system `ash-window` does not know.
pub fn surface_extensions(display: RawDisplayHandle) -> Result<Vec<&'static CStr>> {
    let names = ash_window::enumerate_required_extensions(display).map_err(|result| {
        Error::MissingFeature {
            device: "Vulkan instance".into(),
            feature: format!("a surface extension for this windowing system ({result})"),
        }
    })?;
    Ok(names
        .iter()
        // SAFETY: ash-window returns pointers to its static, NUL-terminated extension names.
        .map(|&p| unsafe { CStr::from_ptr(p) })
        .collect())
}

/// A window's `VkSurfaceKHR`.
pub struct Surface {
    /// The handle.
    pub raw: vk::SurfaceKHR,
    loader: ash::khr::surface::Instance,
    /// Keeps the instance (owned by the device root) alive until the surface is destroyed.
    _device: Arc<Device>,
}

impl Surface {
    /// Opens a device as `desc` asks, with the surface extensions added and a queue family that
    /// can present to the window, and the window's surface.
    ///
    /// # Safety
    /// `display` and `window` must be valid handles of a live window that outlives the
    /// returned [`Surface`] (and every swapchain made from it).
    ///
    /// # Errors
    /// As [`Device::new`], and [`Error::NoDevice`] when no device can present to the window.
    pub unsafe fn open_device(
        desc: &DeviceDesc,
        display: RawDisplayHandle,
        window: RawWindowHandle,
    ) -> Result<(Arc<Device>, Surface)> {
        let mut desc = desc.clone();
        for ext in surface_extensions(display)? {
            if !desc.instance_extensions.contains(&ext) {
                desc.instance_extensions.push(ext);
            }
        }
        desc.swapchain = true;
        let make = |entry: &ash::Entry, instance: &ash::Instance| {
            // SAFETY: the caller guarantees the handles are valid and outlive the surface; the
            // instance was created with the extensions this display needs.
            unsafe { ash_window::create_surface(entry, instance, display, window, None) }
                .call("vkCreateSurfaceKHR")
        };
        let (device, probe) = Device::open(&desc, Some(&make))?;
        let probe = probe.ok_or_else(|| Error::NoDevice("no surface was created".into()))?;
        census::created(Kind::Surface);
        Ok((
            device.clone(),
            Surface {
                raw: probe.raw,
                loader: probe.loader,
                _device: device,
            },
        ))
    }
}

impl Drop for Surface {
    fn drop(&mut self) {
        // SAFETY: every swapchain made from the surface holds a borrow-free handle only and is
        // dropped first by its owner (the presenter's field order); the instance is alive (the
        // device root, which owns it, is held here).
        unsafe { self.loader.destroy_surface(self.raw, None) };
        census::destroyed(Kind::Surface);
    }
}

/// What acquiring an image gave.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Acquired {
    /// Render into image `index`; `suboptimal` asks for a recreation after this frame.
    Image {
        /// The swapchain image.
        index: u32,
        /// The swapchain still works but no longer matches the surface.
        suboptimal: bool,
    },
    /// The swapchain is out of date: recreate it before drawing (nothing was signalled).
    NeedsRecreate,
}

/// What presenting gave.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Presented {
    /// Shown.
    Ok,
    /// Out of date or suboptimal: recreate before the next frame.
    NeedsRecreate,
}

/// A swapchain, its image views and one "rendering finished" semaphore per image (so a
/// semaphore is never re-signalled while a presentation still waits on it).
pub struct Swapchain {
    /// The handle.
    pub raw: vk::SwapchainKHR,
    /// Image format (UNORM when the surface offers one: the window shows the PNG's bytes).
    pub format: vk::Format,
    /// Image size.
    pub extent: vk::Extent2D,
    /// The images (owned by the swapchain).
    pub images: Vec<vk::Image>,
    /// One view per image.
    pub views: Vec<vk::ImageView>,
    /// The images can be copied from (for window screenshots).
    pub can_read_back: bool,
    render_finished: Vec<vk::Semaphore>,
    loader: ash::khr::swapchain::Device,
    device: Arc<Device>,
}

/// Surface formats in order of preference: UNORM first, so no sRGB encoding happens on the way
/// to the screen (SPEC §4: no sRGB transfer anywhere).
const PREFERRED_FORMATS: [vk::Format; 2] = [vk::Format::B8G8R8A8_UNORM, vk::Format::R8G8B8A8_UNORM];

impl Swapchain {
    /// Creates a swapchain for `surface` of about `size` (the window's inner size), replacing
    /// `old` (which the caller drops after this returns, once the GPU is idle). `None` when the
    /// surface has a zero extent (a minimized window): draw nothing until it grows.
    ///
    /// # Errors
    /// [`Error::MissingFeature`] when the surface cannot be a blit destination,
    /// [`Error::Vulkan`].
    pub fn new(
        device: &Arc<Device>,
        surface: &Surface,
        size: (u32, u32),
        old: Option<&Swapchain>,
    ) -> Result<Option<Swapchain>> {
        let (pd, s) = (device.physical, surface.raw);
        let loader = &surface.loader;
        // SAFETY: the surface and physical device belong to the device root's instance.
        let (caps, formats, modes) = unsafe {
            (
                loader
                    .get_physical_device_surface_capabilities(pd, s)
                    .call("vkGetPhysicalDeviceSurfaceCapabilitiesKHR")?,
                loader
                    .get_physical_device_surface_formats(pd, s)
                    .call("vkGetPhysicalDeviceSurfaceFormatsKHR")?,
                loader
                    .get_physical_device_surface_present_modes(pd, s)
                    .call("vkGetPhysicalDeviceSurfacePresentModesKHR")?,
            )
        };
        let extent = if caps.current_extent.width != u32::MAX {
            caps.current_extent
        } else {
            vk::Extent2D {
                width: size
                    .0
                    .clamp(caps.min_image_extent.width, caps.max_image_extent.width),
                height: size
                    .1
                    .clamp(caps.min_image_extent.height, caps.max_image_extent.height),
            }
        };
        if extent.width == 0 || extent.height == 0 {
            return Ok(None);
        }
        let chosen = PREFERRED_FORMATS
            .iter()
            .find_map(|f| formats.iter().find(|s| s.format == *f))
            .or(formats.first())
            .copied()
            .ok_or_else(|| Error::MissingFeature {
                device: device.info.name.clone(),
                feature: "any surface format".into(),
            })?;
        if !caps
            .supported_usage_flags
            .contains(vk::ImageUsageFlags::TRANSFER_DST | vk::ImageUsageFlags::COLOR_ATTACHMENT)
        {
            return Err(Error::MissingFeature {
                device: device.info.name.clone(),
                feature: "swapchain images usable as blit destination and colour attachment".into(),
            });
        }
        let can_read_back = caps
            .supported_usage_flags
            .contains(vk::ImageUsageFlags::TRANSFER_SRC);
        let mut usage = vk::ImageUsageFlags::TRANSFER_DST | vk::ImageUsageFlags::COLOR_ATTACHMENT;
        if can_read_back {
            usage |= vk::ImageUsageFlags::TRANSFER_SRC;
        }
        // FIFO is always there and caps the frame rate; we only draw when something changed.
        let present_mode = if modes.contains(&vk::PresentModeKHR::FIFO) {
            vk::PresentModeKHR::FIFO
        } else {
            modes.first().copied().unwrap_or(vk::PresentModeKHR::FIFO)
        };
        let mut image_count = caps.min_image_count + 1;
        if caps.max_image_count > 0 {
            image_count = image_count.min(caps.max_image_count);
        }
        let composite = [
            vk::CompositeAlphaFlagsKHR::OPAQUE,
            vk::CompositeAlphaFlagsKHR::INHERIT,
            vk::CompositeAlphaFlagsKHR::PRE_MULTIPLIED,
            vk::CompositeAlphaFlagsKHR::POST_MULTIPLIED,
        ]
        .into_iter()
        .find(|c| caps.supported_composite_alpha.contains(*c))
        .unwrap_or(vk::CompositeAlphaFlagsKHR::OPAQUE);
        let swapchain_info = vk::SwapchainCreateInfoKHR::default()
            .surface(s)
            .min_image_count(image_count)
            .image_format(chosen.format)
            .image_color_space(chosen.color_space)
            .image_extent(extent)
            .image_array_layers(1)
            .image_usage(usage)
            .image_sharing_mode(vk::SharingMode::EXCLUSIVE)
            .pre_transform(caps.current_transform)
            .composite_alpha(composite)
            .present_mode(present_mode)
            .clipped(true)
            .old_swapchain(old.map_or(vk::SwapchainKHR::null(), |o| o.raw));
        let sc_loader = ash::khr::swapchain::Device::new(&device.instance, &device.raw);
        // SAFETY: valid create info; `old` (if any) is not used after this by its owner except
        // to be destroyed.
        let raw = unsafe { sc_loader.create_swapchain(&swapchain_info, None) }
            .call("vkCreateSwapchainKHR")?;
        census::created(Kind::Swapchain);
        let mut this = Swapchain {
            raw,
            format: chosen.format,
            extent,
            images: Vec::new(),
            views: Vec::new(),
            can_read_back,
            render_finished: Vec::new(),
            loader: sc_loader,
            device: device.clone(),
        };
        device.set_name(raw, "swapchain");
        // SAFETY: live swapchain.
        this.images =
            unsafe { this.loader.get_swapchain_images(raw) }.call("vkGetSwapchainImagesKHR")?;
        for (i, &image) in this.images.clone().iter().enumerate() {
            let view_info = vk::ImageViewCreateInfo::default()
                .image(image)
                .view_type(vk::ImageViewType::TYPE_2D)
                .format(chosen.format)
                .subresource_range(super::color_range());
            // SAFETY: the image belongs to the live swapchain.
            let view = unsafe { device.raw.create_image_view(&view_info, None) }
                .call("vkCreateImageView")?;
            census::created(Kind::ImageView);
            this.views.push(view);
            device.set_name(view, &format!("swapchain view {i}"));
            // SAFETY: plain semaphore creation.
            let sem = unsafe {
                device
                    .raw
                    .create_semaphore(&vk::SemaphoreCreateInfo::default(), None)
            }
            .call("vkCreateSemaphore")?;
            census::created(Kind::Semaphore);
            this.render_finished.push(sem);
            device.set_name(sem, &format!("rendering finished {i}"));
        }
        Ok(Some(this))
    }

    /// Acquires the next image; `signal` is signalled when it may be written.
    ///
    /// # Errors
    /// [`Error::Vulkan`] except for out-of-date, which is [`Acquired::NeedsRecreate`].
    pub fn acquire(&self, signal: vk::Semaphore) -> Result<Acquired> {
        // SAFETY: live swapchain; `signal` is unsignalled with no pending wait (the frame that
        // last used it has finished: its fence was waited on).
        let got = unsafe {
            self.loader
                .acquire_next_image(self.raw, u64::MAX, signal, vk::Fence::null())
        };
        match got {
            Ok((index, suboptimal)) => Ok(Acquired::Image { index, suboptimal }),
            Err(vk::Result::ERROR_OUT_OF_DATE_KHR) => Ok(Acquired::NeedsRecreate),
            Err(result) => Err(Error::Vulkan {
                call: "vkAcquireNextImageKHR",
                result: result.into(),
            }),
        }
    }

    /// The semaphore the frame drawing image `index` signals and its presentation waits on.
    pub fn render_finished(&self, index: u32) -> vk::Semaphore {
        self.render_finished[index as usize]
    }

    /// Presents image `index` once its "rendering finished" semaphore is signalled.
    ///
    /// # Errors
    /// [`Error::Vulkan`] except for out-of-date and suboptimal, which are
    /// [`Presented::NeedsRecreate`].
    pub fn present(&self, index: u32) -> Result<Presented> {
        let waits = [self.render_finished(index)];
        let swapchains = [self.raw];
        let indices = [index];
        let present_info = vk::PresentInfoKHR::default()
            .wait_semaphores(&waits)
            .swapchains(&swapchains)
            .image_indices(&indices);
        let _queue = self.device.lock_queue();
        // SAFETY: the image was acquired and a submission that signals `waits` was queued;
        // the queue lock serializes queue access.
        match unsafe { self.loader.queue_present(self.device.queue, &present_info) } {
            Ok(false) => Ok(Presented::Ok),
            Ok(true) | Err(vk::Result::ERROR_OUT_OF_DATE_KHR) => Ok(Presented::NeedsRecreate),
            Err(result) => Err(Error::Vulkan {
                call: "vkQueuePresentKHR",
                result: result.into(),
            }),
        }
    }
}

impl Drop for Swapchain {
    fn drop(&mut self) {
        // SAFETY: the owner waits for the device to be idle before replacing or dropping a
        // swapchain (see `viewer::present`), so no frame uses the views or semaphores.
        unsafe {
            for &sem in &self.render_finished {
                self.device.raw.destroy_semaphore(sem, None);
                census::destroyed(Kind::Semaphore);
            }
            for &view in &self.views {
                self.device.raw.destroy_image_view(view, None);
                census::destroyed(Kind::ImageView);
            }
            self.loader.destroy_swapchain(self.raw, None);
        }
        census::destroyed(Kind::Swapchain);
    }
}
