//! The embedded SPIR-V modules, one per pass, specialization and output format (built by
//! `build.rs`, whose pass table is the one list of them).

use super::{OutputFormat, Pass, Variant, VolumeLayout};
use crate::error::{Error, Result};

include!(concat!(env!("OUT_DIR"), "/modules.rs"));

/// The module name of `pass` specialized as `variant`, writing `format`.
pub fn module_name(pass: Pass, variant: Variant, format: OutputFormat) -> String {
    format!("{}{}.{}.spv", pass.name(), variant.suffix(), format.name())
}

/// The module name of a utility shader (`minmax`, `gradients`: one format, they write no output
/// image) over a volume laid out as `layout`.
pub fn utility_name(utility: &str, layout: VolumeLayout) -> String {
    format!("{utility}{}.spv", layout.suffix())
}

/// The SPIR-V of `pass` specialized as `variant`, writing `format`.
///
/// # Errors
/// [`Error::MissingFeature`] when `build.rs` built no such module (a pass asked for a
/// specialization its table does not list).
pub fn spirv(pass: Pass, variant: Variant, format: OutputFormat) -> Result<&'static [u8]> {
    spirv_named(&module_name(pass, variant, format))
}

/// The SPIR-V of the module `name`.
///
/// # Errors
/// [`Error::MissingFeature`] when `build.rs` built no such module.
pub fn spirv_named(name: &str) -> Result<&'static [u8]> {
    ALL.iter()
        .find(|(n, _)| *n == name)
        .map(|(_, bytes)| *bytes)
        .ok_or_else(|| Error::MissingFeature {
            device: "vkvol".into(),
            feature: format!("the shader module {name} (not in build.rs's pass table)"),
        })
}
