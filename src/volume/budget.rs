//! Memory budgets and the paging decision (SPEC §8: budgets belong to the machine, never the
//! scene).
//!
//! [`Budgets`] holds the GPU and host bytes a paged render may use: from the command line
//! (`--gpu-budget MiB`, `--host-budget MiB`), else the environment (`VKVOL_GPU_BUDGET_MIB`,
//! `VKVOL_HOST_BUDGET_MIB`), else the defaults: half of the machine's RAM (`/proc/meminfo`'s
//! MemTotal) for the host, the caller's for the GPU (the pager knows its device).
//! [`would_page`] says whether and why a volume must be paged, from its [`PyramidDesc`] alone
//! (dimensions and precision, no voxel), and refuses budgets too small for the coarsest level.
//! No Vulkan.

use crate::error::{Error, Result};
use crate::volume::MAX_VOXELS;
use crate::volume::pyramid::PyramidDesc;

/// The environment variable for the GPU budget, in MiB.
pub const GPU_ENV: &str = "VKVOL_GPU_BUDGET_MIB";
/// The environment variable for the host budget, in MiB.
pub const HOST_ENV: &str = "VKVOL_HOST_BUDGET_MIB";
/// The host budget when `/proc/meminfo` cannot be read: 2 GiB.
const FALLBACK_HOST: u64 = 2 << 30;
/// Bytes per MiB.
const MIB: u64 = 1 << 20;
/// The most a source's cache of decoded chunks (the OME-Zarr chunk cache) holds, whatever the
/// host budget: 256 MiB.
pub const MAX_CHUNK_CACHE: u64 = 256 << 20;

/// The memory a paged volume may take, in bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Budgets {
    /// GPU memory for the brick pool and page tables.
    pub gpu_bytes: u64,
    /// Host memory for bricks in flight, caches and level builds.
    pub host_bytes: u64,
}

impl Budgets {
    /// The budgets from the flags (MiB) where given, else from [`GPU_ENV`] / [`HOST_ENV`],
    /// else `gpu_default` bytes and [`default_host_bytes`].
    ///
    /// # Errors
    /// [`Error::Scene`] keyed by the flag for a zero flag value; [`Error::Environment`] for a
    /// variable that is not a whole number of MiB above 0.
    pub fn resolve(gpu_mib: Option<u64>, host_mib: Option<u64>, gpu_default: u64) -> Result<Self> {
        let pick = |flag: Option<u64>, name: &str, var: &str, default: u64| -> Result<u64> {
            if let Some(mib) = flag {
                if mib == 0 {
                    return Err(Error::scene(name, "must be at least 1 (MiB)"));
                }
                return Ok(mib.saturating_mul(MIB));
            }
            match std::env::var(var).ok().filter(|v| !v.trim().is_empty()) {
                None => Ok(default),
                Some(v) => match v.trim().parse::<u64>() {
                    Ok(mib) if mib > 0 => Ok(mib.saturating_mul(MIB)),
                    _ => Err(Error::Environment {
                        variable: var.into(),
                        reason: format!("is `{v}`; it must be a whole number of MiB above 0"),
                    }),
                },
            }
        };
        Ok(Budgets {
            gpu_bytes: pick(gpu_mib, "--gpu-budget", GPU_ENV, gpu_default)?,
            host_bytes: pick(host_mib, "--host-budget", HOST_ENV, default_host_bytes())?,
        })
    }
}

/// The share of a host budget of `host_bytes` that a source's cache of decoded chunks may hold
/// (the OME-Zarr chunk cache, [`crate::volume::bricks::BrickSource::cache_bytes`]): a quarter,
/// at most [`MAX_CHUNK_CACHE`]. The cache lives inside the budget: the bricks in flight and
/// the level builds take the budget less this share.
pub fn chunk_cache_share(host_bytes: u64) -> u64 {
    (host_bytes / 4).min(MAX_CHUNK_CACHE)
}

/// Half of the machine's RAM (MemTotal in `/proc/meminfo`), or 2 GiB when it cannot be read.
pub fn default_host_bytes() -> u64 {
    std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|text| mem_total(&text))
        .map_or(FALLBACK_HOST, |total| total / 2)
}

/// MemTotal in bytes from `/proc/meminfo`'s text.
fn mem_total(text: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
}

/// Whether a volume must be paged, and why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Paging {
    /// One line per reason the volume cannot be held unpaged; empty when it can.
    pub reasons: Vec<String>,
}

impl Paging {
    /// True when the volume must be paged.
    pub fn paged(&self) -> bool {
        !self.reasons.is_empty()
    }
}

