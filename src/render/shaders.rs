//! The embedded SPIR-V modules, one per pass, specialization and output format (built by
//! `build.rs`, whose pass table is the one list of them).

use super::{OutputFormat, Pass, Variant};
use crate::error::{Error, Result};

include!(concat!(env!("OUT_DIR"), "/modules.rs"));

/// The occupancy-grid builder (one format: it writes no image).
pub const MINMAX: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/minmax.spv"));

/// The module name of `pass` specialized as `variant`, writing `format`.
pub fn module_name(pass: Pass, variant: Variant, format: OutputFormat) -> String {
    format!("{}{}.{}.spv", pass.name(), variant.suffix(), format.name())
}

/// The precomputed-gradient builder (one format: it writes no output image).
pub const GRADIENTS: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/gradients.spv"));

/// The SPIR-V of `pass` specialized as `variant`, writing `format`.
///
/// # Errors
/// [`Error::MissingFeature`] when `build.rs` built no such module (a pass asked for a
/// specialization its table does not list).
pub fn spirv(pass: Pass, variant: Variant, format: OutputFormat) -> Result<&'static [u8]> {
    let name = module_name(pass, variant, format);
    ALL.iter()
        .find(|(n, _)| *n == name)
        .map(|(_, bytes)| *bytes)
        .ok_or_else(|| Error::MissingFeature {
            device: "vkvol".into(),
            feature: format!("the shader module {name} (not in build.rs's pass table)"),
        })
}
