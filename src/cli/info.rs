//! `vkvol info`: the Vulkan devices, the chosen one's limits and formats.

use anyhow::Result;

use vkvol::vk::raw::Format;

use super::{GpuArgs, check_validation};

/// Arguments of `vkvol info`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs `vkvol info`.
pub fn run(gpu: &GpuArgs, _args: Args) -> Result<()> {
    for (name, kind, api) in vkvol::vk::list_devices()? {
        println!("device: {name} ({kind}, Vulkan {api})");
    }
    let device = gpu.open()?;
    let i = &device.info;
    println!("chosen: {} [{}], driver {}", i.name, i.kind, i.driver);
    println!(
        "limits: maxImageDimension3D={} maxImageDimension2D={} timestampPeriod={}ns \
         timestampValidBits={} deviceLocal={} MiB",
        i.max_image_dimension_3d,
        i.max_image_dimension_2d,
        i.timestamp_period,
        i.timestamp_valid_bits,
        i.device_local_bytes >> 20
    );
    for (format, name) in [
        (Format::R8_UNORM, "R8_UNORM"),
        (Format::R16_UNORM, "R16_UNORM"),
        (Format::R32_SFLOAT, "R32_SFLOAT"),
        (Format::R32G32B32A32_SFLOAT, "R32G32B32A32_SFLOAT"),
        (Format::R8G8B8A8_UNORM, "R8G8B8A8_UNORM"),
    ] {
        println!("format {name}: {:?}", device.format_features(format));
    }
    check_validation(&device)
}
