//! `vkvol convert IN OUT`: reads any supported volume (with the same load options as `info`)
//! and writes it as NRRD, raw (with a QVis `.dat` header), NIfTI-1 or MetaImage, chosen by
//! OUT's extension.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use vkvol::volume::formats::{self, Endian};
use vkvol::volume::{Volume, Voxels, stats};

use super::LoadArgs;

/// Arguments of `vkvol convert`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The volume to read (any supported format).
    input: PathBuf,
    /// The file to write: `.nrrd`, `.nhdr` (+ `.raw`), `.raw` (+ `.dat`), `.nii`, `.nii.gz`,
    /// `.mha` or `.mhd` (+ `.raw`).
    output: PathBuf,
    #[command(flatten)]
    load: LoadArgs,
    /// Write 16-bit voxels big-endian (default little-endian).
    #[arg(long)]
    big_endian: bool,
    /// Overwrite OUT (and its companion file) when they exist.
    #[arg(long)]
    force: bool,
}

/// Runs `vkvol convert`.
pub fn run(args: Args) -> Result<()> {
    let options = args.load.to_options()?;
    if !args.input.exists() {
        bail!("{}: no such file", args.input.display());
    }
    // Before the (possibly long) load: a known format, a folder that takes files, and no
    // file overwritten unasked (a `.raw` target can be another volume's data file).
    check_format(&args.output)?;
    vkvol::output::check_writable(&args.output)?;
    let targets = written_files(&args.output);
    let existing: Vec<String> = targets
        .iter()
        .filter(|p| p.exists())
        .map(|p| p.display().to_string())
        .collect();
    if !existing.is_empty() && !args.force {
        bail!(
            "{} already exist{}: pass --force to overwrite",
            existing.join(" and "),
            if existing.len() == 1 { "s" } else { "" }
        );
    }
    let volume = formats::load(&args.input, &options)?;
    let endian = if args.big_endian {
        Endian::Big
    } else {
        Endian::Little
    };
    save_atomically(&volume, &args.output, endian, &targets)?;
    let [nx, ny, nz] = volume.dims;
    let bits = match volume.voxels {
        Voxels::U8(_) => 8,
        Voxels::U16(_) => 16,
    };
    let written: Vec<String> = written_files(&args.output)
        .into_iter()
        .filter_map(|p| {
            let len = std::fs::metadata(&p).ok()?.len();
            Some(format!("{} ({len} bytes)", p.display()))
        })
        .collect();
    println!(
        "wrote {}: {nx}x{ny}x{nz} {bits}-bit voxels (from {} {}), spacing {} {} {}",
        written.join(", "),
        volume.info.format,
        volume.info.source_type.name(),
        volume.spacing[0],
        volume.spacing[1],
        volume.spacing[2]
    );
    println!(
        "sha256 of the voxels: {}",
        stats::hex(&stats::sha256(&volume.voxels))
    );
    Ok(())
}

/// Fails unless `out`'s extension is one [`formats::save_with`] writes.
fn check_format(out: &Path) -> Result<()> {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    let known = [".nrrd", ".nhdr", ".raw", ".nii", ".nii.gz", ".mha", ".mhd"];
    if !known.iter().any(|e| name.ends_with(e)) {
        bail!(
            "{}: unknown output format: use .nrrd, .nhdr, .raw, .nii, .nii.gz, .mha or .mhd",
            out.display()
        );
    }
    Ok(())
}

/// Writes the volume into a temporary folder beside `out` (with the same file names, so a
/// header names its data file correctly), then renames every file into place: a failed
/// write leaves nothing behind.
fn save_atomically(volume: &Volume, out: &Path, endian: Endian, targets: &[PathBuf]) -> Result<()> {
    let dir = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let tmp = dir.join(format!(".vkvol-convert-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    let result = (|| -> Result<()> {
        let name = out.file_name().context("OUT has no file name")?;
        formats::save_with(volume, &tmp.join(name), endian)?;
        for target in targets {
            let Some(file) = target.file_name() else {
                continue;
            };
            let written = tmp.join(file);
            if written.exists() {
                std::fs::rename(&written, target)
                    .with_context(|| format!("writing {}", target.display()))?;
            }
        }
        Ok(())
    })();
    let _ = std::fs::remove_dir_all(&tmp);
    result
}

/// The files a save to `out` produces: `out` and, for the split formats, its companion.
fn written_files(out: &std::path::Path) -> Vec<PathBuf> {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    let mut files = vec![out.to_path_buf()];
    if name.ends_with(".raw") {
        files.push(out.with_extension("dat"));
    } else if name.ends_with(".nhdr") || name.ends_with(".mhd") {
        files.push(out.with_extension("raw"));
    }
    files
}
