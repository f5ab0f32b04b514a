//! Vulkan result codes as the crate's [`Error::Vulkan`]: the one place that converts them.

use std::fmt;

use ash::vk;

use crate::error::{Error, Result};

/// A Vulkan result code, as [`Error::Vulkan`] carries it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct VkCode(pub(crate) vk::Result);

impl fmt::Display for VkCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(&self.0, f)
    }
}

impl From<vk::Result> for VkCode {
    fn from(result: vk::Result) -> VkCode {
        VkCode(result)
    }
}

/// Turns `ash` results into [`Error::Vulkan`] with the call's name.
pub(crate) trait VkResultExt<T> {
    /// Names the call that produced this result.
    fn call(self, call: &'static str) -> Result<T>;
}

impl<T> VkResultExt<T> for std::result::Result<T, vk::Result> {
    fn call(self, call: &'static str) -> Result<T> {
        self.map_err(|result| Error::Vulkan {
            call,
            result: result.into(),
        })
    }
}
