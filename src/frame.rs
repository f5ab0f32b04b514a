//! Float RGBA images: what every renderer returns, with PNG output and image comparison.
//!
//! A [`Frame`] holds linear values in [0, 1] (no sRGB anywhere, SPEC §4); PNG bytes are
//! `round(255 * value)`. [`compare`] gives the figures tests and studies judge images by.

use std::path::Path;

use crate::error::{Error, Result};

/// A float RGBA image, rows top to bottom.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height` RGBA values, row-major from the top-left.
    pub pixels: Vec<[f32; 4]>,
}

impl Frame {
    /// A frame filled with `value`.
    pub fn filled(width: u32, height: u32, value: [f32; 4]) -> Frame {
        Frame {
            width,
            height,
            pixels: vec![value; width as usize * height as usize],
        }
    }

    /// The pixel at `(x, y)`.
    pub fn at(&self, x: u32, y: u32) -> [f32; 4] {
        self.pixels[(y * self.width + x) as usize]
    }

    /// 8-bit RGBA bytes, `round(255 * clamp(v, 0, 1))`.
    pub fn to_rgba8(&self) -> Vec<u8> {
        self.pixels
            .iter()
            .flat_map(|p| p.map(|v| (255.0 * v.clamp(0.0, 1.0)).round() as u8))
            .collect()
    }

    /// Builds a frame from 8-bit RGBA bytes (`v / 255`).
    pub fn from_rgba8(width: u32, height: u32, bytes: &[u8]) -> Frame {
        Frame {
            width,
            height,
            pixels: bytes
                .chunks_exact(4)
                .map(|p| std::array::from_fn(|c| f32::from(p[c]) / 255.0))
                .collect(),
        }
    }

    /// Writes the frame as an 8-bit RGBA PNG. With `opaque`, alpha is written as 255 so viewers
    /// show the composited colour (which already contains the background).
    ///
    /// # Errors
    /// [`Error::Image`] when the file cannot be written.
    pub fn save_png(&self, path: &Path, opaque: bool) -> Result<()> {
        let mut bytes = self.to_rgba8();
        if opaque {
            bytes.iter_mut().skip(3).step_by(4).for_each(|a| *a = 255);
        }
        image::save_buffer(
            path,
            &bytes,
            self.width,
            self.height,
            image::ColorType::Rgba8,
        )
        .map_err(|e| Error::Image {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })
    }

    /// Reads an 8-bit PNG as a frame.
    ///
    /// # Errors
    /// [`Error::Image`] when the file cannot be decoded.
    pub fn load_png(path: &Path) -> Result<Frame> {
        let img = image::open(path).map_err(|e| Error::Image {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        let rgba = img.to_rgba8();
        Ok(Frame::from_rgba8(
            rgba.width(),
            rgba.height(),
            rgba.as_raw(),
        ))
    }

    /// Number of pixel channels that are NaN or infinite.
    pub fn non_finite_count(&self) -> usize {
        self.pixels
            .iter()
            .flatten()
            .filter(|v| !v.is_finite())
            .count()
    }
}

/// How two frames differ, over RGB (alpha separately).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Diff {
    /// Largest absolute channel difference (RGB).
    pub max_abs: f64,
    /// Root mean square of the RGB channel differences.
    pub rmse: f64,
    /// Largest absolute alpha difference.
    pub max_alpha: f64,
    /// Pixels whose largest RGB difference exceeds the `outlier` level given to [`compare`].
    pub outliers: usize,
    /// Pixels compared.
    pub pixels: usize,
    /// The 99th percentile of the pixels' largest RGB difference.
    pub p99: f64,
}

impl Diff {
    /// Outliers as a fraction of the pixels.
    pub fn outlier_fraction(&self) -> f64 {
        self.outliers as f64 / self.pixels.max(1) as f64
    }
}

impl std::fmt::Display for Diff {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "max_abs={:.5} rmse={:.6} p99={:.5} max_alpha={:.5} outliers={}/{} ({:.3}%)",
            self.max_abs,
            self.rmse,
            self.p99,
            self.max_alpha,
            self.outliers,
            self.pixels,
            100.0 * self.outlier_fraction()
        )
    }
}

