//! SPEC §3's jitter: which noise offsets each ray's first sample (`render.jitter`), the
//! blue-noise tile the project makes itself, and the offsets of accumulated frames (progressive
//! refinement). Pure math shared by the GPU renderer (which uploads the tile and pushes the
//! offsets) and the CPU reference (which reads the same values). No Vulkan.
//!
//! The tile is made by void-and-cluster (Ulichney 1993) on a 64 x 64 torus with a Gaussian
//! filter of sigma 1.5: a relaxed initial pattern of 10% of the pixels, ranked by taking the
//! tightest cluster out one at a time, then by filling the largest void one at a time until the
//! tile is full. (Filling the largest void of the ones is filling the tightest cluster of the
//! zeros: the two energies sum to the filter's constant total, so one rule serves both halves.)
//! A pixel's value is `(rank + 0.5) / 4096`: every value once, a uniform histogram in (0, 1).
//! It is built once per process, in about 0.1 s, from integers and f64 arithmetic only, so every
//! run on every machine gives the same tile (`tests`: the hash).

use std::sync::OnceLock;

use serde::{Deserialize, Serialize};

/// `render.jitter`: what offsets each ray's first sample (SPEC §3).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Jitter {
    /// `false`: `j = 0`.
    #[default]
    Off,
    /// `true` or `"ign"`: interleaved gradient noise.
    Ign,
    /// `"blue_noise"`: the blue-noise tile ([`blue_noise`]) at the pixel, modulo its size.
    BlueNoise,
}

impl Jitter {
    /// Whether samples are offset at all.
    pub fn is_on(self) -> bool {
        self != Jitter::Off
    }

    /// The name the scene file uses.
    pub fn name(self) -> &'static str {
        match self {
            Jitter::Off => "false",
            Jitter::Ign => "ign",
            Jitter::BlueNoise => "blue_noise",
        }
    }

    /// The offset `j` in [0, 1) of pixel `(px, py)` in the frame `offset` (SPEC §3 for
    /// [`FrameOffset::NONE`]): the noise read `offset.shift` pixels on, then rotated by
    /// `offset.rotation` (modulo 1).
    pub fn offset(self, px: u32, py: u32, offset: FrameOffset) -> f64 {
        let [sx, sy] = offset.shift;
        let (x, y) = (px.wrapping_add(sx), py.wrapping_add(sy));
        let noise = match self {
            Jitter::Off => return 0.0,
            Jitter::Ign => ign(x, y),
            Jitter::BlueNoise => blue_noise_at(x, y),
        };
        if offset.rotation == 0.0 {
            return noise;
        }
        // In f32, as the shader adds them: the GPU and the reference offset by the same value.
        let sum = noise as f32 + offset.rotation;
        f64::from(sum - sum.floor())
    }
}

impl From<bool> for Jitter {
    fn from(on: bool) -> Jitter {
        if on { Jitter::Ign } else { Jitter::Off }
    }
}

impl Serialize for Jitter {
    /// `false` and `true` as before (saved scenes read back by older builds), `"blue_noise"`.
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Jitter::Off => s.serialize_bool(false),
            Jitter::Ign => s.serialize_bool(true),
            Jitter::BlueNoise => s.serialize_str("blue_noise"),
        }
    }
}

/// The file's spellings of `render.jitter`.
#[derive(Deserialize)]
#[serde(untagged)]
enum JitterText {
    Bool(bool),
    Word(String),
}

impl<'de> Deserialize<'de> for Jitter {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Jitter, D::Error> {
        match JitterText::deserialize(d).map_err(|_| {
            serde::de::Error::custom(
                "render.jitter: expected false, true, \"ign\" or \"blue_noise\"",
            )
        })? {
            JitterText::Bool(on) => Ok(on.into()),
            JitterText::Word(w) if w == "ign" => Ok(Jitter::Ign),
            JitterText::Word(w) if w == "blue_noise" => Ok(Jitter::BlueNoise),
            JitterText::Word(w) => Err(serde::de::Error::custom(format!(
                "render.jitter: `{w}` is not false, true, \"ign\" or \"blue_noise\""
            ))),
        }
    }
}

