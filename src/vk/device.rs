//! The device root: instance, validation messenger, physical device choice, logical device,
//! the compute queue and the memory allocator. Everything else holds an `Arc<Device>`.
//! [`Device::finish`] destroys the device and only then reads the validation log, so what the
//! layer reports inside `vkDestroyDevice` (objects left alive) is in it.

use std::ffi::{CStr, CString, c_void};
use std::mem::ManuallyDrop;
use std::sync::{Arc, Mutex, MutexGuard};

use ash::vk;
use gpu_allocator::vulkan::{Allocator, AllocatorCreateDesc};

use super::census::{self, Kind};
use super::error::VkResultExt;
use super::physical::{
    MakeSurface, SurfaceProbe, choose_physical, device_name, require_window_support, version_string,
};
use crate::error::{Error, Result};

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

/// How to open a device.
#[derive(Clone, Debug, Default)]
pub struct DeviceDesc {
    /// Enable `VK_LAYER_KHRONOS_validation` (with synchronization validation) and collect its
    /// messages in the [`ValidationLog`].
    pub validation: bool,
    /// Pick the first device whose name contains this (case-insensitive); `None` reads
    /// `VKVOL_DEVICE`, and without it the best device wins (discrete first).
    pub name: Option<String>,
    /// Extra instance extensions, e.g. the surface extensions a window needs
    /// ([`crate::vk::surface_extensions`]).
    pub instance_extensions: Vec<&'static CStr>,
    /// Enable `VK_KHR_swapchain` and `VK_KHR_dynamic_rendering` (for presenting to a window);
    /// the queue must then also do graphics.
    pub swapchain: bool,
    /// Record barriers with the classic `vkCmdPipelineBarrier` even where the device has
    /// synchronization2 (the path of devices without it; tests force it on lavapipe).
    pub classic_barriers: bool,
}

/// Facts about the chosen device that the renderer and `vkvol info` need.
#[derive(Clone, Debug)]
pub struct DeviceInfo {
    /// Device name.
    pub name: String,
    /// Discrete, integrated, CPU, ...
    pub kind: String,
    /// Whether the device is a CPU (lavapipe, SwiftShader): it filters textures in code.
    pub is_cpu: bool,
    /// Vulkan version the device supports.
    pub api_version: String,
    /// Driver name and info.
    pub driver: String,
    /// `maxImageDimension3D`.
    pub max_image_dimension_3d: u32,
    /// `maxImageDimension2D`.
    pub max_image_dimension_2d: u32,
    /// `maxImageArrayLayers`.
    pub max_image_array_layers: u32,
    /// Nanoseconds per timestamp tick.
    pub timestamp_period: f64,
    /// Valid bits of compute-queue timestamps (0: no timestamps).
    pub timestamp_valid_bits: u32,
    /// Size of the largest device-local heap, bytes.
    pub device_local_bytes: u64,
    /// `maxComputeWorkGroupCount`.
    pub max_work_group_count: [u32; 3],
    /// Whether compute shaders have subgroup votes (`subgroupAll`); the DVR passes use one
    /// where there is (`glsl/march.glsl`), and a module without it elsewhere.
    pub subgroup_vote: bool,
}

/// Messages the validation layer reported, shared with the debug callback.
#[derive(Debug, Default)]
pub struct ValidationLog {
    messages: Mutex<Vec<String>>,
}

impl ValidationLog {
    /// Takes all messages reported so far.
    pub fn take(&self) -> Vec<String> {
        std::mem::take(&mut *self.lock())
    }

    /// Number of messages reported so far.
    pub fn len(&self) -> usize {
        self.lock().len()
    }

    /// True when nothing was reported.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn lock(&self) -> MutexGuard<'_, Vec<String>> {
        // A panic while holding this lock cannot leave the Vec inconsistent: keep using it.
        self.messages.lock().unwrap_or_else(|e| e.into_inner())
    }
}

