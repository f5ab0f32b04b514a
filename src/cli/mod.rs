//! Subcommands of the `vkvol` binary. `anyhow` lives here and in `main.rs` only.

pub mod bench;
pub mod info;
pub mod render;
pub mod study;

use std::sync::Arc;

use anyhow::{Result, bail};

use vkvol::vk::{Device, DeviceDesc};

/// Options every GPU subcommand shares.
#[derive(clap::Args, Clone, Debug)]
pub struct GpuArgs {
    /// Vulkan device to use (a substring of its name; also VKVOL_DEVICE).
    #[arg(long, global = true)]
    pub device: Option<String>,
    /// Enable the Vulkan validation layer and fail if it reports anything.
    #[arg(long, global = true)]
    pub validate: bool,
}

impl GpuArgs {
    /// Opens the device these options ask for.
    pub fn open(&self) -> Result<Arc<Device>> {
        Ok(Device::new(&DeviceDesc {
            validation: self.validate,
            name: self.device.clone(),
        })?)
    }
}

/// Fails when the validation layer reported anything (always passes without `--validate`).
pub fn check_validation(device: &Device) -> Result<()> {
    let messages = device.validation_log().take();
    if messages.is_empty() {
        return Ok(());
    }
    for m in &messages {
        eprintln!("validation: {m}");
    }
    bail!(
        "the validation layer reported {} message(s)",
        messages.len()
    )
}
