//! The paging flags the GPU subcommands share (`--paged`, `--gpu-budget`, `--host-budget`,
//! `--cache-dir`, and their environment variables), parsed and checked in one place, and the
//! decision whether a volume is paged (SPEC §8: only where it must be, or where asked).

use std::path::PathBuf;

use anyhow::{Result, bail};

use vkvol::policy::lod::Lod;
use vkvol::scene::Scene;
use vkvol::vk::DeviceInfo;
use vkvol::volume::Volume;

/// The paging flags.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct PagingArgs {
    /// Hold the volume as bricks streamed into a GPU pool, even where it fits whole (a volume
    /// past the device's texture limits or the GPU budget, or a scene with `render.lod` other
    /// than 0, is paged anyway).
    #[arg(long)]
    pub paged: bool,
    /// MiB of GPU memory the brick pool and its tables may take (also VKVOL_GPU_BUDGET_MIB;
    /// default: half the device's memory).
    #[arg(long, value_name = "MiB")]
    pub gpu_budget: Option<u64>,
    /// MiB of host memory for bricks and levels (also VKVOL_HOST_BUDGET_MIB; default: half the
    /// machine's memory). Reported against the peak RSS.
    #[arg(long, value_name = "MiB")]
    pub host_budget: Option<u64>,
    /// Folder for the coarse levels built from a file the first time it is paged (checked to
    /// be writable; until the on-disk pyramid lands, levels are built in memory).
    #[arg(long, value_name = "DIR")]
    pub cache_dir: Option<PathBuf>,
}

/// Budgets above this many MiB (1 PiB) are taken for typing mistakes.
const MAX_BUDGET_MIB: u64 = 1 << 30;

/// A MiB budget from `flag`, else the environment variable `env`; `None` when neither is set.
fn budget_mib(flag: &str, value: Option<u64>, env: &str) -> Result<Option<u64>> {
    let (source, mib) = match value {
        Some(v) => (flag.to_string(), v),
        None => match std::env::var(env) {
            Ok(text) if !text.trim().is_empty() => {
                let v = text
                    .trim()
                    .parse::<u64>()
                    .map_err(|_| anyhow::anyhow!("{env}: `{text}` is not a whole number of MiB"))?;
                (env.to_string(), v)
            }
            _ => return Ok(None),
        },
    };
    if !(1..=MAX_BUDGET_MIB).contains(&mib) {
        bail!("{source}: {mib} MiB is outside [1, {MAX_BUDGET_MIB}]");
    }
    Ok(Some(mib))
}

/// The machine's memory in bytes (`/proc/meminfo`), if known.
fn host_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// The process's peak resident memory in bytes (`VmHWM`), if known.
pub fn peak_rss() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = text.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Bytes as MiB with one decimal.
pub fn mib(bytes: u64) -> String {
    format!("{:.1} MiB", bytes as f64 / f64::from(1 << 20))
}

impl PagingArgs {
    /// Checks the flags before any work: the budgets' ranges, the cache folder writable.
    pub fn check(&self) -> Result<()> {
        self.gpu_budget_mib()?;
        self.host_budget_bytes()?;
        if let Some(dir) = &self.cache_dir {
            std::fs::create_dir_all(dir)
                .map_err(|e| anyhow::anyhow!("--cache-dir: {}: {e}", dir.display()))?;
            let probe = dir.join(format!(".vkvol-write-test-{}", std::process::id()));
            std::fs::write(&probe, b"").map_err(|e| {
                anyhow::anyhow!("--cache-dir: {} is not writable: {e}", dir.display())
            })?;
            let _ = std::fs::remove_file(probe);
        }
        Ok(())
    }

    fn gpu_budget_mib(&self) -> Result<Option<u64>> {
        budget_mib("--gpu-budget", self.gpu_budget, "VKVOL_GPU_BUDGET_MIB")
    }

    /// The GPU budget in bytes: the flag, the variable, else half the device's memory.
    pub fn gpu_budget_bytes(&self, device: &DeviceInfo) -> Result<u64> {
        Ok(match self.gpu_budget_mib()? {
            Some(m) => m << 20,
            None => device.device_local_bytes / 2,
        })
    }

    /// The host budget in bytes: the flag, the variable, else half the machine's memory.
    pub fn host_budget_bytes(&self) -> Result<u64> {
        Ok(
            match budget_mib("--host-budget", self.host_budget, "VKVOL_HOST_BUDGET_MIB")? {
                Some(m) => m << 20,
                None => host_memory().unwrap_or(8 << 30) / 2,
            },
        )
    }

    /// Why `volume` is paged for `scene` on `device`, or `None` where it is held whole.
    pub fn reason(
        &self,
        scene: &Scene,
        volume: &Volume,
        device: &DeviceInfo,
    ) -> Result<Option<String>> {
        if self.paged {
            return Ok(Some("--paged".into()));
        }
        if scene.render.lod_policy() != Lod::Fixed(0) {
            return Ok(Some("render.lod reads coarser levels".into()));
        }
        let limit = device.max_image_dimension_3d;
        if volume.dims.iter().any(|&d| d > limit) {
            return Ok(Some(format!(
                "{}x{}x{} is past the device's 3D texture limit ({limit})",
                volume.dims[0], volume.dims[1], volume.dims[2]
            )));
        }
        let budget = self.gpu_budget_bytes(device)?;
        if volume.gpu_bytes() > budget {
            return Ok(Some(format!(
                "{} is over the GPU budget ({})",
                mib(volume.gpu_bytes()),
                mib(budget)
            )));
        }
        Ok(None)
    }
}
