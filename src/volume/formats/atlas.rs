//! PNG slice atlases: a volume's z-slices laid out as a grid of tiles in one image, as the lab
//! framework and WebGL ray casters store them (`teapot_16_16.png`, `brain_16_16.png`).
//!
//! - Grid: `C` columns by `R` rows from [`LoadOptions::atlas_grid`], else the name suffix
//!   `_C_R`, `_CxR`, `_C_R_N` or `_CxR_N` (`teapot_16_16.png`, `teapot_16_16_178.png`). A PNG
//!   with neither is a plain 2D image: it loads as one slice, its format says
//!   [`PLAIN_PNG`], and rendering it as a volume is refused (`crate::open`). The image size
//!   must be a multiple of the grid.
//! - Slice `z` is the tile in column `z mod C`, row `z div C`, counted from the top-left.
//! - Orientation: **no flip**. Image row `r` of a tile is `y = r`, column `c` is `x = c`, so the
//!   voxels are in exactly the order of the raw file the atlas was cut from (row-major, the first
//!   image row first), and the top of a tile is `y = 0`. A viewer that shows `+y` up therefore
//!   shows the tile upside down, as the lab's and WebGL's texture lookups do (they also treat
//!   the first image row as `t = 0`).
//! - Slices, the first rule that applies:
//!   1. [`LoadOptions::atlas_slices`] (`--atlas-slices`, `volume.load.atlas_slices`);
//!   2. `N` from a `_C_R_N` name suffix;
//!   3. the table of known atlases, [`KNOWN_ATLASES`], by the SHA-256 of the file: the
//!      teapot atlas holds the published 256x256x178 volume, whose last two slices are empty
//!      but part of the data (the aspect ratio depends on them);
//!   4. otherwise trailing all-zero tiles are dropped (leading ones are kept: they are part of
//!      the volume). An atlas cannot say whether trailing empty tiles are data or padding, so
//!      an atlas with empty last slices needs rule 1, 2 or 3.
//! - Channel: [`LoadOptions::atlas_channel`], else the alpha channel when the colour or gray
//!   channels are only a binary mask (`brain_16_16.png`), else the channel with the most
//!   distinct values (the first on a tie: R for `R = G = B = A`).
//! - 8-bit PNGs give `U8` voxels, 16-bit PNGs `U16`. Spacing 1.

use std::io::Cursor;
use std::path::Path;

use image::ImageDecoder;
use image::codecs::png::PngDecoder;

use crate::error::{Error, Result};
use crate::volume::{SourceInfo, SourceType, Volume, Voxels, checked_voxel_count};

use super::LoadOptions;
use super::convert::rename;

/// The start of [`crate::volume::SourceInfo::format`] for a PNG with no atlas grid.
pub const PLAIN_PNG: &str = "PNG image";

/// Atlases whose slice count the tiles alone do not tell: (SHA-256 of the file, slices, what).
pub const KNOWN_ATLASES: &[(&str, u32, &str)] = &[(
    "88633e6538e6134c043cb9309a53f35edf42eeba6f84da6e091a8ac3d5982054",
    178,
    "teapot_16_16.png (ACG lab, lebarba/WebGLVolumeRendering): the Boston Teapot, 256x256x178",
)];

/// The slice count [`KNOWN_ATLASES`] gives for these file bytes.
fn known_slices(file: &[u8]) -> Option<u32> {
    use sha2::{Digest, Sha256};
    let digest = Sha256::digest(file);
    let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    KNOWN_ATLASES
        .iter()
        .find(|(sha, _, _)| *sha == hex)
        .map(|&(_, n, _)| n)
}

