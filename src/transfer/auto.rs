//! A transfer function made from a volume's histogram, for volumes opened without a scene or
//! preset: a colour ramp over the occupied value range above the background peak. No Vulkan.
//!
//! The rule, over a 256-bin histogram of the stored value range:
//! 1. The background is the tallest bin (air, or the zero padding around the object).
//! 2. The ramp starts where the histogram stops falling to the right of that peak (the first
//!    local minimum of a 5-bin moving average), so the background and its noise stay clear.
//! 3. The ramp ends at the 99.5th percentile of the voxels above its start: a few hot voxels do
//!    not stretch it.
//! 4. `volume.window` maps that range to d in [0, 1]; the transfer function is a fixed ramp over
//!    d, transparent at 0 (and `render.threshold` 0 hides everything below the range).

use crate::volume::Voxels;
use crate::volume::stats::{self, Histogram};

use super::{Point, TransferFunction};

/// Bins of the histogram the rule reads.
const BINS: usize = 256;
/// Half-width of the moving average that finds the end of the background peak.
const SMOOTH: usize = 2;
/// The fraction of voxels above the ramp's start that lie below its end.
const TOP_PERCENTILE: f64 = 0.995;

/// The window and transfer function [`from_voxels`] chose, with the numbers behind them.
#[derive(Clone, Debug, PartialEq)]
pub struct AutoTf {
    /// `volume.window`: normalized values `[lo, hi]` mapped to d in [0, 1].
    pub window: [f64; 2],
    /// The ramp over d.
    pub tf: TransferFunction,
    /// The normalized value at the centre of the background peak.
    pub background: f64,
}

impl AutoTf {
    /// One line on what was chosen, e.g. for `vkvol render VOLUME`.
    pub fn describe(&self) -> String {
        format!(
            "a ramp over values {:.4}..{:.4} (window), above the background peak at {:.4}",
            self.window[0], self.window[1], self.background
        )
    }
}

/// The ramp every histogram-made transfer function uses, over d after the window: blue and
/// clear at the low end, orange in the middle, white and denser at the top.
pub fn ramp() -> TransferFunction {
    let p = |d: f64, rgba: [f64; 4]| Point { d, rgba };
    TransferFunction::Points(vec![
        p(0.0, [0.2, 0.35, 0.8, 0.0]),
        p(0.35, [0.35, 0.55, 0.9, 0.01]),
        p(0.7, [0.95, 0.6, 0.25, 0.06]),
        p(1.0, [1.0, 0.97, 0.9, 0.35]),
    ])
}

/// Chooses a window and transfer function from the voxels (see the module doc).
pub fn from_voxels(voxels: &Voxels) -> AutoTf {
    let full = match voxels {
        Voxels::U8(_) => 255.0,
        Voxels::U16(_) => 65535.0,
    };
    let (vmin, vmax) = stats::stored_range(voxels).map_or((0.0, 1.0), |(a, b)| {
        (f64::from(a) / full, f64::from(b) / full)
    });
    if vmax <= vmin {
        // A constant volume: any window shows it; keep the identity.
        return AutoTf {
            window: [0.0, 1.0],
            tf: ramp(),
            background: vmin,
        };
    }
    let hist = Histogram::new(voxels, BINS, vmin, vmax);
    from_histogram(&hist.bins, vmin, vmax)
}

/// The rule on bin counts over values `[lo, hi]` (see the module doc).
pub fn from_histogram(bins: &[u64], lo: f64, hi: f64) -> AutoTf {
    let n = bins.len().max(1);
    let value = |i: usize| lo + (hi - lo) * i as f64 / n as f64;
    let peak = bins
        .iter()
        .enumerate()
        .max_by_key(|&(i, &c)| (c, std::cmp::Reverse(i)))
        .map_or(0, |(i, _)| i);
    let smooth: Vec<f64> = (0..bins.len())
        .map(|i| {
            let a = i.saturating_sub(SMOOTH);
            let b = (i + SMOOTH + 1).min(bins.len());
            bins[a..b].iter().sum::<u64>() as f64 / (b - a) as f64
        })
        .collect();
    let mut start = peak + 1;
    while start + 1 < bins.len() && smooth[start + 1] < smooth[start] {
        start += 1;
    }
    // At least one bin clear of the peak, and room for a ramp.
    let start = start.clamp(peak + 1, n.saturating_sub(2).max(1));
    let above: u64 = bins[start.min(bins.len())..].iter().sum();
    let mut end = n;
    if above > 0 {
        let mut seen = 0;
        for (i, &c) in bins.iter().enumerate().skip(start) {
            seen += c;
            if seen as f64 >= TOP_PERCENTILE * above as f64 {
                end = i + 1;
                break;
            }
        }
    }
    let end = end.max(start + 2).min(n);
    AutoTf {
        window: [value(start), value(end)],
        tf: ramp(),
        background: value(peak) + (hi - lo) / (2 * n) as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ramp_starts_past_the_background_peak_and_ends_at_the_occupied_top() {
        // Air at 0 falling off over a few bins, tissue around bin 100, a few hot voxels at 250.
        let mut bins = vec![0u64; 256];
        bins[0] = 100_000;
        bins[1] = 20_000;
        bins[2] = 3_000;
        bins[3] = 500;
        for (i, b) in bins.iter_mut().enumerate().take(140).skip(60) {
            *b = 2_000 + (i as u64 % 3) * 10;
        }
        bins[250] = 5;
        let auto = from_histogram(&bins, 0.0, 1.0);
        let [lo, hi] = auto.window;
        assert!(lo > 3.0 / 256.0 && lo < 62.0 / 256.0, "{lo}");
        assert!(hi > 130.0 / 256.0 && hi < 142.0 / 256.0, "{hi}");
        assert!(auto.background < 1.0 / 256.0);
        auto.tf.validate().unwrap();
        assert!(auto.describe().contains("background peak"));
    }

    #[test]
    fn constant_and_tiny_volumes_give_a_valid_window() {
        let auto = from_voxels(&Voxels::U8(vec![7; 8]));
        assert!(auto.window[1] > auto.window[0]);
        let auto = from_voxels(&Voxels::U16(vec![0, 100, 200, 300]));
        assert!(auto.window[1] > auto.window[0], "{:?}", auto.window);
        assert!(auto.window[1] <= 300.0 / 65535.0 + 1e-12);
    }
}
