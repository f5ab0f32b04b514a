//! The `vkvol` command line. Each subcommand lives in `cli/`; errors print one line and exit
//! non-zero (no panics, no backtraces for user mistakes).

mod cli;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// A volume renderer on raw Vulkan.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(flatten)]
    gpu: cli::GpuArgs,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene to a PNG (no scene: the built-in default scene).
    Render(cli::render::Args),
    /// Devices, limits and formats; with a volume, facts about the volume.
    Info(cli::info::Args),
    /// Time the passes: ms per frame, samples per second, the sampling ceiling.
    Bench(cli::bench::Args),
    /// Convert a volume to NRRD, raw (+ .dat), NIfTI-1 or MetaImage by OUT's extension.
    Convert(cli::convert::Args),
    /// OME-Zarr read throughput (MB/s decoded, bricks/s) from a folder and a loopback server.
    ZarrBench(cli::zarr_bench::Args),
    /// Open a window on a scene or volume, with controls (needs a display; headless under
    /// `xvfb-run`).
    View(cli::view::Args),
    /// Step-length study: methods against a ground truth over log-spaced steps.
    Study(cli::study::Args),
    /// The test suite on a bare machine (`cargo suite`): installs what the tests need where
    /// it can, else says what to install; then `cargo test --release` under Xvfb.
    #[command(hide = true)]
    Suite(cli::suite::Args),
}

fn main() -> ExitCode {
    // `vkvol info X | head` closes our stdout early: end quietly, as other command-line tools
    // do, instead of panicking in `println!` on the broken pipe.
    // SAFETY: called first in main, before any thread exists; SIG_DFL is a valid handler.
    #[cfg(unix)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Render(args) => cli::render::run(&cli.gpu, args),
        Command::Info(args) => cli::info::run(&cli.gpu, args),
        Command::Bench(args) => cli::bench::run(&cli.gpu, args),
        Command::Convert(args) => cli::convert::run(args),
        Command::ZarrBench(args) => cli::zarr_bench::run(args),
        Command::View(args) => cli::view::run(&cli.gpu, args),
        Command::Study(args) => cli::study::run(&cli.gpu, args),
        Command::Suite(args) => cli::suite::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("vkvol: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