/// Loads a PNG slice atlas.
///
/// # Errors
/// [`Error::Volume`] for a PNG that does not decode, an image size that is not a multiple of
/// the grid, a channel or slice count out of range; [`Error::Io`] when the file cannot be read.
pub fn load(path: &Path, options: &LoadOptions) -> Result<Volume> {
    let file = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let png_error = |e: image::ImageError| Error::volume(path, format!("bad PNG: {e}"));
    let decoder = PngDecoder::new(Cursor::new(&file[..])).map_err(png_error)?;
    let (width, height) = decoder.dimensions();
    let named = name_suffix(path);
    let grid = options.atlas_grid.or(named.map(|(g, _)| g));
    let [cols, rows] = grid.unwrap_or([1, 1]);
    // Known atlases are recognized by content; only hashed when no other rule gives the count.
    let known = if options.atlas_slices.is_none() && named.and_then(|(_, n)| n).is_none() {
        known_slices(&file)
    } else {
        None
    };
    if cols == 0 || rows == 0 || width % cols != 0 || height % rows != 0 {
        return Err(Error::volume(
            path,
            format!("{width}x{height} image is not a multiple of the {cols}x{rows} tile grid"),
        ));
    }
    let (tile_w, tile_h) = (width / cols, height / rows);
    let tiles = u64::from(cols) * u64::from(rows);
    checked_voxel_count(&path.display().to_string(), [tile_w, tile_h, 1])
        .map_err(|e| rename(e, path))?;
    let image = image::DynamicImage::from_decoder(decoder).map_err(png_error)?;
    drop(file); // the decoded image is all we need now
    let channels = usize::from(image.color().channel_count());
    let has_alpha = image.color().has_alpha();
    // Samples widened to u16 only for 16-bit images: 8-bit ones stay bytes.
    let samples: Samples = match image {
        image::DynamicImage::ImageLuma8(i) => Samples::U8(i.into_raw()),
        image::DynamicImage::ImageLumaA8(i) => Samples::U8(i.into_raw()),
        image::DynamicImage::ImageRgb8(i) => Samples::U8(i.into_raw()),
        image::DynamicImage::ImageRgba8(i) => Samples::U8(i.into_raw()),
        image::DynamicImage::ImageLuma16(i) => Samples::U16(i.into_raw()),
        image::DynamicImage::ImageLumaA16(i) => Samples::U16(i.into_raw()),
        image::DynamicImage::ImageRgb16(i) => Samples::U16(i.into_raw()),
        image::DynamicImage::ImageRgba16(i) => Samples::U16(i.into_raw()),
        other => {
            return Err(Error::volume(
                path,
                format!("PNG colour type {:?} is not supported", other.color()),
            ));
        }
    };
    let channel = match options.atlas_channel {
        Some(c) if usize::from(c) < channels => usize::from(c),
        Some(c) => {
            return Err(Error::volume(
                path,
                format!("channel {c} does not exist: the PNG has {channels}"),
            ));
        }
        None => detect_channel(&samples, channels, has_alpha),
    };
    let layout = Layout {
        width: width as usize,
        channels,
        channel,
        cols: cols as usize,
        tile_w: tile_w as usize,
        tile_h: tile_h as usize,
    };
    let slices = match options
        .atlas_slices
        .or(named.and_then(|(_, n)| n))
        .or(known)
    {
        Some(n) if n >= 1 && u64::from(n) <= tiles => n,
        Some(n) => {
            return Err(Error::volume(
                path,
                format!("{n} slices do not fit a {cols}x{rows} grid"),
            ));
        }
        None => {
            // `tiles` fits u32: cols and rows are at most the image size.
            let last = (0..tiles as usize)
                .rev()
                .find(|&z| !samples.tile_is_zero(&layout, z));
            last.map_or(1, |z| z as u32 + 1)
        }
    };
    let dims = [tile_w, tile_h, slices];
    let (voxels, source_type) = match &samples {
        Samples::U8(s) => (
            Voxels::U8(layout.gather(s, slices as usize)),
            SourceType::U8,
        ),
        Samples::U16(s) => (
            Voxels::U16(layout.gather(s, slices as usize)),
            SourceType::U16,
        ),
    };
    let value_range = range(&voxels);
    let names: &[&str] = match channels {
        1 => &["gray"],
        2 => &["gray", "alpha"],
        _ => &["red", "green", "blue", "alpha"],
    };
    let channel_name = names.get(channel).copied().unwrap_or("?");
    let slices_from = if options.atlas_slices.is_some() {
        "as the load options say"
    } else if named.and_then(|(_, n)| n).is_some() {
        "from the name"
    } else if known.is_some() {
        "from the table of known atlases"
    } else {
        "up to the last non-empty tile"
    };
    let format = if grid.is_some() {
        format!("PNG atlas {cols}x{rows} ({channel_name} channel, {slices} slices {slices_from})")
    } else {
        format!(
            "{PLAIN_PNG}, not a slice atlas: no _C_R grid in the name ({channel_name} channel, \
             read as one slice)"
        )
    };
    let info = SourceInfo {
        format,
        source_type,
        value_range,
        credits: Vec::new(),
    };
    Volume::new(&path.display().to_string(), dims, [1.0; 3], voxels, info)
        .map_err(|e| rename(e, path))
}

/// The grid from a `_C_R` or `_CxR` name suffix.
#[cfg(test)]
fn grid_from_name(path: &Path) -> Option<[u32; 2]> {
    name_suffix(path).map(|(g, _)| g)
}

/// The grid and slice count from a `_C_R`, `_CxR`, `_C_R_N` or `_CxR_N` name suffix.
fn name_suffix(path: &Path) -> Option<([u32; 2], Option<u32>)> {
    let stem = path.file_stem()?.to_string_lossy().to_string();
    let parts: Vec<&str> = stem.split('_').skip(1).collect();
    let num = |s: &str| s.parse::<u32>().ok();
    let cxr = |s: &str| {
        let (c, r) = s.split_once('x')?;
        Some([num(c)?, num(r)?])
    };
    match parts.as_slice() {
        [.., c, r, n] if num(c).is_some() && num(r).is_some() && num(n).is_some() => {
            Some(([num(c)?, num(r)?], num(n)))
        }
        [.., g, n] if cxr(g).is_some() && num(n).is_some() => Some((cxr(g)?, num(n))),
        [.., c, r] if num(c).is_some() && num(r).is_some() => Some(([num(c)?, num(r)?], None)),
        [.., g] => cxr(g).map(|g| (g, None)),
        [] => None,
    }
}

