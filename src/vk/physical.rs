//! Physical device choice: the best (or the named) Vulkan 1.2 device with the queue we need,
//! and the facts about it that the renderer and `vkvol info` use.

use ash::vk;

use super::device::DeviceInfo;
use super::error::VkResultExt;
use crate::error::{Error, Result};

pub(super) fn device_name(props: &vk::PhysicalDeviceProperties) -> String {
    props
        .device_name_as_c_str()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|_| "unnamed device".into())
}

fn kind_rank(kind: vk::PhysicalDeviceType) -> u32 {
    match kind {
        vk::PhysicalDeviceType::DISCRETE_GPU => 0,
        vk::PhysicalDeviceType::INTEGRATED_GPU => 1,
        vk::PhysicalDeviceType::VIRTUAL_GPU => 2,
        vk::PhysicalDeviceType::CPU => 3,
        _ => 4,
    }
}

/// The first queue family with `needs` that can also present to `surface` (when given).
fn queue_family(
    instance: &ash::Instance,
    physical: vk::PhysicalDevice,
    needs: vk::QueueFlags,
    surface: Option<&SurfaceProbe>,
) -> Option<u32> {
    // SAFETY: `physical` came from this instance.
    let families = unsafe { instance.get_physical_device_queue_family_properties(physical) };
    (0..families.len() as u32).find(|&i| {
        families[i as usize].queue_flags.contains(needs)
            && surface.is_none_or(|s| {
                // SAFETY: the surface and `physical` belong to this instance; a failing query
                // counts as "cannot present".
                unsafe {
                    s.loader
                        .get_physical_device_surface_support(physical, i, s.raw)
                        .unwrap_or(false)
                }
            })
    })
}

/// A surface that the chosen queue family must be able to present to.
pub(crate) struct SurfaceProbe {
    pub loader: ash::khr::surface::Instance,
    pub raw: vk::SurfaceKHR,
}

/// Creates the window's surface once the instance exists (see `Device::open`).
pub(crate) type MakeSurface<'a> = &'a dyn Fn(&ash::Entry, &ash::Instance) -> Result<vk::SurfaceKHR>;

pub(super) fn version_string(v: u32) -> String {
    format!(
        "{}.{}.{}",
        vk::api_version_major(v),
        vk::api_version_minor(v),
        vk::api_version_patch(v)
    )
}

pub(super) fn choose_physical(
    instance: &ash::Instance,
    name: Option<String>,
    needs: vk::QueueFlags,
    surface: Option<&SurfaceProbe>,
) -> Result<(vk::PhysicalDevice, u32, DeviceInfo)> {
    let wanted = name
        .or_else(|| std::env::var("VKVOL_DEVICE").ok())
        .filter(|n| !n.is_empty())
        .map(|n| n.to_lowercase());
    // SAFETY: valid instance.
    let devices =
        unsafe { instance.enumerate_physical_devices() }.call("vkEnumeratePhysicalDevices")?;
    let mut candidates = Vec::new();
    let mut names = Vec::new();
    for pd in devices {
        // SAFETY: `pd` came from this instance.
        let props = unsafe { instance.get_physical_device_properties(pd) };
        let name = device_name(&props);
        names.push(name.clone());
        if props.api_version < vk::API_VERSION_1_2 {
            continue;
        }
        let Some(family) = queue_family(instance, pd, needs, surface) else {
            continue;
        };
        if wanted
            .as_ref()
            .is_some_and(|w| !name.to_lowercase().contains(w))
        {
            continue;
        }
        candidates.push((kind_rank(props.device_type), pd, family, props));
    }
    candidates.sort_by_key(|c| c.0);
    let Some((_, pd, family, props)) = candidates.into_iter().next() else {
        let queue = if surface.is_some() {
            "a compute and graphics queue that can present to the window"
        } else if needs.contains(vk::QueueFlags::GRAPHICS) {
            "a compute and graphics queue"
        } else {
            "a compute queue"
        };
        return Err(Error::NoDevice(match wanted {
            Some(w) => format!(
                "no Vulkan 1.2 device with {queue} matches `{w}`; devices: {}",
                names.join(", ")
            ),
            None => format!(
                "none has Vulkan 1.2 and {queue} (devices: {})",
                if names.is_empty() {
                    "none".into()
                } else {
                    names.join(", ")
                }
            ),
        }));
    };
    let mut driver = vk::PhysicalDeviceDriverProperties::default();
    let mut subgroup = vk::PhysicalDeviceSubgroupProperties::default();
    let mut props2 = vk::PhysicalDeviceProperties2::default()
        .push_next(&mut driver)
        .push_next(&mut subgroup);
    // SAFETY: valid physical device; Vulkan 1.2 has driver and subgroup properties in core.
    unsafe { instance.get_physical_device_properties2(pd, &mut props2) };
    let subgroup_vote = subgroup
        .supported_operations
        .contains(vk::SubgroupFeatureFlags::VOTE)
        && subgroup
            .supported_stages
            .contains(vk::ShaderStageFlags::COMPUTE);
    let driver_name = driver
        .driver_name_as_c_str()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let driver_info = driver
        .driver_info_as_c_str()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    // SAFETY: valid physical device.
    let families = unsafe { instance.get_physical_device_queue_family_properties(pd) };
    // SAFETY: valid physical device.
    let memory = unsafe { instance.get_physical_device_memory_properties(pd) };
    let device_local_bytes = memory.memory_heaps[..memory.memory_heap_count as usize]
        .iter()
        .filter(|h| h.flags.contains(vk::MemoryHeapFlags::DEVICE_LOCAL))
        .map(|h| h.size)
        .max()
        .unwrap_or(0);
    let limits = props.limits;
    let info = DeviceInfo {
        name: device_name(&props),
        kind: format!("{:?}", props.device_type),
        is_cpu: props.device_type == vk::PhysicalDeviceType::CPU,
        api_version: version_string(props.api_version),
        driver: format!("{driver_name} {driver_info}").trim().to_string(),
        max_image_dimension_3d: limits.max_image_dimension3_d,
        max_image_dimension_2d: limits.max_image_dimension2_d,
        max_image_array_layers: limits.max_image_array_layers,
        timestamp_period: f64::from(limits.timestamp_period),
        timestamp_valid_bits: families[family as usize].timestamp_valid_bits,
        device_local_bytes,
        max_work_group_count: limits.max_compute_work_group_count,
        subgroup_vote,
    };
    Ok((pd, family, info))
}

