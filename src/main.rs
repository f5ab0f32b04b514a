//! The `vkvol` command line: render, info. Errors print one line and exit non-zero.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};

use vkvol::render::{OutputFormat, Pass, Renderer};
use vkvol::scene::Scene;
use vkvol::vk::{Device, DeviceDesc};

/// A volume renderer on raw Vulkan.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    /// Vulkan device to use (a substring of its name; also VKVOL_DEVICE).
    #[arg(long, global = true)]
    device: Option<String>,
    /// Enable the Vulkan validation layer and fail if it reports anything.
    #[arg(long, global = true)]
    validate: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene to a PNG (no scene: the built-in default scene).
    Render {
        /// Scene file (JSON, see SPEC.md).
        scene: Option<PathBuf>,
        /// Output PNG.
        #[arg(long, short, default_value = "out.png")]
        out: PathBuf,
        /// Render on the CPU reference renderer instead of the GPU.
        #[arg(long)]
        reference: bool,
        /// Time the pass: N dispatches after a warm-up; prints `gpu_ms_median=<ms> samples=<n>`.
        #[arg(long, value_name = "N")]
        repeat: Option<usize>,
        /// Override the image width.
        #[arg(long)]
        width: Option<u32>,
        /// Override the image height.
        #[arg(long)]
        height: Option<u32>,
        /// Write the scene actually rendered (after overrides) as JSON.
        #[arg(long, value_name = "FILE")]
        save_scene: Option<PathBuf>,
    },
    /// Devices, limits and formats.
    Info,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("vkvol: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    let desc = DeviceDesc {
        validation: cli.validate,
        name: cli.device.clone(),
    };
    match cli.command {
        Command::Render {
            scene,
            out,
            reference,
            repeat,
            width,
            height,
            save_scene,
        } => {
            let mut scene = match &scene {
                Some(path) => Scene::load(path)?,
                None => Scene::builtin_default(),
            };
            if let Some(w) = width {
                scene.camera.width = w;
            }
            if let Some(h) = height {
                scene.camera.height = h;
            }
            scene.validate()?;
            if let Some(path) = save_scene {
                std::fs::write(&path, scene.to_json())
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            let volume = vkvol::load_scene_volume(&scene)?;
            if reference {
                let frame = vkvol::reference::render(&scene, &volume);
                frame.save_png(&out, true)?;
                println!("wrote {} (CPU reference)", out.display());
                return Ok(());
            }
            let device = Device::new(&desc)?;
            let mut renderer = Renderer::new(&device)?;
            renderer.upload_volume(&volume)?;
            let rendered = renderer.render(&scene, OutputFormat::Rgba8)?;
            rendered.frame.save_png(&out, true)?;
            println!(
                "wrote {} ({}x{}, {:.3} ms on {}, {} samples)",
                out.display(),
                scene.camera.width,
                scene.camera.height,
                rendered.gpu_ms,
                device.info.name,
                rendered.samples
            );
            if let Some(n) = repeat {
                if n == 0 {
                    bail!("--repeat must be at least 1");
                }
                let pass = Pass::for_mode(scene.render.mode)?;
                let timing = renderer.time_pass(&scene, pass, 3, n)?;
                println!(
                    "gpu_ms_median={:.4} samples={}",
                    timing.median_ms(),
                    timing.samples
                );
            }
            check_validation(&device)?;
        }
        Command::Info => {
            for (name, kind, api) in vkvol::vk::list_devices()? {
                println!("device: {name} ({kind}, Vulkan {api})");
            }
            let device = Device::new(&desc)?;
            let i = &device.info;
            println!("chosen: {} [{}], driver {}", i.name, i.kind, i.driver);
            println!(
                "limits: maxImageDimension3D={} maxImageDimension2D={} timestampPeriod={}ns timestampValidBits={} deviceLocal={} MiB",
                i.max_image_dimension_3d,
                i.max_image_dimension_2d,
                i.timestamp_period,
                i.timestamp_valid_bits,
                i.device_local_bytes >> 20
            );
            for (format, name) in [
                (vkvol::vk::raw::Format::R8_UNORM, "R8_UNORM"),
                (vkvol::vk::raw::Format::R16_UNORM, "R16_UNORM"),
                (vkvol::vk::raw::Format::R32_SFLOAT, "R32_SFLOAT"),
                (vkvol::vk::raw::Format::R32G32B32A32_SFLOAT, "R32G32B32A32_SFLOAT"),
                (vkvol::vk::raw::Format::R8G8B8A8_UNORM, "R8G8B8A8_UNORM"),
            ] {
                println!("format {name}: {:?}", device.format_features(format));
            }
            check_validation(&device)?;
        }
    }
    Ok(())
}

fn check_validation(device: &Device) -> Result<()> {
    let messages = device.validation_log().take();
    if messages.is_empty() {
        return Ok(());
    }
    for m in &messages {
        eprintln!("validation: {m}");
    }
    bail!("the validation layer reported {} message(s)", messages.len())
}
