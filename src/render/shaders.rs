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

/// `spirv` without its subgroup votes, for a device that has none: every `OpGroupNonUniformAll`
/// (`build.rs` makes them from `subgroup_all` in `glsl/common.glsl`) becomes a comparison that is
/// always false, and the capabilities it needed go. The DVR passes then visit every sample, as
/// they would where no two lanes agree: the same image.
pub fn without_votes(spirv: &[u8]) -> Vec<u8> {
    const HEADER: usize = 5;
    const OP_CAPABILITY: u32 = 17;
    const OP_LOGICAL_NOT_EQUAL: u32 = 165;
    const OP_GROUP_NON_UNIFORM_ALL: u32 = 334;
    const CAPABILITY_GROUP_NON_UNIFORM: u32 = 61;
    const CAPABILITY_GROUP_NON_UNIFORM_VOTE: u32 = 62;
    let words: Vec<u32> = spirv
        .chunks_exact(4)
        .map(|w| u32::from_le_bytes([w[0], w[1], w[2], w[3]]))
        .collect();
    let mut out = words[..HEADER.min(words.len())].to_vec();
    let mut at = HEADER;
    while at < words.len() {
        let count = ((words[at] >> 16) as usize).max(1);
        let ins = &words[at..(at + count).min(words.len())];
        at += count;
        match (ins[0] & 0xffff, ins) {
            (
                OP_CAPABILITY,
                [
                    _,
                    CAPABILITY_GROUP_NON_UNIFORM | CAPABILITY_GROUP_NON_UNIFORM_VOTE,
                ],
            ) => {}
            (OP_GROUP_NON_UNIFORM_ALL, [_, ty, result, _, arg]) => {
                out.extend([5 << 16 | OP_LOGICAL_NOT_EQUAL, *ty, *result, *arg, *arg]);
            }
            _ => out.extend_from_slice(ins),
        }
    }
    out.iter().flat_map(|w| w.to_le_bytes()).collect()
}
