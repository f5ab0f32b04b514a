//! The library's one error type.
//!
//! Every fallible function in `vkvol` returns [`Result`]. Variants say which layer failed and carry
//! enough context (the Vulkan call, the file, the scene key) for a one-line message a user can act
//! on. The CLI prints them with `anyhow`; nothing in the library panics on user input.

use std::fmt;
use std::path::PathBuf;

/// A Vulkan result code as [`Error::Vulkan`] carries it: its value and its name (`vk/` makes
/// them from `ash`'s codes; nothing else names `ash`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VkCode {
    /// The `VkResult` value.
    pub raw: i32,
    /// Its name, e.g. `ERROR_OUT_OF_DEVICE_MEMORY`.
    pub name: String,
}

impl fmt::Display for VkCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name)
    }
}

/// What went wrong, in words a user can act on.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A Vulkan entry point returned an error code.
    #[error("Vulkan call {call} failed: {result}")]
    Vulkan {
        /// The entry point, e.g. `vkCreateImage`.
        call: &'static str,
        /// The code it returned.
        result: VkCode,
    },
    /// The Vulkan loader (`libvulkan.so.1`) could not be opened.
    #[error(
        "cannot load the Vulkan library ({0}); install a Vulkan driver, e.g. `apt-get install mesa-vulkan-drivers libvulkan1`"
    )]
    Loader(String),
    /// No physical device fits, or the requested one does not exist.
    #[error("no usable Vulkan device: {0}")]
    NoDevice(String),
    /// The chosen device lacks a feature, format capability or limit we rely on.
    #[error("device `{device}` lacks {feature}")]
    MissingFeature {
        /// The device name.
        device: String,
        /// What is missing, e.g. "linear filtering of R16_UNORM 3D images".
        feature: String,
    },
    /// GPU memory could not be allocated.
    #[error("GPU memory allocation failed ({what}): {reason}")]
    Allocation {
        /// The object being allocated.
        what: String,
        /// The allocator's message.
        reason: String,
    },
    /// A volume file is missing, malformed, or unsupported.
    #[error("volume {path}: {reason}")]
    Volume {
        /// The file (or the synthetic volume's name).
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A scene file has a bad or unsupported value.
    #[error("scene key `{key}`: {reason}")]
    Scene {
        /// The dotted key, e.g. `render.step`.
        key: String,
        /// What is wrong and what is allowed.
        reason: String,
    },
    /// An environment variable of ours holds a value we do not know.
    #[error("environment variable {variable}: {reason}")]
    Environment {
        /// The variable, e.g. `VKVOL_VOLUME_LAYOUT`.
        variable: String,
        /// What is wrong and what is allowed.
        reason: String,
    },
    /// A file could not be read or written. The OS error is part of the message, not a
    /// `source`: printed with its chain (`{:#}`) it would appear twice.
    #[error("{}: {}", .path.display(), io_reason(.error))]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        error: std::io::Error,
    },
    /// A scene file is not valid JSON or does not fit the scene format, at a place in the file.
    #[error("{}:{line}:{column}: {reason}", .path.display())]
    SceneFile {
        /// The file (`(file)` when the text came from elsewhere).
        path: PathBuf,
        /// Line, from 1.
        line: usize,
        /// Column, from 1.
        column: usize,
        /// What is wrong, without the position.
        reason: String,
    },
    /// An image could not be encoded or decoded.
    #[error("image {path}: {reason}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The codec's message.
        reason: String,
    },
    /// The interactive viewer cannot start or was given bad input (no display, a bad script).
    #[error("viewer: {0}")]
    Viewer(String),
    /// The Vulkan validation layer reported problems (only when validation is on and
    /// `fail_on_validation` asked for it).
    #[error("Vulkan validation reported {} message(s); first: {}", .0.len(), .0.first().map(String::as_str).unwrap_or(""))]
    Validation(Vec<String>),
}

impl Error {
    /// Builds a [`Error::Scene`] from a key and a reason.
    pub fn scene(key: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Scene {
            key: key.into(),
            reason: reason.into(),
        }
    }

    /// Builds a [`Error::Volume`] from a path and a reason.
    pub fn volume(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Error::Volume {
            path: path.into(),
            reason: reason.into(),
        }
    }

    /// Whether this error means the machine has no Vulkan to draw with: no loader, no driver
    /// (`vkCreateInstance` answers `VK_ERROR_INCOMPATIBLE_DRIVER` or
    /// `VK_ERROR_INITIALIZATION_FAILED`), or no device. A device named but not found is also
    /// [`Error::NoDevice`]: callers that honour a name check for it first.
    pub fn means_no_vulkan(&self) -> bool {
        /// `VK_ERROR_INITIALIZATION_FAILED`, `VK_ERROR_INCOMPATIBLE_DRIVER`.
        const NO_DRIVER: [i32; 2] = [-3, -9];
        match self {
            Error::Loader(_) | Error::NoDevice(_) => true,
            Error::Vulkan { call, result } => {
                *call == "vkCreateInstance" && NO_DRIVER.contains(&result.raw)
            }
            _ => false,
        }
    }

    /// Builds an [`Error::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, error: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            error,
        }
    }
}

/// `v` as a message shows it: the shortest decimal that reads back as `v`, in exponent form
/// outside [1e-4, 1e15) so that `1e-320` does not print as 330 digits.
pub fn readable(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 || !a.is_finite() || (1e-4..1e15).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// The OS error in words, without the `(os error N)` code: "No such file or directory".
pub fn io_reason(error: &std::io::Error) -> String {
    let text = error.to_string();
    match text.rfind(" (os error ") {
        Some(i) if text.ends_with(')') => text[..i].to_string(),
        _ => text,
    }
}

/// The library's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
