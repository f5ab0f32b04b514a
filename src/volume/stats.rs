//! Facts computed from the voxels: the density histogram (with a text drawing for `vkvol info`)
//! and the SHA-256 of the decoded voxels. No Vulkan, no file formats.
//!
//! The hash is over the stored 8/16-bit voxels, x fastest, 16-bit ones as little-endian bytes:
//! exactly [`Voxels::to_le_bytes`], but streamed so hashing never copies the volume.

use sha2::{Digest, Sha256};

use super::Voxels;

/// Counts of voxels per density bin over `[lo, hi]` (densities normalized as SPEC §2: v / 255 or
/// v / 65535). Voxels outside the range are counted in `below` / `above`, not in a bin.
#[derive(Clone, Debug, PartialEq)]
pub struct Histogram {
    /// Lowest density of the first bin.
    pub lo: f64,
    /// Highest density of the last bin.
    pub hi: f64,
    /// Voxel counts, bin `i` covering `[lo + i w, lo + (i + 1) w)` with `w = (hi - lo) / len`
    /// (the last bin includes `hi`).
    pub bins: Vec<u64>,
    /// Voxels below `lo`.
    pub below: u64,
    /// Voxels above `hi`.
    pub above: u64,
}

/// Block characters from empty to full, eighths of a cell.
const BLOCKS: [char; 9] = [' ', '▁', '▂', '▃', '▄', '▅', '▆', '▇', '█'];

impl Histogram {
    /// The histogram of `voxels` with `bins` bins over densities `[lo, hi]`.
    ///
    /// Counts each distinct stored value once and then spreads the counts into bins, so it is one
    /// pass over the voxels whatever the bin count. `bins = 0` is treated as 1; an empty or
    /// inverted range (`hi <= lo`) puts everything at or above `lo` into the last bin.
    pub fn new(voxels: &Voxels, bins: usize, lo: f64, hi: f64) -> Histogram {
        let bins = bins.max(1);
        let (values, max) = value_counts(voxels);
        let mut out = Histogram {
            lo,
            hi,
            bins: vec![0; bins],
            below: 0,
            above: 0,
        };
        let width = hi - lo;
        for (v, &count) in values.iter().enumerate() {
            if count == 0 {
                continue;
            }
            let d = v as f64 / max;
            if d < lo {
                out.below += count;
            } else if d > hi {
                out.above += count;
            } else {
                let i = if width > 0.0 {
                    (((d - lo) / width) * bins as f64) as usize
                } else {
                    bins - 1
                };
                out.bins[i.min(bins - 1)] += count;
            }
        }
        out
    }

    /// The density at the start of bin `i`.
    pub fn bin_start(&self, i: usize) -> f64 {
        self.lo + (self.hi - self.lo) * i as f64 / self.bins.len() as f64
    }

    /// The histogram drawn as `rows` lines of block characters, one column per bin, on a log
    /// scale of one row per decade: the tallest bin fills the column, a bin ten times smaller
    /// is one row lower, and so on; a non-empty bin below the bottom decade still shows one
    /// eighth of a cell. The first line is the top. An all-zero histogram draws blank lines.
    pub fn bars(&self, rows: usize) -> Vec<String> {
        let rows = rows.max(1);
        let max = self.bins.iter().copied().max().unwrap_or(0);
        let bottom = (max.max(1) as f64).log10() - rows as f64;
        // Height of each bin in eighths of a cell.
        let heights: Vec<usize> = self
            .bins
            .iter()
            .map(|&c| {
                if c == 0 {
                    0
                } else {
                    let h = ((c as f64).log10() - bottom) * 8.0;
                    (h.round().max(0.0) as usize).clamp(1, rows * 8)
                }
            })
            .collect();
        (0..rows)
            .rev()
            .map(|row| {
                heights
                    .iter()
                    .map(|&h| BLOCKS[h.saturating_sub(row * 8).min(8)])
                    .collect()
            })
            .collect()
    }
}

/// How many voxels hold each stored value, and the type's maximum (255 or 65535) as f64.
fn value_counts(voxels: &Voxels) -> (Vec<u64>, f64) {
    match voxels {
        Voxels::U8(v) => {
            let mut counts = vec![0u64; 256];
            for &x in v {
                counts[usize::from(x)] += 1;
            }
            (counts, 255.0)
        }
        Voxels::U16(v) => {
            let mut counts = vec![0u64; 65536];
            for &x in v {
                counts[usize::from(x)] += 1;
            }
            (counts, 65535.0)
        }
    }
}