/// Interleaved gradient noise (Jimenez 2014), SPEC §3's `"ign"`.
pub fn ign(px: u32, py: u32) -> f64 {
    let fract = |v: f64| v - v.floor();
    fract(52.982_918_9 * fract(0.067_110_56 * f64::from(px) + 0.005_837_15 * f64::from(py)))
}

/// The blue-noise tile's side in pixels.
pub const TILE: u32 = 64;

/// The blue-noise tile, row by row (`y * TILE + x`), values in (0, 1), each
/// `(rank + 0.5) / TILE^2` for a distinct rank: built on first use.
pub fn blue_noise() -> &'static [f32] {
    static TILE_VALUES: OnceLock<Vec<f32>> = OnceLock::new();
    TILE_VALUES.get_or_init(|| {
        let n = (TILE * TILE) as f64;
        void_and_cluster(TILE as usize, 1.5)
            .into_iter()
            .map(|rank| ((rank as f64 + 0.5) / n) as f32)
            .collect()
    })
}

/// The tile at `(px, py)` modulo its size.
pub fn blue_noise_at(px: u32, py: u32) -> f64 {
    f64::from(blue_noise()[((py % TILE) * TILE + px % TILE) as usize])
}

/// Where one accumulated frame reads its noise: the tile shifted by `shift` pixels (toroidal)
/// and the values rotated by `rotation` (modulo 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameOffset {
    /// Pixels added to `(px, py)` before the noise is read.
    pub shift: [u32; 2],
    /// Added to the noise, modulo 1 (f32: the shader's precision).
    pub rotation: f32,
}

impl FrameOffset {
    /// The scene's own offsets (SPEC §3).
    pub const NONE: FrameOffset = FrameOffset {
        shift: [0, 0],
        rotation: 0.0,
    };

    /// The offset of accumulated frame `i` (frame 0 is the scene's own image): the tile
    /// shifted along the R2 sequence (Roberts 2018, the plastic number's low-discrepancy
    /// lattice over the torus) and the values rotated by the golden ratio's sequence, so that
    /// one pixel's offsets over the frames fill [0, 1) evenly (the running mean converges near
    /// `1/N`, not `1/sqrt(N)`) while each frame stays blue.
    pub fn frame(i: u32) -> FrameOffset {
        if i == 0 {
            return FrameOffset::NONE;
        }
        const PLASTIC: f64 = 1.324_717_957_244_746;
        const GOLDEN: f64 = 0.618_033_988_749_894_9;
        let fract = |v: f64| v - v.floor();
        let n = f64::from(i);
        let tile = f64::from(TILE);
        let shift = [1.0 / PLASTIC, 1.0 / (PLASTIC * PLASTIC)]
            .map(|a| (fract(0.5 + n * a) * tile) as u32 % TILE);
        FrameOffset {
            shift,
            rotation: fract(n * GOLDEN) as f32,
        }
    }
}

/// Void-and-cluster ranks of a `side x side` torus: `rank[y * side + x]`, each of
/// `0..side^2` once.
fn void_and_cluster(side: usize, sigma: f64) -> Vec<u32> {
    let n = side * side;
    // The toroidal Gaussian by offset: the filter every energy sums.
    let kernel: Vec<f64> = (0..n)
        .map(|i| {
            let d = |v: usize| v.min(side - v) as f64;
            let (dx, dy) = (d(i % side), d(i / side));
            (-(dx * dx + dy * dy) / (2.0 * sigma * sigma)).exp()
        })
        .collect();
    let mut field = Field {
        side,
        kernel,
        ones: vec![false; n],
        energy: vec![0.0; n],
    };
    // A deterministic 10% of the pixels (splitmix64), then relaxed: the tightest cluster moves
    // to the largest void until it would move back.
    let mut state = 0x9E37_79B9_7F4A_7C15_u64;
    let mut placed = 0;
    while placed < n / 10 {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        let i = ((z ^ (z >> 31)) % n as u64) as usize;
        if !field.ones[i] {
            field.set(i, true);
            placed += 1;
        }
    }
    for _ in 0..n {
        let cluster = field.tightest_cluster();
        field.set(cluster, false);
        let void = field.largest_void();
        field.set(void, true);
        if void == cluster {
            break;
        }
    }
    let mut rank = vec![0u32; n];
    // Ranks below the pattern's count: take the tightest cluster out, last rank first.
    let mut removing = field.clone();
    for r in (0..placed).rev() {
        let c = removing.tightest_cluster();
        removing.set(c, false);
        rank[c] = r as u32;
    }
    // Ranks from the count up: fill the largest void.
    for r in placed..n {
        let v = field.largest_void();
        field.set(v, true);
        rank[v] = r as u32;
    }
    rank
}

