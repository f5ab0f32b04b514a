//! Vulkan result codes as the crate's [`Error::Vulkan`]: the one place that converts them.

use ash::vk;

use crate::error::{Error, Result, VkCode};

impl From<vk::Result> for VkCode {
    fn from(result: vk::Result) -> VkCode {
        VkCode {
            raw: result.as_raw(),
            name: result.to_string(),
        }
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
