//! Image error metrics on float frames: RMSE, PSNR, max error, SSIM, non-finite count.
//!
//! All metrics compare RGB (alpha is not shown on screen: the output rule already composited the
//! background). A NaN or infinity in either image is counted, and makes RMSE, PSNR and max error
//! infinite / zero so that no average hides it.

use crate::frame::Frame;

/// The figures a study records for one image against its ground truth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Metrics {
    /// Root mean square error over RGB.
    pub rmse: f64,
    /// Peak signal-to-noise ratio in dB for a peak of 1 (infinite for identical images).
    pub psnr: f64,
    /// Largest absolute RGB difference.
    pub max_err: f64,
    /// Mean structural similarity over 8x8 windows of the luminance (1 for identical images).
    pub ssim: f64,
    /// Non-finite channels in the image under test.
    pub nan_count: usize,
}

/// Compares `image` against `truth` (same size).
///
/// # Panics
/// Never on values; a size mismatch gives metrics of an infinitely bad image.
pub fn measure(image: &Frame, truth: &Frame) -> Metrics {
    let nan_count = image.non_finite_count();
    if (image.width, image.height) != (truth.width, truth.height) || nan_count > 0 {
        return Metrics {
            rmse: f64::INFINITY,
            psnr: 0.0,
            max_err: f64::INFINITY,
            ssim: 0.0,
            nan_count,
        };
    }
    let mut sum_sq = 0.0;
    let mut max_err: f64 = 0.0;
    for (p, q) in image.pixels.iter().zip(&truth.pixels) {
        for c in 0..3 {
            let e = f64::from(p[c]) - f64::from(q[c]);
            sum_sq += e * e;
            max_err = max_err.max(e.abs());
        }
    }
    let rmse = (sum_sq / (3 * image.pixels.len().max(1)) as f64).sqrt();
    Metrics {
        rmse,
        psnr: psnr(rmse),
        max_err,
        ssim: ssim(image, truth),
        nan_count,
    }
}

/// PSNR in dB for peak 1: `20 log10(1 / rmse)`, infinite when `rmse` is 0.
pub fn psnr(rmse: f64) -> f64 {
    if rmse == 0.0 {
        f64::INFINITY
    } else {
        -20.0 * rmse.log10()
    }
}

fn luminance(p: [f32; 4]) -> f64 {
    // Rec. 709 weights on linear values: the frames are linear (no sRGB anywhere).
    0.2126 * f64::from(p[0]) + 0.7152 * f64::from(p[1]) + 0.0722 * f64::from(p[2])
}

/// Mean SSIM (Wang et al. 2004) over non-overlapping 8x8 luminance windows, with the usual
/// constants for a dynamic range of 1 (`C1 = 0.01^2`, `C2 = 0.03^2`).
pub fn ssim(a: &Frame, b: &Frame) -> f64 {
    const WINDOW: u32 = 8;
    const C1: f64 = 0.01 * 0.01;
    const C2: f64 = 0.03 * 0.03;
    let (w, h) = (a.width.min(b.width), a.height.min(b.height));
    let mut total = 0.0;
    let mut windows = 0usize;
    for y0 in (0..h).step_by(WINDOW as usize) {
        for x0 in (0..w).step_by(WINDOW as usize) {
            let (mut sa, mut sb, mut saa, mut sbb, mut sab, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
            for y in y0..(y0 + WINDOW).min(h) {
                for x in x0..(x0 + WINDOW).min(w) {
                    let (p, q) = (luminance(a.at(x, y)), luminance(b.at(x, y)));
                    sa += p;
                    sb += q;
                    saa += p * p;
                    sbb += q * q;
                    sab += p * q;
                    n += 1.0;
                }
            }
            let (ma, mb) = (sa / n, sb / n);
            let va = (saa / n - ma * ma).max(0.0);
            let vb = (sbb / n - mb * mb).max(0.0);
            let cov = sab / n - ma * mb;
            total += ((2.0 * ma * mb + C1) * (2.0 * cov + C2))
                / ((ma * ma + mb * mb + C1) * (va + vb + C2));
            windows += 1;
        }
    }
    if windows == 0 {
        1.0
    } else {
        total / windows as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient(w: u32, h: u32, offset: f32) -> Frame {
        let mut f = Frame::filled(w, h, [0.0; 4]);
        for y in 0..h {
            for x in 0..w {
                let v = (x + y) as f32 / (w + h) as f32 * 0.8 + offset;
                f.pixels[(y * w + x) as usize] = [v, v * 0.5, 1.0 - v, 1.0];
            }
        }
        f
    }

    #[test]
    fn identical_images_are_perfect() {
        let a = gradient(32, 24, 0.0);
        let m = measure(&a, &a);
        assert_eq!((m.rmse, m.max_err, m.nan_count), (0.0, 0.0, 0));
        assert!(m.psnr.is_infinite());
        assert!((m.ssim - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_constant_offset_gives_its_size() {
        let a = gradient(32, 24, 0.0);
        let b = gradient(32, 24, 0.1);
        let m = measure(&b, &a);
        // R and G shift by 0.1 and 0.05, B by -0.1: RMSE = sqrt((0.01 + 0.0025 + 0.01) / 3).
        let expect = ((0.01 + 0.0025 + 0.01) / 3.0f64).sqrt();
        assert!((m.rmse - expect).abs() < 1e-6, "{} vs {expect}", m.rmse);
        assert!((m.psnr - (-20.0 * expect.log10())).abs() < 1e-4);
        assert!((m.max_err - 0.1).abs() < 1e-6);
        // Structure is kept, means shift: SSIM stays high but below 1.
        assert!(m.ssim < 1.0 && m.ssim > 0.5, "{}", m.ssim);
    }

    #[test]
    fn a_nan_is_counted_and_poisons_the_figures() {
        let a = gradient(16, 16, 0.0);
        let mut b = a.clone();
        b.pixels[17][1] = f32::NAN;
        let m = measure(&b, &a);
        assert_eq!(m.nan_count, 1);
        assert!(m.rmse.is_infinite() && m.psnr == 0.0);
    }

    #[test]
    fn noise_lowers_ssim() {
        let a = gradient(32, 32, 0.0);
        let mut b = a.clone();
        for (i, p) in b.pixels.iter_mut().enumerate() {
            let n = if i % 2 == 0 { 0.2 } else { -0.2 };
            p[0] += n;
            p[1] += n;
            p[2] += n;
        }
        assert!(ssim(&b, &a) < 0.5);
    }
}