/// Minimum and maximum stored value (in stored units, 0..255 or 0..65535); `None` when empty.
pub fn stored_range(voxels: &Voxels) -> Option<(u32, u32)> {
    let fold = |it: &mut dyn Iterator<Item = u32>| {
        it.fold(None, |acc: Option<(u32, u32)>, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
    };
    match voxels {
        Voxels::U8(v) => fold(&mut v.iter().map(|&x| u32::from(x))),
        Voxels::U16(v) => fold(&mut v.iter().map(|&x| u32::from(x))),
    }
}

/// SHA-256 of the voxels as [`Voxels::to_le_bytes`] lays them out, streamed (no copy of the
/// volume).
pub fn sha256(voxels: &Voxels) -> [u8; 32] {
    let mut hasher = Sha256::new();
    match voxels {
        Voxels::U8(v) => hasher.update(v),
        Voxels::U16(v) => {
            // Little-endian bytes in chunks: 64 KiB of output at a time.
            let mut buf = Vec::with_capacity(1 << 16);
            for chunk in v.chunks(1 << 15) {
                buf.clear();
                buf.extend(chunk.iter().flat_map(|x| x.to_le_bytes()));
                hasher.update(&buf);
            }
        }
    }
    hasher.finalize().into()
}

/// Lowercase hex of `bytes`.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_counts_every_voxel_once() {
        let v = Voxels::U8(vec![0, 0, 127, 128, 255, 255, 255]);
        let h = Histogram::new(&v, 2, 0.0, 1.0);
        assert_eq!(h.bins, vec![3, 4]);
        assert_eq!((h.below, h.above), (0, 0));
        let h = Histogram::new(&v, 4, 0.25, 0.75);
        assert_eq!(h.bins.iter().sum::<u64>(), 2);
        assert_eq!((h.below, h.above), (2, 3));
        assert_eq!(h.bin_start(2), 0.5);
    }

    #[test]
    fn histogram_of_sixteen_bit_uses_the_type_range() {
        let v = Voxels::U16(vec![0, 2, 3586, 65535]);
        let h = Histogram::new(&v, 32, 0.0, 1.0);
        // 3586 / 65535 = 0.055 lies in the second bin of width 1/32.
        assert_eq!((h.bins[0], h.bins[1], h.bins[31]), (2, 1, 1));
        // A window on the data's own range spreads the low values out.
        let h = Histogram::new(&v, 4, 0.0, 3586.0 / 65535.0);
        assert_eq!(h.bins, vec![2, 0, 0, 1]);
        assert_eq!(h.above, 1);
    }

    #[test]
    fn bars_are_log_scaled_and_keep_small_bins_visible() {
        let h = Histogram {
            lo: 0.0,
            hi: 1.0,
            bins: vec![0, 1, 1_000_000, 100_000, 10_000, 31_623],
            below: 0,
            above: 0,
        };
        let rows = h.bars(2);
        assert_eq!(rows.len(), 2);
        // Two decades: 1e6 fills both rows, 1e5 one, 31623 half of one, 1e4 and 1 the minimum.
        assert_eq!(rows[0], "  █   ");
        assert_eq!(rows[1], " ▁██▁▄");
        let empty = Histogram::new(&Voxels::U8(vec![]), 3, 0.0, 1.0);
        assert_eq!(empty.bars(1), vec!["   ".to_string()]);
    }

    #[test]
    fn sha256_matches_the_le_bytes() {
        let v = Voxels::U16((0..70_000u32).map(|i| (i * 7919) as u16).collect());
        let expected: [u8; 32] = Sha256::digest(v.to_le_bytes()).into();
        assert_eq!(sha256(&v), expected);
        // The empty input's well-known digest.
        assert_eq!(
            hex(&sha256(&Voxels::U8(vec![]))),
            "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
        );
    }

    #[test]
    fn stored_range_of_both_types() {
        assert_eq!(stored_range(&Voxels::U8(vec![3, 9, 1])), Some((1, 9)));
        assert_eq!(stored_range(&Voxels::U16(vec![300])), Some((300, 300)));
        assert_eq!(stored_range(&Voxels::U8(vec![])), None);
    }
}