/// Whether the volume `desc` describes must be paged on a device whose 3D textures are at most
/// `max_texture_side` a side under `budgets`: its longest side is over the device's limit, its
/// level 0 over the GPU or the host budget, or its voxel count over the unpaged loader's
/// [`MAX_VOXELS`]. Reads no voxel: call it before anything is generated or loaded.
///
/// # Errors
/// [`Error::Volume`] naming the volume when the coarsest level (which a paged render always
/// holds) does not fit the GPU or the host budget.
pub fn would_page(desc: &PyramidDesc, max_texture_side: u32, budgets: &Budgets) -> Result<Paging> {
    let coarsest = desc.coarsest();
    for (what, flag, budget) in [
        ("GPU", "--gpu-budget", budgets.gpu_bytes),
        ("host", "--host-budget", budgets.host_bytes),
    ] {
        if coarsest.bytes > budget {
            return Err(Error::volume(
                &desc.name,
                format!(
                    "the {what} budget ({}) is too small for the coarsest level ({}, {}): raise \
                     {flag}",
                    size(budget),
                    dims_text(coarsest.dims),
                    size(coarsest.bytes)
                ),
            ));
        }
    }
    let level0 = &desc.levels[0];
    let voxels: u64 = level0.dims.iter().map(|&n| u64::from(n)).product();
    let mut reasons = device_reasons(
        level0.dims,
        level0.bytes,
        max_texture_side,
        budgets.gpu_bytes,
    );
    if level0.bytes > budgets.host_bytes {
        reasons.push(format!(
            "its {} are over the host budget {}",
            size(level0.bytes),
            size(budgets.host_bytes)
        ));
    }
    if voxels > MAX_VOXELS {
        reasons.push(format!(
            "its {voxels} voxels are over the unpaged limit {MAX_VOXELS}"
        ));
    }
    Ok(Paging { reasons })
}

/// Why a volume of `dims` taking `bytes` on the device cannot be one 3D texture on a device
/// whose textures are at most `max_texture_side` a side, within `gpu_budget` bytes: its longest
/// side, its bytes, or both; none where it can. A volume held whole for one of these reasons
/// is paged from memory.
pub fn device_reasons(
    dims: [u32; 3],
    bytes: u64,
    max_texture_side: u32,
    gpu_budget: u64,
) -> Vec<String> {
    let longest = dims.iter().copied().max().unwrap_or(0);
    let mut reasons = Vec::new();
    if longest > max_texture_side {
        reasons.push(format!(
            "its longest side {longest} is over the device's 3D texture limit {max_texture_side}"
        ));
    }
    if bytes > gpu_budget {
        reasons.push(format!(
            "its {} are over the GPU budget {}",
            size(bytes),
            size(gpu_budget)
        ));
    }
    reasons
}

/// `W x H x D`.
pub fn dims_text(d: [u32; 3]) -> String {
    format!("{}x{}x{}", d[0], d[1], d[2])
}

/// Bytes in the unit that reads best (`512 B`, `3.0 MiB`, `16.0 GiB`).
pub fn size(bytes: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = bytes as f64;
    let mut unit = 0;
    while v >= 1024.0 && unit + 1 < UNITS.len() {
        v /= 1024.0;
        unit += 1;
    }
    if unit == 0 {
        format!("{bytes} B")
    } else {
        format!("{v:.1} {}", UNITS[unit])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::bricks::Precision;

    #[test]
    fn meminfo_gives_the_total() {
        let text = "MemTotal:       24576000 kB\nMemFree:  100 kB\n";
        assert_eq!(mem_total(text), Some(24576000 * 1024));
        assert_eq!(mem_total("nothing"), None);
    }

    #[test]
    fn flags_win_and_zero_is_refused() {
        let b = Budgets::resolve(Some(512), Some(1024), 7).unwrap();
        assert_eq!(b.gpu_bytes, 512 << 20);
        assert_eq!(b.host_bytes, 1 << 30);
        let e = Budgets::resolve(Some(0), None, 7).unwrap_err().to_string();
        assert!(e.contains("--gpu-budget"), "{e}");
    }

    #[test]
    fn the_chunk_cache_is_a_quarter_of_the_host_budget_at_most_256_mib() {
        assert_eq!(chunk_cache_share(16 << 20), 4 << 20);
        assert_eq!(chunk_cache_share(1 << 30), MAX_CHUNK_CACHE);
        assert_eq!(chunk_cache_share(12 << 30), MAX_CHUNK_CACHE);
        assert_eq!(chunk_cache_share(3), 0);
    }

    #[test]
    fn paging_reasons_come_from_dims_alone() {
        let desc = PyramidDesc::from_levels("v", Precision::U16, &[[2048; 3]]);
        let b = Budgets {
            gpu_bytes: 512 << 20,
            host_bytes: 1 << 30,
        };
        let p = would_page(&desc, 2048, &b).unwrap();
        assert_eq!(p.reasons.len(), 2, "{:?}", p.reasons);
        assert!(p.reasons[0].contains("16.0 GiB are over the GPU budget 512.0 MiB"));
        let small = PyramidDesc::from_levels("v", Precision::U8, &[[64; 3]]);
        assert!(!would_page(&small, 2048, &b).unwrap().paged());
        let p = would_page(&small, 32, &b).unwrap();
        assert!(p.reasons[0].contains("texture limit 32"), "{:?}", p.reasons);
        let tiny = Budgets {
            gpu_bytes: 100,
            host_bytes: 1 << 30,
        };
        let e = would_page(&desc, 2048, &tiny).unwrap_err().to_string();
        assert!(
            e.contains("coarsest level") && e.contains("--gpu-budget"),
            "{e}"
        );
    }
}
