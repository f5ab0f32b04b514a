//! Subcommands of the `vkvol` binary. `anyhow` lives here and in `main.rs` only.

pub mod animate;
pub mod bench;
pub mod bench_paged;
pub mod convert;
pub mod info;
pub mod paging;
pub mod render;
pub mod study;
pub mod suite;
pub mod view;
pub mod zarr_bench;

use std::io::{IsTerminal, Write as _};
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Result, anyhow, bail};

use vkvol::Error;
use vkvol::scene::{LoadDesc, Scene};
use vkvol::vk::{Device, DeviceDesc};
use vkvol::volume::formats::LoadOptions;

/// Options every GPU subcommand shares.
#[derive(clap::Args, Clone, Debug)]
pub struct GpuArgs {
    /// Vulkan device to use (a substring of its name; also VKVOL_DEVICE).
    #[arg(long, global = true)]
    pub device: Option<String>,
    /// Enable the Vulkan validation layer and fail if it reports anything.
    #[arg(long, global = true)]
    pub validate: bool,
}

/// The command that installs the GPU path on Debian and Ubuntu (the loader and lavapipe).
pub const INSTALL_VULKAN: &str = "sudo apt-get install -y mesa-vulkan-drivers libvulkan1";

/// The `--device` name that picks the CPU reference renderer (`vkvol render` only).
pub const REFERENCE_DEVICE: &str = "reference";

impl GpuArgs {
    /// Whether `--device reference` (or `VKVOL_DEVICE=reference`) asks for the CPU reference.
    pub fn wants_reference(&self) -> bool {
        let named = self
            .device
            .clone()
            .or_else(|| std::env::var("VKVOL_DEVICE").ok());
        named.is_some_and(|n| n.eq_ignore_ascii_case(REFERENCE_DEVICE))
    }

    /// Opens the device, or `None` where the CPU reference draws instead: asked for with
    /// `--device reference`, or no Vulkan here (no loader, no driver, no device, and none was
    /// named), which it says in one line with the command that installs the GPU path.
    pub fn open_or_reference(&self) -> Result<Option<Arc<Device>>> {
        if self.wants_reference() {
            return Ok(None);
        }
        let named = self.device.is_some() || std::env::var_os("VKVOL_DEVICE").is_some();
        match self.open() {
            Ok(device) => Ok(Some(device)),
            Err(e) => match e.downcast_ref::<Error>() {
                Some(cause) if cause.means_no_vulkan() && !named && !self.validate => {
                    eprintln!(
                        "vkvol: no Vulkan here ({}): drawing with the CPU reference renderer; \
                         for the GPU path: {INSTALL_VULKAN}",
                        short_cause(cause)
                    );
                    Ok(None)
                }
                _ => Err(e),
            },
        }
    }

    /// Opens the device these options ask for.
    pub fn open(&self) -> Result<Arc<Device>> {
        Ok(Device::new(&DeviceDesc {
            validation: self.validate,
            name: self.device.clone(),
            ..Default::default()
        })?)
    }
}

/// Why there is no Vulkan, in a few words (the loader's own message is long).
fn short_cause(e: &Error) -> String {
    match e {
        Error::Loader(_) => "no libvulkan.so.1".into(),
        Error::NoDevice(_) => "no device".into(),
        _ => "no driver".into(),
    }
}

/// Destroys the device and fails when the validation layer reported anything, during the run or
/// while the device was destroyed (always passes without `--validate`). Drop everything that
/// holds the device first (the renderer): a device still held is reported as a message.
pub fn check_validation(device: Arc<Device>) -> Result<()> {
    let messages = device.finish();
    if messages.is_empty() {
        return Ok(());
    }
    for m in &messages {
        eprintln!("validation: {m}");
    }
    bail!(
        "the validation layer reported {} message(s)",
        messages.len()
    )
}