/// Fails with [`Error::MissingFeature`] unless the device has what presenting needs: the
/// swapchain and dynamic-rendering extensions and the dynamic-rendering feature.
pub(super) fn require_window_support(
    instance: &ash::Instance,
    physical: vk::PhysicalDevice,
    name: &str,
) -> Result<()> {
    // SAFETY: `physical` came from this instance.
    let available = unsafe { instance.enumerate_device_extension_properties(physical) }
        .call("vkEnumerateDeviceExtensionProperties")?;
    for wanted in [ash::khr::swapchain::NAME, ash::khr::dynamic_rendering::NAME] {
        let found = available
            .iter()
            .any(|e| e.extension_name_as_c_str().is_ok_and(|n| n == wanted));
        if !found {
            return Err(Error::MissingFeature {
                device: name.to_string(),
                feature: format!(
                    "{} (needed to present to a window)",
                    wanted.to_string_lossy()
                ),
            });
        }
    }
    let mut dynamic = vk::PhysicalDeviceDynamicRenderingFeaturesKHR::default();
    let mut features = vk::PhysicalDeviceFeatures2::default().push_next(&mut dynamic);
    // SAFETY: valid physical device; the chain lives until the call returns.
    unsafe { instance.get_physical_device_features2(physical, &mut features) };
    if dynamic.dynamic_rendering == vk::FALSE {
        return Err(Error::MissingFeature {
            device: name.to_string(),
            feature: "the dynamicRendering feature (the overlay draws without render passes)"
                .into(),
        });
    }
    Ok(())
}

/// Whether the device has `VK_KHR_synchronization2` with its feature: barriers then go through
/// `vkCmdPipelineBarrier2` ([`super::Cmd`]), else through the classic call.
pub(super) fn has_synchronization2(
    instance: &ash::Instance,
    physical: vk::PhysicalDevice,
) -> Result<bool> {
    // SAFETY: `physical` came from this instance.
    let available = unsafe { instance.enumerate_device_extension_properties(physical) }
        .call("vkEnumerateDeviceExtensionProperties")?;
    let wanted = ash::khr::synchronization2::NAME;
    if !available
        .iter()
        .any(|e| e.extension_name_as_c_str().is_ok_and(|n| n == wanted))
    {
        return Ok(false);
    }
    let mut sync2 = vk::PhysicalDeviceSynchronization2FeaturesKHR::default();
    let mut features = vk::PhysicalDeviceFeatures2::default().push_next(&mut sync2);
    // SAFETY: valid physical device; the chain lives until the call returns.
    unsafe { instance.get_physical_device_features2(physical, &mut features) };
    Ok(sync2.synchronization2 == vk::TRUE)
}