/// Interleaved PNG samples.
enum Samples {
    U8(Vec<u8>),
    U16(Vec<u16>),
}

impl Samples {
    fn distinct(&self, channels: usize, channel: usize) -> usize {
        match self {
            Samples::U8(s) => {
                let mut seen = [false; 256];
                s.iter()
                    .skip(channel)
                    .step_by(channels)
                    .for_each(|&v| seen[v as usize] = true);
                seen.iter().filter(|&&b| b).count()
            }
            Samples::U16(s) => {
                let mut seen = vec![false; 65536];
                s.iter()
                    .skip(channel)
                    .step_by(channels)
                    .for_each(|&v| seen[v as usize] = true);
                seen.iter().filter(|&&b| b).count()
            }
        }
    }

    fn tile_is_zero(&self, layout: &Layout, z: usize) -> bool {
        match self {
            Samples::U8(s) => layout.tile_is_zero(s, z),
            Samples::U16(s) => layout.tile_is_zero(s, z),
        }
    }
}

/// The channel holding the data (see the module doc).
fn detect_channel(samples: &Samples, channels: usize, has_alpha: bool) -> usize {
    let counts: Vec<usize> = (0..channels)
        .map(|c| samples.distinct(channels, c))
        .collect();
    if has_alpha && counts[..channels - 1].iter().all(|&n| n <= 2) && counts[channels - 1] > 2 {
        return channels - 1;
    }
    let most = counts.iter().copied().max().unwrap_or(0);
    counts.iter().position(|&n| n == most).unwrap_or(0)
}

/// Where the tiles are in the interleaved image.
struct Layout {
    width: usize,
    channels: usize,
    channel: usize,
    cols: usize,
    tile_w: usize,
    tile_h: usize,
}

impl Layout {
    /// Index of the chosen channel of tile `z`'s pixel (x, y).
    fn index(&self, z: usize, x: usize, y: usize) -> usize {
        let (col, row) = (z % self.cols, z / self.cols);
        let px = col * self.tile_w + x;
        let py = row * self.tile_h + y;
        (py * self.width + px) * self.channels + self.channel
    }

    fn tile_is_zero<T: Copy + Default + PartialEq>(&self, s: &[T], z: usize) -> bool {
        (0..self.tile_h).all(|y| (0..self.tile_w).all(|x| s[self.index(z, x, y)] == T::default()))
    }

    fn gather<T: Copy>(&self, s: &[T], slices: usize) -> Vec<T> {
        let mut out = Vec::with_capacity(self.tile_w * self.tile_h * slices);
        for z in 0..slices {
            for y in 0..self.tile_h {
                out.extend((0..self.tile_w).map(|x| s[self.index(z, x, y)]));
            }
        }
        out
    }
}

/// Min and max of the voxels.
fn range(voxels: &Voxels) -> (f64, f64) {
    let (lo, hi) = match voxels {
        Voxels::U8(v) => v.iter().fold((u32::MAX, 0), |(lo, hi), &x| {
            (lo.min(u32::from(x)), hi.max(u32::from(x)))
        }),
        Voxels::U16(v) => v.iter().fold((u32::MAX, 0), |(lo, hi), &x| {
            (lo.min(u32::from(x)), hi.max(u32::from(x)))
        }),
    };
    (f64::from(lo), f64::from(hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_suffixes() {
        assert_eq!(
            grid_from_name(Path::new("teapot_16_16.png")),
            Some([16, 16])
        );
        assert_eq!(grid_from_name(Path::new("a/b_8x4.png")), Some([8, 4]));
        assert_eq!(grid_from_name(Path::new("blueNoise.png")), None);
        assert_eq!(
            name_suffix(Path::new("teapot_16_16_178.png")),
            Some(([16, 16], Some(178)))
        );
        assert_eq!(
            name_suffix(Path::new("t_16x16_178.png")),
            Some(([16, 16], Some(178)))
        );
        assert_eq!(name_suffix(Path::new("render.png")), None);
    }

    #[test]
    fn alpha_wins_over_a_binary_mask() {
        let s = Samples::U8(vec![0, 5, 255, 7, 255, 9, 0, 0]);
        assert_eq!(detect_channel(&s, 2, true), 1);
        let s = Samples::U8(vec![1, 255, 2, 255, 3, 255]);
        assert_eq!(detect_channel(&s, 2, true), 0);
    }
}