/// How to read a volume file: the command-line form of the scene's `volume.load` block.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct LoadArgs {
    /// Raw files: voxel counts, `X,Y,Z`.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_list::<u32, 3>)]
    pub dims: Option<[u32; 3]>,
    /// Raw files: sample type (uint8, int8, uint16, int16, uint32, int32, float32, float64).
    #[arg(long = "type", value_name = "TYPE")]
    pub source_type: Option<String>,
    /// Raw files: byte order, `little` or `big`.
    #[arg(long)]
    pub endian: Option<String>,
    /// Raw files: bytes to skip before the voxels.
    #[arg(long, value_name = "BYTES")]
    pub header_skip: Option<u64>,
    /// Voxel spacing replacing the file's, `X,Y,Z`.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_list::<f64, 3>)]
    pub spacing: Option<[f64; 3]>,
    /// Atlases: tile grid, `COLUMNS,ROWS`.
    #[arg(long, value_name = "C,R", value_parser = parse_list::<u32, 2>)]
    pub atlas_grid: Option<[u32; 2]>,
    /// Atlases: number of slices.
    #[arg(long, value_name = "N")]
    pub atlas_slices: Option<u32>,
    /// Atlases: PNG channel with the data (0 = red or gray, 3 = alpha).
    #[arg(long, value_name = "C")]
    pub atlas_channel: Option<u8>,
    /// Box-filter the volume by K on each axis.
    #[arg(long, value_name = "K")]
    pub downsample: Option<u32>,
    /// DICOM folders with several series: which one (SeriesInstanceUID or 1-based number).
    #[arg(long, value_name = "UID|N")]
    pub series: Option<String>,
    /// OME-Zarr: the time point (`t` axis) to read (default 0).
    #[arg(long = "t", value_name = "T")]
    pub t: Option<u32>,
    /// OME-Zarr: the channel (`c` axis) to read (default 0).
    #[arg(long = "c", value_name = "C")]
    pub c: Option<u32>,
}

impl LoadArgs {
    /// The scene-file form (so the checks and messages are the scene's).
    pub fn to_desc(&self) -> LoadDesc {
        LoadDesc {
            dims: self.dims,
            source_type: self.source_type.clone(),
            endian: self.endian.clone(),
            header_skip: self.header_skip,
            spacing: self.spacing,
            atlas_grid: self.atlas_grid,
            atlas_slices: self.atlas_slices,
            atlas_channel: self.atlas_channel,
            downsample: self.downsample,
            series: self.series.clone(),
            t: self.t,
            c: self.c,
        }
    }

    /// The loader options, checked; errors name the flag (`--dims`), not the scene key.
    pub fn to_options(&self) -> Result<LoadOptions> {
        self.to_desc().to_options().map_err(|e| match e {
            Error::Scene { key, reason } => {
                let name = key.trim_start_matches("volume.load.");
                let name = name.split('[').next().unwrap_or(name);
                let flag = match name {
                    "type" => "--type".to_string(),
                    other => format!("--{}", other.replace('_', "-")),
                };
                anyhow!("{flag}: {reason}")
            }
            other => other.into(),
        })
    }
}

/// A library error about a command-line value, named by its flag: the library says
/// "scene key `methods`", the user typed `--method`.
pub fn flag_error(flag: &str, e: Error) -> anyhow::Error {
    match e {
        Error::Scene { reason, .. } => anyhow!("{flag}: {reason}"),
        other => other.into(),
    }
}

/// Reads a scene file; value errors name the file once (JSON errors already do, as
/// `file:line:column`).
pub fn load_scene(path: &Path) -> Result<Scene> {
    if !path.exists() {
        bail!("{}: no such file", path.display());
    }
    Scene::load(path).map_err(|e| match e {
        e @ Error::Scene { .. } => anyhow!("{}: {e}", path.display()),
        other => other.into(),
    })
}

/// Prints a one-line warning.
pub fn warn(message: &str) {
    eprintln!("vkvol: warning: {message}");
}

/// A one-line progress bar on stderr (a line per update when stderr is not a terminal).
pub fn progress(started: Instant) -> impl FnMut(usize, usize, &str) {
    let tty = std::io::stderr().is_terminal();
    move |done, total, what| {
        const WIDTH: usize = 30;
        let filled = WIDTH * done / total.max(1);
        let bar = format!("{}{}", "#".repeat(filled), "-".repeat(WIDTH - filled));
        let line = format!(
            "[{bar}] {done}/{total} {:>6.1}s {what}",
            started.elapsed().as_secs_f64()
        );
        let mut err = std::io::stderr();
        if tty {
            let _ = write!(err, "\r{line:<90}");
            if done == total {
                let _ = writeln!(err);
            }
        } else {
            let _ = writeln!(err, "{line}");
        }
    }
}

/// Parses `N` comma-separated numbers.
fn parse_list<T: std::str::FromStr, const N: usize>(text: &str) -> Result<[T; N], String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != N {
        return Err(format!("`{text}` is not {N} comma-separated numbers"));
    }
    let values: Vec<T> = parts
        .iter()
        .map(|p| p.parse::<T>().map_err(|_| format!("`{p}` is not a number")))
        .collect::<Result<_, _>>()?;
    values
        .try_into()
        .map_err(|_| format!("`{text}` is not {N} numbers"))
}
