//! `vkvol convert IN OUT`: reads any supported volume (with the same load options as `info`),
//! or the volume a scene file names (a file or an analytic field), and writes it as NRRD, raw (with a QVis `.dat` header), NIfTI-1 or MetaImage, chosen by
//! OUT's extension, or OME-Zarr (`.zarr`, `.ome.zarr`: [`vkvol::volume::zarr::writer`]).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use std::sync::Arc;
use std::time::Instant;

use vkvol::volume::bricks::{BrickSource, MemorySource};
use vkvol::volume::formats::{self, Endian};
use vkvol::volume::zarr::blosc::{self, Shuffle};
use vkvol::volume::zarr::metadata::Compressor;
use vkvol::volume::zarr::{raw_slabs, writer};
use vkvol::volume::{SourceType, Volume, Voxels, stats};

use super::{LoadArgs, progress};

/// Arguments of `vkvol convert`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The volume to read (any supported format), or a scene file (`.json`): its volume, a
    /// file or a `synthetic` field (streamed into OME-Zarr box by box at any size).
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
    /// OME-Zarr output: the chunk side (default 64).
    #[arg(long, value_name = "N")]
    chunks: Option<u32>,
    /// OME-Zarr output: the shard side, 0 for none (default 256; Zarr v2 has none).
    #[arg(long, value_name = "N")]
    shard: Option<u32>,
    /// OME-Zarr output: `zstd` (default), `zstd:LEVEL`, `gzip`, `zlib` (v2 only), `blosc`
    /// (`blosc:lz4`, `blosc:zstd`, `blosc:zlib`, each with `:LEVEL`) or `none`.
    #[arg(long, value_name = "NAME")]
    codec: Option<String>,
    /// OME-Zarr output with `--codec blosc...`: the shuffle, `byte` (default), `bit` or `none`.
    #[arg(long, value_name = "byte|bit|none")]
    shuffle: Option<String>,
    /// OME-Zarr output: at most N levels (default: down to SPEC §8's coarsest).
    #[arg(long, value_name = "N")]
    levels: Option<usize>,
    /// OME-Zarr output: 3 (OME-Zarr 0.5, default) or 2 (0.4).
    #[arg(long, value_name = "2|3", default_value_t = 3)]
    zarr: u8,
}

fn is_zarr(out: &Path) -> bool {
    let name = out.to_string_lossy().to_lowercase();
    name.trim_end_matches('/').ends_with(".zarr")
}

/// The writer options the flags ask for.
fn zarr_options(args: &Args) -> Result<writer::WriteOptions> {
    let codec = match args.codec.as_deref().unwrap_or("zstd") {
        "none" => None,
        c if c == "blosc" || c.starts_with("blosc:") => Some(blosc_codec(c, args)?),
        c => {
            let (name, level) = c.split_once(':').unwrap_or((c, ""));
            let level: Option<i32> = if level.is_empty() {
                None
            } else {
                Some(
                    level
                        .parse()
                        .with_context(|| format!("--codec {c}: bad level"))?,
                )
            };
            Some(match name {
                "zstd" => Compressor::Zstd(level.unwrap_or(3)),
                "gzip" => Compressor::Gzip(level.unwrap_or(5).clamp(0, 9) as u32),
                "zlib" => Compressor::Zlib(level.unwrap_or(5).clamp(0, 9) as u32),
                _ => bail!("--codec {c}: use zstd, gzip, zlib, blosc or none"),
            })
        }
    };
    if args.shuffle.is_some() && !matches!(codec, Some(Compressor::Blosc(_))) {
        bail!("--shuffle: only with --codec blosc");
    }
    let shard = match (args.shard, args.zarr) {
        (Some(0), _) | (None, 2) => None,
        (Some(s), _) => Some(s),
        (None, _) => Some(256),
    };
    let chunk = args.chunks.unwrap_or(64);
    Ok(writer::WriteOptions {
        zarr: args.zarr,
        chunk,
        shard: shard.map(|s| s.max(chunk)),
        codec,
        levels: args.levels,
    })
}

