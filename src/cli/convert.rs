//! `vkvol convert IN OUT`: reads any supported volume (with the same load options as `info`)
//! and writes it as NRRD, raw (with a QVis `.dat` header), NIfTI-1 or MetaImage, chosen by
//! OUT's extension.

use std::path::PathBuf;

use anyhow::{Context, Result};

use vkvol::volume::formats::{self, Endian};
use vkvol::volume::{Voxels, stats};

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
}

/// Runs `vkvol convert`.
pub fn run(args: Args) -> Result<()> {
    let options = args.load.to_options()?;
    let volume = formats::load(&args.input, &options)?;
    let endian = if args.big_endian {
        Endian::Big
    } else {
        Endian::Little
    };
    formats::save_with(&volume, &args.output, endian)
        .with_context(|| format!("writing {}", args.output.display()))?;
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