/// A binary pattern on the torus and the filtered energy of its ones at every pixel.
#[derive(Clone)]
struct Field {
    side: usize,
    kernel: Vec<f64>,
    ones: Vec<bool>,
    energy: Vec<f64>,
}

impl Field {
    /// Sets pixel `i` and updates every pixel's energy by the filter centred on it.
    fn set(&mut self, i: usize, one: bool) {
        self.ones[i] = one;
        let sign = if one { 1.0 } else { -1.0 };
        let s = self.side;
        let (x, y) = (i % s, i / s);
        let wrap = |v: usize, from: usize| if v >= from { v - from } else { v + s - from };
        for (jy, row) in self.energy.chunks_exact_mut(s).enumerate() {
            let k = &self.kernel[wrap(jy, y) * s..][..s];
            for (jx, e) in row.iter_mut().enumerate() {
                *e += sign * k[wrap(jx, x)];
            }
        }
    }

    /// The one with the most energy (the first such pixel on a tie).
    fn tightest_cluster(&self) -> usize {
        self.extreme(true, |a, b| a > b)
    }

    /// The zero with the least energy (the first such pixel on a tie).
    fn largest_void(&self) -> usize {
        self.extreme(false, |a, b| a < b)
    }

    fn extreme(&self, among_ones: bool, better: impl Fn(f64, f64) -> bool) -> usize {
        let mut best: Option<usize> = None;
        for (i, &e) in self.energy.iter().enumerate() {
            if self.ones[i] == among_ones && best.is_none_or(|b| better(e, self.energy[b])) {
                best = Some(i);
            }
        }
        // Callers ask only while a pixel of the kind exists.
        best.unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Power at each frequency of `v - mean`, by a separable DFT over the torus.
    fn power_spectrum(v: &[f64], side: usize) -> Vec<f64> {
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let tau = std::f64::consts::TAU;
        let dft_rows = |input: &[(f64, f64)]| -> Vec<(f64, f64)> {
            let mut out = vec![(0.0, 0.0); side * side];
            for y in 0..side {
                for k in 0..side {
                    let mut acc = (0.0, 0.0);
                    for x in 0..side {
                        let (re, im) = input[y * side + x];
                        let a = -tau * (k * x) as f64 / side as f64;
                        let (s, c) = a.sin_cos();
                        acc.0 += re * c - im * s;
                        acc.1 += re * s + im * c;
                    }
                    out[y * side + k] = acc;
                }
            }
            out
        };
        let transpose = |m: &[(f64, f64)]| -> Vec<(f64, f64)> {
            (0..side * side)
                .map(|i| m[(i % side) * side + i / side])
                .collect()
        };
        let input: Vec<(f64, f64)> = v.iter().map(|&x| (x - mean, 0.0)).collect();
        let f = transpose(&dft_rows(&transpose(&dft_rows(&input))));
        f.iter().map(|(re, im)| re * re + im * im).collect()
    }

    /// The share of the power at frequencies of radius at most `side / 8` (DC excluded).
    fn low_share(v: &[f64], side: usize) -> f64 {
        let p = power_spectrum(v, side);
        let freq = |k: usize| k.min(side - k) as f64;
        let (mut low, mut total) = (0.0, 0.0);
        for (i, &e) in p.iter().enumerate() {
            let r = freq(i % side).hypot(freq(i / side));
            total += e;
            if r > 0.0 && r <= side as f64 / 8.0 {
                low += e;
            }
        }
        low / total
    }

    #[test]
    fn every_value_once_so_the_histogram_is_uniform() {
        let tile = blue_noise();
        assert_eq!(tile.len(), (TILE * TILE) as usize);
        let mut ranks: Vec<u32> = tile
            .iter()
            .map(|&v| (f64::from(v) * f64::from(TILE * TILE) - 0.5).round() as u32)
            .collect();
        ranks.sort_unstable();
        assert!(ranks.iter().enumerate().all(|(i, &r)| r == i as u32));
        assert!(tile.iter().all(|&v| v > 0.0 && v < 1.0));
    }

    #[test]
    fn the_spectrum_is_blue() {
        let side = TILE as usize;
        let blue: Vec<f64> = blue_noise().iter().map(|&v| f64::from(v)).collect();
        // White noise with the same histogram: the tile's values in a shuffled order.
        let mut white = blue.clone();
        let mut state = 12345_u64;
        for i in (1..white.len()).rev() {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            white.swap(i, (state >> 33) as usize % (i + 1));
        }
        let (b, w) = (low_share(&blue, side), low_share(&white, side));
        eprintln!("power at radius <= {}: blue {b:.5}, white {w:.5}", side / 8);
        // The band holds about 5% of the frequencies: white noise puts about that share there.
        assert!(w > 0.03 && w < 0.08, "white noise's low share {w}");
        assert!(b < w / 10.0, "blue noise low share {b} against white {w}");
    }

    #[test]
    fn the_tile_is_the_same_on_every_run() {
        // FNV-1a over the values' bits: a change to the generator shows here.
        let hash = |t: &[f32]| {
            t.iter().fold(0xcbf2_9ce4_8422_2325_u64, |h, v| {
                (h ^ u64::from(v.to_bits())).wrapping_mul(0x100_0000_01b3)
            })
        };
        let again: Vec<f32> = void_and_cluster(TILE as usize, 1.5)
            .into_iter()
            .map(|r| ((f64::from(r) + 0.5) / f64::from(TILE * TILE)) as f32)
            .collect();
        assert_eq!(hash(blue_noise()), hash(&again));
        assert_eq!(hash(blue_noise()), EXPECTED_HASH, "the tile changed");
    }

    /// The hash of the tile as first built (a changed generator must change this on purpose).
    const EXPECTED_HASH: u64 = 3_207_443_468_307_129_125;

    #[test]
    fn frame_offsets_start_at_the_scene_and_spread_over_the_tile() {
        assert_eq!(FrameOffset::frame(0), FrameOffset::NONE);
        for j in [Jitter::Ign, Jitter::BlueNoise] {
            assert_eq!(
                j.offset(5, 7, FrameOffset::NONE),
                j.offset(5, 7, FrameOffset::frame(0))
            );
        }
        let mut rot: Vec<f32> = (0..16).map(|i| FrameOffset::frame(i).rotation).collect();
        rot.sort_by(f32::total_cmp);
        // The golden-ratio sequence: 16 rotations leave no gap wider than 2/16.
        let widest = rot.windows(2).map(|w| w[1] - w[0]).fold(rot[0], f32::max);
        assert!(widest < 2.0 / 16.0, "{rot:?}");
        for i in 0..64 {
            let o = FrameOffset::frame(i);
            assert!(o.shift.iter().all(|&s| s < TILE) && (0.0..1.0).contains(&o.rotation));
        }
    }

    #[test]
    fn scene_spellings_read_and_write_back() {
        for (text, want) in [
            ("false", Jitter::Off),
            ("true", Jitter::Ign),
            ("\"ign\"", Jitter::Ign),
            ("\"blue_noise\"", Jitter::BlueNoise),
        ] {
            let j: Jitter = serde_json::from_str(text).unwrap();
            assert_eq!(j, want, "{text}");
            let back: Jitter = serde_json::from_str(&serde_json::to_string(&j).unwrap()).unwrap();
            assert_eq!(back, j);
        }
        let e = serde_json::from_str::<Jitter>("\"blue\"").unwrap_err();
        assert!(e.to_string().contains("blue_noise"), "{e}");
    }
}