/// Compares two frames of the same size; a pixel whose largest RGB difference exceeds `outlier`
/// counts as an outlier. Returns `None` when the sizes differ.
pub fn compare(a: &Frame, b: &Frame, outlier: f64) -> Option<Diff> {
    if (a.width, a.height) != (b.width, b.height) {
        return None;
    }
    let mut d = Diff {
        pixels: a.pixels.len(),
        ..Diff::default()
    };
    let mut sum_sq = 0.0;
    let mut worst_per_pixel = Vec::with_capacity(a.pixels.len());
    for (p, q) in a.pixels.iter().zip(&b.pixels) {
        let mut worst: f64 = 0.0;
        for c in 0..3 {
            let e = (f64::from(p[c]) - f64::from(q[c])).abs();
            // A NaN on either side is the worst possible difference.
            let e = if e.is_nan() { f64::INFINITY } else { e };
            worst = worst.max(e);
            sum_sq += e * e;
        }
        d.max_abs = d.max_abs.max(worst);
        worst_per_pixel.push(worst);
        d.max_alpha = d.max_alpha.max((f64::from(p[3]) - f64::from(q[3])).abs());
        if worst > outlier {
            d.outliers += 1;
        }
    }
    d.rmse = (sum_sq / (3 * d.pixels.max(1)) as f64).sqrt();
    worst_per_pixel.sort_by(f64::total_cmp);
    let rank = (0.99 * worst_per_pixel.len() as f64).ceil() as usize;
    d.p99 = worst_per_pixel
        .get(rank.saturating_sub(1))
        .copied()
        .unwrap_or(0.0);
    Some(d)
}

/// The absolute RGB difference of two frames scaled by `gain`, opaque, for looking at.
pub fn difference_image(a: &Frame, b: &Frame, gain: f32) -> Frame {
    Frame {
        width: a.width,
        height: a.height,
        pixels: a
            .pixels
            .iter()
            .zip(&b.pixels)
            .map(|(p, q)| {
                let e = |c: usize| ((p[c] - q[c]).abs() * gain).min(1.0);
                [e(0), e(1), e(2), 1.0]
            })
            .collect(),
    }
}

/// A running sum of frames (f64) and its mean.
#[derive(Default)]
pub struct Accumulation {
    sum: Vec<[f64; 4]>,
    size: (u32, u32),
    count: u32,
}

impl Accumulation {
    /// Adds one frame (the first fixes the size; a frame of another size restarts the sum).
    pub fn add(&mut self, frame: &Frame) {
        if self.size != (frame.width, frame.height) || self.sum.len() != frame.pixels.len() {
            self.sum = vec![[0.0; 4]; frame.pixels.len()];
            self.size = (frame.width, frame.height);
            self.count = 0;
        }
        for (s, p) in self.sum.iter_mut().zip(&frame.pixels) {
            for c in 0..4 {
                s[c] += f64::from(p[c]);
            }
        }
        self.count += 1;
    }

    /// Frames added.
    pub fn count(&self) -> u32 {
        self.count
    }

    /// The mean frame so far.
    pub fn mean(&self) -> Frame {
        let n = f64::from(self.count.max(1));
        Frame {
            width: self.size.0,
            height: self.size.1,
            pixels: self.sum.iter().map(|s| s.map(|v| (v / n) as f32)).collect(),
        }
    }

    /// The mean's largest change, in output levels (`255 |a - b|` over the colour channels),
    /// from `before` to now: the viewer stops refining when it is under half a level.
    pub fn change_from(&self, before: &Frame) -> f64 {
        let now = self.mean();
        now.pixels
            .iter()
            .zip(&before.pixels)
            .flat_map(|(a, b)| (0..3).map(move |c| (f64::from(a[c]) - f64::from(b[c])).abs()))
            .fold(0.0, f64::max)
            * 255.0
    }
}
