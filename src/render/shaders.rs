//! The embedded SPIR-V modules, one per pass and output format (built by `build.rs`).

use super::{OutputFormat, Pass};

macro_rules! spv {
    ($name:literal) => {
        include_bytes!(concat!(env!("OUT_DIR"), "/", $name, ".spv"))
    };
}

/// Every module `build.rs` produces, by file name (what `spirv/` must hold).
pub const ALL: &[(&str, &[u8])] = &[
    ("minmax.spv", spv!("minmax")),
    ("dvr.rgba8.spv", spv!("dvr.rgba8")),
    ("dvr.rgba32f.spv", spv!("dvr.rgba32f")),
    ("mip.rgba8.spv", spv!("mip.rgba8")),
    ("mip.rgba32f.spv", spv!("mip.rgba32f")),
    ("iso.rgba8.spv", spv!("iso.rgba8")),
    ("iso.rgba32f.spv", spv!("iso.rgba32f")),
    ("ceiling.rgba8.spv", spv!("ceiling.rgba8")),
    ("ceiling.rgba32f.spv", spv!("ceiling.rgba32f")),
    ("dvr_preint.rgba8.spv", spv!("dvr_preint.rgba8")),
    ("dvr_preint.rgba32f.spv", spv!("dvr_preint.rgba32f")),
];

/// The occupancy-grid builder (one format: it writes no image).
pub const MINMAX: &[u8] = spv!("minmax");

/// The SPIR-V of `pass` writing `format`.
pub fn spirv(pass: Pass, format: OutputFormat) -> &'static [u8] {
    let name = format!("{}.{}.spv", pass.name(), format.name());
    ALL.iter()
        .find(|(n, _)| *n == name)
        .map(|(_, bytes)| *bytes)
        .unwrap_or(&[])
}