unsafe extern "system" fn debug_callback(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    // SAFETY: the layer passes valid callback data for the duration of the call, and `user` is
    // the `ValidationLog` that the `Device` keeps alive (in an Arc) until the messenger is gone.
    let (data, log) = unsafe { (&*data, &*(user as *const ValidationLog)) };
    let id = if data.p_message_id_name.is_null() {
        String::new()
    } else {
        // SAFETY: a non-null id name is a NUL-terminated string owned by the layer.
        unsafe { CStr::from_ptr(data.p_message_id_name) }
            .to_string_lossy()
            .into_owned()
    };
    let message = if data.p_message.is_null() {
        String::new()
    } else {
        // SAFETY: as above.
        unsafe { CStr::from_ptr(data.p_message) }
            .to_string_lossy()
            .into_owned()
    };
    log.lock().push(format!("[{severity:?}] {id}: {message}"));
    vk::FALSE
}

/// The shared device root. Field order is not drop order here: `Drop` tears down by hand, in
/// the only valid order.
pub struct Device {
    /// The logical device.
    pub raw: ash::Device,
    /// The one queue (compute, also used for transfers and presentation).
    pub queue: vk::Queue,
    /// Its family.
    pub queue_family: u32,
    /// The physical device.
    pub physical: vk::PhysicalDevice,
    /// What we know about it.
    pub info: DeviceInfo,
    /// The instance.
    pub instance: ash::Instance,
    /// The loader.
    pub entry: ash::Entry,
    allocator: ManuallyDrop<Mutex<Allocator>>,
    debug_utils: Option<ash::ext::debug_utils::Device>,
    /// `VK_KHR_dynamic_rendering`, loaded when the device was opened for a swapchain.
    pub(crate) dynamic_rendering: Option<ash::khr::dynamic_rendering::Device>,
    /// `VK_KHR_synchronization2`, loaded where the device has it: [`super::Cmd`]'s barriers use
    /// `vkCmdPipelineBarrier2` then, else the classic call.
    pub(crate) synchronization2: Option<ash::khr::synchronization2::Device>,
    messenger: Option<Messenger>,
    log: Arc<ValidationLog>,
    queue_lock: Mutex<()>,
}

fn load_entry() -> Result<ash::Entry> {
    // SAFETY: loading the system Vulkan loader runs its initialisers; it is the documented way
    // to use a loader that is not linked at build time.
    unsafe { ash::Entry::load() }.map_err(|e| Error::Loader(e.to_string()))
}

