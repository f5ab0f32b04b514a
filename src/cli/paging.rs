//! The paging flags the GPU subcommands share (`--paged`, `--gpu-budget`, `--host-budget`,
//! `--cache-dir`, and their environment variables), parsed and checked in one place, and the
//! decision whether a volume is paged (SPEC §8: only where it must be, or where asked).

use std::path::PathBuf;

use anyhow::Result;

use vkvol::Error;
use vkvol::scene::Scene;
use vkvol::vk::DeviceInfo;
use vkvol::volume::Volume;
use vkvol::volume::budget::{self, Budgets};
use vkvol::volume::pyramid::{PyramidOptions, default_cache_dir};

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
    /// machine's memory): level builds and brick reads stay within it.
    #[arg(long, value_name = "MiB")]
    pub host_budget: Option<u64>,
    /// Folder for the coarse levels built from a file the first time it is paged (default
    /// $XDG_CACHE_HOME/vkvol, else ~/.cache/vkvol).
    #[arg(long, value_name = "DIR")]
    pub cache_dir: Option<PathBuf>,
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
    /// Checks the flags before any work: the budgets, the cache folder writable.
    pub fn check(&self) -> Result<()> {
        self.budgets(1)?;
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

    /// The budgets: the flags, else the environment, else `gpu_default` bytes for the GPU and
    /// half of RAM for the host.
    pub fn budgets(&self, gpu_default: u64) -> Result<Budgets> {
        Budgets::resolve(self.gpu_budget, self.host_budget, gpu_default).map_err(|e| match e {
            Error::Scene { key, reason } => anyhow::anyhow!("{key}: {reason}"),
            other => other.into(),
        })
    }

    /// The GPU budget in bytes: the flag, the variable, else half the device's memory.
    pub fn gpu_budget_bytes(&self, device: &DeviceInfo) -> Result<u64> {
        Ok(self.budgets(device.device_local_bytes / 2)?.gpu_bytes)
    }

    /// The host budget in bytes: the flag, the variable, else half the machine's memory.
    pub fn host_budget_bytes(&self) -> Result<u64> {
        Ok(self.budgets(1)?.host_bytes)
    }

    /// How pyramids build and cache their levels under `budgets`.
    pub fn pyramid_options(&self, budgets: &Budgets) -> Result<PyramidOptions> {
        let cache_dir = match &self.cache_dir {
            Some(dir) => dir.clone(),
            None => default_cache_dir().ok_or_else(|| {
                anyhow::anyhow!(
                    "no cache folder: neither XDG_CACHE_HOME nor HOME is set; give --cache-dir"
                )
            })?,
        };
        Ok(PyramidOptions {
            cache_dir,
            host_budget: budgets.host_bytes,
        })
    }

    /// Why `volume` is paged for `scene` on `device`, or `None` where it is held whole.
    pub fn reason(
        &self,
        scene: &Scene,
        volume: &Volume,
        device: &DeviceInfo,
    ) -> Result<Option<String>> {
        if let Some(asked) = vkvol::open::paging_asked(scene, self.paged) {
            return Ok(Some(asked.into()));
        }
        let reasons = budget::device_reasons(
            volume.dims,
            volume.gpu_bytes(),
            device.max_image_dimension_3d,
            self.gpu_budget_bytes(device)?,
        );
        if !reasons.is_empty() {
            return Ok(Some(reasons.join("; ")));
        }
        Ok(None)
    }
}
