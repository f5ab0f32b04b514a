//! PNG slice atlases: a volume's z-slices laid out as a grid of tiles in one image, as the lab
//! framework and WebGL ray casters store them (`teapot_16_16.png`, `brain_16_16.png`).
//!
//! - Grid: `C` columns by `R` rows from the name suffix `_C_R` or `_CxR`
//!   (`teapot_16_16.png`), else [`LoadOptions::atlas_grid`]; a PNG with neither is one slice.
//!   The image size must be a multiple of the grid.
//! - Slice `z` is the tile in column `z mod C`, row `z div C`, counted from the top-left.
//! - Orientation: **no flip**. Image row `r` of a tile is `y = r`, column `c` is `x = c`, so the
//!   voxels are in exactly the order of the raw file the atlas was cut from (row-major, the first
//!   image row first), and the top of a tile is `y = 0`. A viewer that shows `+y` up therefore
//!   shows the tile upside down, as the lab's and WebGL's texture lookups do (they also treat
//!   the first image row as `t = 0`).
//! - Slices: trailing all-zero tiles are dropped (leading ones are kept: they are part of the
//!   volume), unless [`LoadOptions::atlas_slices`] says how many.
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
    let [cols, rows] = options
        .atlas_grid
        .or_else(|| grid_from_name(path))
        .unwrap_or([1, 1]);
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
    let slices = match options.atlas_slices {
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
    let info = SourceInfo {
        format: format!("PNG atlas {cols}x{rows} ({channel_name} channel)"),
        source_type,
        value_range,
        credits: Vec::new(),
    };
    Volume::new(&path.display().to_string(), dims, [1.0; 3], voxels, info)
        .map_err(|e| rename(e, path))
}

/// The grid from a `_C_R` or `_CxR` name suffix.
fn grid_from_name(path: &Path) -> Option<[u32; 2]> {
    let stem = path.file_stem()?.to_string_lossy().to_string();
    let parse = |a: &str, b: &str| Some([a.parse().ok()?, b.parse().ok()?]);
    let (rest, last) = stem.rsplit_once('_')?;
    if let Some((c, r)) = last.split_once('x') {
        return parse(c, r);
    }
    let (_, cols) = rest.rsplit_once('_')?;
    parse(cols, last)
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
    }

    #[test]
    fn alpha_wins_over_a_binary_mask() {
        let s = Samples::U8(vec![0, 5, 255, 7, 255, 9, 0, 0]);
        assert_eq!(detect_channel(&s, 2, true), 1);
        let s = Samples::U8(vec![1, 255, 2, 255, 3, 255]);
        assert_eq!(detect_channel(&s, 2, true), 0);
    }
}