fn create_instance(
    entry: &ash::Entry,
    validation: bool,
    extra_extensions: &[&'static CStr],
) -> Result<ash::Instance> {
    let app_name = c"vkvol";
    let app_info = vk::ApplicationInfo::default()
        .application_name(app_name)
        .application_version(1)
        .engine_name(app_name)
        .api_version(vk::API_VERSION_1_2);
    let mut layers = Vec::new();
    let mut extensions: Vec<_> = extra_extensions.iter().map(|e| e.as_ptr()).collect();
    if validation {
        // SAFETY: plain enumeration call on a loaded entry.
        let available = unsafe { entry.enumerate_instance_layer_properties() }
            .call("vkEnumerateInstanceLayerProperties")?;
        let found = available
            .iter()
            .any(|l| l.layer_name_as_c_str().is_ok_and(|n| n == VALIDATION_LAYER));
        if !found {
            return Err(Error::MissingFeature {
                device: "Vulkan instance".into(),
                feature: "VK_LAYER_KHRONOS_validation (install vulkan-validationlayers)".into(),
            });
        }
        layers.push(VALIDATION_LAYER.as_ptr());
        extensions.push(ash::ext::debug_utils::NAME.as_ptr());
    }
    let enables = [vk::ValidationFeatureEnableEXT::SYNCHRONIZATION_VALIDATION];
    let mut features = vk::ValidationFeaturesEXT::default().enabled_validation_features(&enables);
    let mut instance_info = vk::InstanceCreateInfo::default()
        .application_info(&app_info)
        .enabled_layer_names(&layers)
        .enabled_extension_names(&extensions);
    if validation {
        instance_info = instance_info.push_next(&mut features);
    }
    // SAFETY: the create info and everything it points to live until the call returns.
    unsafe { entry.create_instance(&instance_info, None) }.call("vkCreateInstance")
}

/// Names and kinds of every Vulkan device, for `vkvol info` (no device is opened).
///
/// # Errors
/// [`Error::Loader`] when there is no Vulkan loader, [`Error::Vulkan`] on a failing call.
pub fn list_devices() -> Result<Vec<(String, String, String)>> {
    let entry = load_entry()?;
    let instance = create_instance(&entry, false, &[])?;
    // SAFETY: valid instance; it is destroyed below and nothing derived from it outlives it.
    let out = unsafe { instance.enumerate_physical_devices() }
        .call("vkEnumeratePhysicalDevices")
        .map(|devices| {
            devices
                .iter()
                .map(|&pd| {
                    // SAFETY: `pd` came from this instance.
                    let props = unsafe { instance.get_physical_device_properties(pd) };
                    (
                        device_name(&props),
                        format!("{:?}", props.device_type),
                        version_string(props.api_version),
                    )
                })
                .collect()
        });
    // SAFETY: no objects were created from the instance.
    unsafe { instance.destroy_instance(None) };
    out
}

impl Device {
    /// Opens the Vulkan device `desc` asks for.
    ///
    /// # Errors
    /// [`Error::Loader`] without a loader, [`Error::NoDevice`] when no device has a compute
    /// queue and Vulkan 1.2 or the named one does not exist, [`Error::MissingFeature`] without
    /// the validation layer when asked for, [`Error::Vulkan`] on failing calls.
    pub fn new(desc: &DeviceDesc) -> Result<Arc<Device>> {
        Device::open(desc, None).map(|(device, _)| device)
    }

    /// Opens the device, and with `make_surface` also a surface that the chosen queue family
    /// can present to (the caller wraps it at once).
    pub(crate) fn open(
        desc: &DeviceDesc,
        make_surface: Option<MakeSurface<'_>>,
    ) -> Result<(Arc<Device>, Option<SurfaceProbe>)> {
        let entry = load_entry()?;
        let instance = create_instance(&entry, desc.validation, &desc.instance_extensions)?;
        // From here on a failure destroys the instance (messenger, surface): the guard does that.
        let mut guard = PartialInstance {
            instance: instance.clone(),
            messenger: None,
            surface: None,
        };
        let log = Arc::new(ValidationLog::default());
        if desc.validation {
            let loader = ash::ext::debug_utils::Instance::new(&entry, &instance);
            let messenger_info = vk::DebugUtilsMessengerCreateInfoEXT::default()
                .message_severity(
                    vk::DebugUtilsMessageSeverityFlagsEXT::WARNING
                        | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
                )
                .message_type(
                    vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                        | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                        | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
                )
                .pfn_user_callback(Some(debug_callback))
                .user_data(Arc::as_ptr(&log) as *mut c_void);
            // SAFETY: the callback's user data is the log, which outlives the messenger (the
            // Device holds both and destroys the messenger first).
            let m = unsafe { loader.create_debug_utils_messenger(&messenger_info, None) }
                .call("vkCreateDebugUtilsMessengerEXT")?;
            guard.messenger = Some((loader, m));
        }
        if let Some(make) = make_surface {
            let raw = make(&entry, &instance)?;
            guard.surface = Some(SurfaceProbe {
                loader: ash::khr::surface::Instance::new(&entry, &instance),
                raw,
            });
        }
        let needs = if desc.swapchain {
            // The blit and the overlay's draw need a graphics queue.
            vk::QueueFlags::COMPUTE | vk::QueueFlags::GRAPHICS
        } else {
            vk::QueueFlags::COMPUTE
        };
        let chosen = choose_physical(&instance, desc.name.clone(), needs, guard.surface.as_ref())?;
        let (physical, queue_family, info) = chosen;
        let priorities = [1.0f32];
        let queue_info = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(queue_family)
            .queue_priorities(&priorities)];
        let mut extensions = Vec::new();
        let mut dynamic_rendering =
            vk::PhysicalDeviceDynamicRenderingFeaturesKHR::default().dynamic_rendering(true);
        let mut synchronization2 =
            vk::PhysicalDeviceSynchronization2FeaturesKHR::default().synchronization2(true);
        let has_sync2 =
            !desc.classic_barriers && super::physical::has_synchronization2(&instance, physical)?;
        if desc.swapchain {
            require_window_support(&instance, physical, &info.name)?;
            extensions.push(ash::khr::swapchain::NAME.as_ptr());
            extensions.push(ash::khr::dynamic_rendering::NAME.as_ptr());
        }
        if has_sync2 {
            extensions.push(ash::khr::synchronization2::NAME.as_ptr());
        }
        let mut device_info = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queue_info)
            .enabled_extension_names(&extensions);
        if desc.swapchain {
            device_info = device_info.push_next(&mut dynamic_rendering);
        }
        if has_sync2 {
            device_info = device_info.push_next(&mut synchronization2);
        }
        // SAFETY: `physical` belongs to `instance`; the create info lives until the call ends.
        let raw = unsafe { instance.create_device(physical, &device_info, None) }
            .call("vkCreateDevice")?;
        // SAFETY: family and index 0 were requested in the create info.
        let queue = unsafe { raw.get_device_queue(queue_family, 0) };
        let allocator = Allocator::new(&AllocatorCreateDesc {
            instance: instance.clone(),
            device: raw.clone(),
            physical_device: physical,
            debug_settings: Default::default(),
            buffer_device_address: false,
            allocation_sizes: Default::default(),
        });
        let allocator = match allocator {
            Ok(a) => a,
            Err(e) => {
                // SAFETY: nothing was created from the device yet.
                unsafe { raw.destroy_device(None) };
                return Err(Error::Allocation {
                    what: "allocator".into(),
                    reason: e.to_string(),
                });
            }
        };
        let debug_utils = desc
            .validation
            .then(|| ash::ext::debug_utils::Device::new(&instance, &raw));
        let dynamic_rendering = desc
            .swapchain
            .then(|| ash::khr::dynamic_rendering::Device::new(&instance, &raw));
        let synchronization2 =
            has_sync2.then(|| ash::khr::synchronization2::Device::new(&instance, &raw));
        let (messenger, surface) = guard.disarm();
        let device = Arc::new(Device {
            raw,
            queue,
            queue_family,
            physical,
            info,
            instance,
            entry,
            allocator: ManuallyDrop::new(Mutex::new(allocator)),
            debug_utils,
            dynamic_rendering,
            synchronization2,
            messenger,
            log,
            queue_lock: Mutex::new(()),
        });
        census::created(Kind::Device);
        Ok((device, surface))
    }

    /// The validation messages (always empty without validation).
    pub fn validation_log(&self) -> &ValidationLog {
        &self.log
    }

    /// Whether barriers go through synchronization2 (`vkCmdPipelineBarrier2`); else the
    /// classic call.
    pub fn uses_synchronization2(&self) -> bool {
        self.synchronization2.is_some()
    }

    /// The same log, shared: it outlives the root, so what the layer reports while the root
    /// drops (objects never destroyed, `VUID-vkDestroyDevice-device-00378`) can still be read.
    pub fn shared_validation_log(&self) -> Arc<ValidationLog> {
        self.log.clone()
    }

    /// Destroys the device root and returns every validation message not yet taken, including
    /// those the layer reports while the device is destroyed (objects never destroyed,
    /// `VUID-vkDestroyDevice-device-00378`). Call it after every wrapper holding the device is
    /// gone: when another `Arc` still holds it, nothing is destroyed and, with validation on,
    /// one more message says so (empty without validation).
    pub fn finish(self: Arc<Self>) -> Vec<String> {
        let log = self.log.clone();
        let validation = self.debug_utils.is_some();
        let held = match Arc::try_unwrap(self) {
            Ok(device) => {
                drop(device);
                None
            }
            Err(shared) => Some(Arc::strong_count(&shared) - 1),
        };
        let mut messages = log.take();
        if let Some(others) = held.filter(|_| validation) {
            messages.push(format!(
                "vkvol: the device is still held by {others} other owner(s), so it was not \
                 destroyed and objects left at vkDestroyDevice went unchecked"
            ));
        }
        messages
    }

    /// Locks the allocator.
    pub(crate) fn allocator(&self) -> MutexGuard<'_, Allocator> {
        // The allocator's state is consistent between calls: a poisoned lock is still usable.
        self.allocator.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Locks the queue (Vulkan requires external synchronization of queue use). Code that
    /// hands the raw queue to a library (the overlay's uploads) holds this while it runs.
    pub(crate) fn lock_queue(&self) -> MutexGuard<'_, ()> {
        self.queue_lock.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Gives `handle` a debug name, so validation messages speak in our words.
    pub(crate) fn set_name<H: vk::Handle>(&self, handle: H, name: &str) {
        let Some(utils) = &self.debug_utils else {
            return;
        };
        let Ok(name) = CString::new(name) else {
            return;
        };
        let name_info = vk::DebugUtilsObjectNameInfoEXT::default()
            .object_handle(handle)
            .object_name(&name);
        // SAFETY: the handle belongs to this device. Naming is best effort: a failure only loses
        // the name in messages, so its result is ignored.
        let _ = unsafe { utils.set_debug_utils_object_name(&name_info) };
    }

    /// The format features of `format` with optimal tiling.
    pub fn format_features(&self, format: vk::Format) -> vk::FormatFeatureFlags {
        // SAFETY: valid physical device of this instance.
        unsafe {
            self.instance
                .get_physical_device_format_properties(self.physical, format)
        }
        .optimal_tiling_features
    }

    /// Fails with [`Error::MissingFeature`] unless `format` has all of `needed`.
    ///
    /// # Errors
    /// As above, naming the format, the features and what they are for.
    pub fn require_format(
        &self,
        format: vk::Format,
        needed: vk::FormatFeatureFlags,
        purpose: &str,
    ) -> Result<()> {
        let have = self.format_features(format);
        if have.contains(needed) {
            Ok(())
        } else {
            Err(Error::MissingFeature {
                device: self.info.name.clone(),
                feature: format!("{format:?} with {:?} ({purpose})", needed & !have),
            })
        }
    }

    /// Waits until the device is idle.
    ///
    /// # Errors
    /// [`Error::Vulkan`] on device loss.
    pub fn wait_idle(&self) -> Result<()> {
        let _queue = self.lock_queue();
        // SAFETY: the queue lock is held, so no submission races the wait.
        unsafe { self.raw.device_wait_idle() }.call("vkDeviceWaitIdle")
    }
}