/// `--codec blosc[:CNAME[:LEVEL]]` with `--shuffle` (lz4, level 5, byte shuffle by default).
fn blosc_codec(c: &str, args: &Args) -> Result<Compressor> {
    let mut parts = c.split(':').skip(1);
    let cname = parts.next().unwrap_or("lz4");
    if !matches!(cname, "lz4" | "zstd" | "zlib") {
        bail!("--codec {c}: blosc:lz4, blosc:zstd or blosc:zlib");
    }
    let clevel = match parts.next() {
        None => 5,
        Some(l) => l
            .parse::<i32>()
            .ok()
            .filter(|l| (0..=9).contains(l))
            .with_context(|| format!("--codec {c}: a level from 0 to 9"))?,
    };
    if parts.next().is_some() {
        bail!("--codec {c}: blosc[:CNAME[:LEVEL]]");
    }
    let shuffle = match args.shuffle.as_deref().unwrap_or("byte") {
        "byte" => Shuffle::Byte,
        "bit" => Shuffle::Bit,
        "none" => Shuffle::None,
        other => bail!("--shuffle {other}: byte, bit or none"),
    };
    Ok(Compressor::Blosc(blosc::Settings {
        cname: cname.to_string(),
        clevel,
        shuffle,
    }))
}

/// `vkvol convert IN out.ome.zarr`: a raw u8/u16 file streams by slabs, every other input is
/// loaded whole and written from memory.
fn convert_to_zarr(args: &Args) -> Result<()> {
    let options = args.load.to_options()?;
    let zopts = zarr_options(args)?;
    zopts.check(&args.output)?;
    if args.output.exists() {
        if !args.force {
            bail!(
                "{} already exists: pass --force to overwrite",
                args.output.display()
            );
        }
    } else {
        vkvol::output::check_writable(&args.output)?;
    }
    let streamed = match (formats::sniff_format(&args.input), options.dims) {
        (formats::Format::Raw, Some(dims)) if options.downsample <= 1 => {
            raw_slabs::raw_slab_source(
                &args.input,
                dims,
                options.source_type.unwrap_or(SourceType::U8),
                options.endian.unwrap_or_default(),
                options.header_skip,
                options.spacing.unwrap_or([1.0; 3]),
            )?
        }
        _ => None,
    };
    let source: Arc<dyn BrickSource> = match (streamed, scene_input(args)?) {
        (Some(s), _) => Arc::new(s),
        (None, Some(scene)) if scene.volume.synthetic.is_some() => {
            vkvol::open::open_paged_source(&scene, SCAN_BUDGET)?.source
        }
        (None, scene) => Arc::new(MemorySource::new(
            args.input.display().to_string(),
            Arc::new(load_whole(args, scene.as_ref())?),
        )),
    };
    let mut bar = progress(Instant::now());
    let what = format!("writing {}", args.output.display());
    writer::write(source.as_ref(), &args.output, &zopts, &mut |f| {
        bar((f * 1000.0).round() as usize, 1000, &what)
    })?;
    let [nx, ny, nz] = source.levels()[0];
    println!(
        "wrote {}: OME-Zarr {} ({}), {nx}x{ny}x{nz} {}-bit voxels (from {} {}), spacing {} {} {}",
        args.output.display(),
        if zopts.zarr == 3 { "0.5" } else { "0.4" },
        match zopts.shard {
            Some(s) => format!("{0}³ chunks in {s}³ shards", zopts.chunk),
            None => format!("{}³ chunks", zopts.chunk),
        },
        source.precision().bytes() * 8,
        source.info().format,
        source.info().source_type.name(),
        source.spacing()[0],
        source.spacing()[1],
        source.spacing()[2]
    );
    Ok(())
}

/// The memory a streamed source may use for its one value-range scan (signed or float files).
const SCAN_BUDGET: u64 = 1 << 30;

/// The scene IN is, when it is one (a `.json` file, or text starting with `{`).
fn scene_input(args: &Args) -> Result<Option<vkvol::scene::Scene>> {
    if args.input.is_dir() || !vkvol::open::is_scene_file(&args.input) {
        return Ok(None);
    }
    Ok(Some(super::load_scene(&args.input)?))
}

/// IN's volume, whole: the file, or the volume its scene names.
fn load_whole(args: &Args, scene: Option<&vkvol::scene::Scene>) -> Result<Volume> {
    Ok(match scene {
        Some(scene) => vkvol::load_scene_volume(scene)?,
        None => formats::load(&args.input, &args.load.to_options()?)?,
    })
}

/// Runs `vkvol convert`.
pub fn run(args: Args) -> Result<()> {
    args.load.to_options()?;
    if !args.input.exists() {
        bail!("{}: no such file", args.input.display());
    }
    if is_zarr(&args.output) {
        return convert_to_zarr(&args);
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
    let volume = load_whole(&args, scene_input(&args)?.as_ref())?;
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
            "{}: unknown output format: use .nrrd, .nhdr, .raw, .nii, .nii.gz, .mha, .mhd or .ome.zarr",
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