type Messenger = (ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT);

/// Destroys the surface, messenger and instance if device creation fails; disarmed on success.
struct PartialInstance {
    instance: ash::Instance,
    messenger: Option<Messenger>,
    surface: Option<SurfaceProbe>,
}

impl PartialInstance {
    fn disarm(self) -> (Option<Messenger>, Option<SurfaceProbe>) {
        let mut this = ManuallyDrop::new(self);
        (this.messenger.take(), this.surface.take())
    }
}

impl Drop for PartialInstance {
    fn drop(&mut self) {
        // SAFETY: device creation failed: the surface, messenger and instance have no other
        // users.
        unsafe {
            if let Some(s) = self.surface.take() {
                s.loader.destroy_surface(s.raw, None);
            }
            if let Some((loader, m)) = self.messenger.take() {
                loader.destroy_debug_utils_messenger(m, None);
            }
            self.instance.destroy_instance(None);
        }
    }
}

impl Drop for Device {
    fn drop(&mut self) {
        // SAFETY: every other wrapper holds an Arc to this root, so when it drops nothing else
        // uses the device: wait for the GPU, then destroy in reverse creation order.
        unsafe {
            let _ = self.raw.device_wait_idle();
            ManuallyDrop::drop(&mut self.allocator);
            self.raw.destroy_device(None);
            if let Some((loader, m)) = self.messenger.take() {
                loader.destroy_debug_utils_messenger(m, None);
            }
            self.instance.destroy_instance(None);
        }
        census::destroyed(Kind::Device);
    }
}
