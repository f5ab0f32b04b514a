//! Empty-space skipping and adaptive steps: the occupancy grid and the per-brick info.
//!
//! `minmax.comp` computes, once per uploaded volume, each brick's (min, max) normalized value
//! including a one-voxel apron ([`BrickGrid::from_volume`] is the same on the CPU, for the
//! reference renderer). The host keeps that small grid and derives the brick info from it
//! whenever the transfer function, window, threshold, shading or pass changes:
//!
//! - a brick is **empty** (`-1`) when no sample whose position lies in it can add anything. With
//!   a prefix sum of the LUT's alpha, the test is O(1) per brick. The passes jump over empty
//!   bricks, staying on the sample lattice `t0 + (k + j) step`, so the image is the same as
//!   without skipping (the tests hold it to exactly the same);
//! - any other brick holds two error bounds for adaptive sampling (SPEC §3b): its **variation**,
//!   how much one lattice sample's premultiplied contribution (each output channel, and alpha)
//!   can differ from another's inside it, and its **slope**, how much it can change from one
//!   lattice sample to the next (the TF's steepest rise over the brick's range times the field's
//!   largest neighbour difference times the texels one step crosses, plus, where the range
//!   reaches the threshold, the contribution just above it; under lighting or gradient opacity
//!   none, the variation alone bounds a step). `adaptive_stride` in
//!   `glsl/common.glsl` turns them into how many lattice steps one sample may stand for, where
//!   [`adaptive_pays`] says the scheme can save enough to pay for its walk (else the lattice).

use crate::scene::{Classification, Scene};
use crate::transfer::{LUT_SIZE, Lut};
use crate::volume::{Volume, Voxels};

use super::pass::Pass;

/// Voxels per brick side (16 beat 8 on 4 of 5 benchmark scenes: `docs/perf.md`).
pub const BRICK_SIDE: u32 = 16;

/// The error budget of a ray per unit of `render.adaptive_error`: 1, so the bound is a proof
/// (the sum of the per-sample worst cases stays within `E`). Larger budgets were measured
/// (`docs/perf.md`): at 64 `E` the shared Engine preset already breaks SPEC §3b's RMSE bound
/// while saving 7% of the samples, so the worst cases are not loose enough to trade.
pub const BUDGET_PER_ERROR: f64 = 1.0;

/// Adaptive steps run only where they can leave out at least this share of the lattice samples
/// of the non-empty bricks ([`adaptive_pays`]); elsewhere the lattice is kept, which SPEC §3b
/// allows ("where no bound is known the renderer keeps the lattice") and which is the
/// `adaptive_error = 0` image exactly. They walk every brick in one-brick runs and correct each
/// sample's opacity by its own step: where they saved under 1% of the samples they made VisMale
/// 1.76x, Bucky 1.41x, Daisy 1.24x and Engine 1.18x slower than the lattice (`docs/perf.md` §7).
pub const ADAPTIVE_MIN_SAVINGS: f64 = 0.5;

/// SPEC §3b's error bound for taking every `m`-th of the `n` lattice samples of a brick with
/// `info` (variation, slope), before the transmittance: one sample standing for m lattice
/// samples errs by at most min((m - 1) variation, slope m (m - 1) / 2), for each of the brick's
/// ceil(n / m) samples (`adaptive_stride` in `glsl/common.glsl` spends the same bound).
pub fn stride_cost(info: [f32; 2], m: u64, n: u64) -> f64 {
    let fm = m as f64;
    let (variation, slope) = (f64::from(info[0]), f64::from(info[1]));
    let per_sample = ((fm - 1.0) * variation).min(slope * fm * (fm - 1.0) * 0.5);
    per_sample * n.div_ceil(m) as f64
}

/// Whether adaptive steps with the ray budget `budget` can pay over bricks with `info`: the
/// share of the non-empty bricks' samples they could leave out, each brick given the whole
/// budget at full transmittance and `samples_per_brick` lattice samples, reaches
/// [`ADAPTIVE_MIN_SAVINGS`]. Rays share their budget among their bricks, so this share is
/// what the best placed ray could save in each brick.
pub fn adaptive_pays(info: &[[f32; 2]], budget: f64, samples_per_brick: u64) -> bool {
    let (mut bricks, mut saved) = (0usize, 0.0);
    for &i in info.iter().filter(|&&i| i != EMPTY) {
        let m = [8u64, 4, 2]
            .into_iter()
            .find(|&m| stride_cost(i, m, samples_per_brick) <= budget)
            .unwrap_or(1);
        bricks += 1;
        saved += 1.0 - 1.0 / m as f64;
    }
    bricks > 0 && saved / bricks as f64 >= ADAPTIVE_MIN_SAVINGS
}

/// Where adaptive steps run when a scene asks for them (SPEC §3b leaves the renderer to take the
/// lattice where it cannot bound what fewer samples would change, or where they would not pay).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum AdaptivePolicy {
    /// Where [`adaptive_pays`], else the lattice: what users get.
    #[default]
    WherePays,
    /// Wherever a DVR scene asks: the scheme itself, for its tests and measurements.
    Always,
}

impl AdaptivePolicy {
    /// Whether adaptive steps run where [`adaptive_pays`] said `pays`.
    pub fn runs(self, pays: bool) -> bool {
        self == AdaptivePolicy::Always || pays
    }
}

/// Whether DVR's lanes vote to read on together through the samples that add nothing
/// (`FLAG_CLEAR`, `glsl/march.glsl`; docs/perf.md §9). The image is the same under each.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum VotePolicy {
    /// Where enough of the non-empty bricks hold such densities to pay for the vote, on a
    /// device with subgroup votes: what users get.
    #[default]
    WherePays,
    /// On every lattice DVR frame (where the device has votes), for tests and measurements.
    Always,
    /// Never, and the pipelines are built from the modules without votes, as on a device that
    /// has none.
    Off,
}

impl VotePolicy {
    /// Whether DVR votes where the judgement of what pays said `pays`.
    pub fn votes(self, pays: bool) -> bool {
        match self {
            VotePolicy::WherePays => pays,
            VotePolicy::Always => true,
            VotePolicy::Off => false,
        }
    }
}

/// The brick info value of an empty brick.
pub const EMPTY: [f32; 2] = [-1.0, 0.0];
/// A slope bound that allows nothing (a step across the threshold, or lighting).
const UNBOUNDED: f64 = f32::MAX as f64;

/// Bricks per axis for a volume of `dims` voxels.
pub fn grid_dims(dims: [u32; 3]) -> [u32; 3] {
    dims.map(|n| n.div_ceil(BRICK_SIDE))
}

/// The window `[lo, hi]` exactly as the shaders apply it to a normalized value, in f32:
/// `clamp((v - lo) * scale, 0, 1)`.
fn window_map([lo, hi]: [f64; 2]) -> impl Fn(f32) -> f64 {
    let (lo32, scale32) = (lo as f32, (1.0 / (hi - lo)) as f32);
    move |v| f64::from(((v - lo32) * scale32).clamp(0.0, 1.0))
}

/// The occupancy grid: (min, max) normalized value of each brick, x fastest.
#[derive(Clone, Debug, PartialEq)]
pub struct BrickGrid {
    /// Bricks per axis.
    pub dims: [u32; 3],
    /// Per brick (min, max), in [0, 1].
    pub ranges: Vec<[f32; 2]>,
    /// Per brick, the largest difference between neighbouring voxels (normalized units).
    pub slopes: Vec<f32>,
}

/// The Phong terms that bound a lit sample's colour (SPEC §4b), per channel:
/// `lit = c (ka La + kd Ld cos) + ks Ls spec` lies in `[c lo, c hi + add]`.
#[derive(Clone, Debug, PartialEq)]
struct LitBounds {
    lo: [f64; 3],
    hi: [f64; 3],
    add: [f64; 3],
}

fn unlit_bounds() -> LitBounds {
    LitBounds {
        lo: [1.0; 3],
        hi: [1.0; 3],
        add: [0.0; 3],
    }
}

/// What decides the brick info; new info is built only when this changes.
#[derive(Clone, Debug, PartialEq)]
pub struct MaskKey {
    pass: Pass,
    classification: Classification,
    threshold: f64,
    window: [f64; 2],
    rgba: Vec<[f64; 4]>,
    /// `step / reference_step` (1 without opacity correction).
    opacity_exponent: f64,
    /// Output scale per channel: `intensity * color`.
    out_scale: [f64; 3],
    lit: LitBounds,
    /// Gradient opacity can scale any sample's alpha down to 0.
    alpha_to_zero: bool,
    /// Lighting makes a sample's colour depend on its normal, which the grid does not bound.
    lit_by_normals: bool,
    /// Texels one lattice step crosses at most (L1 over the axes).
    texels_per_step: f64,
}

impl MaskKey {
    /// Lattice samples a ray takes in one brick at least (it crosses at least a brick side of
    /// texels, at most `texels_per_step` a step), for [`adaptive_pays`].
    pub fn samples_per_brick(&self) -> u64 {
        (f64::from(BRICK_SIDE) / self.texels_per_step.max(1e-9))
            .ceil()
            .clamp(1.0, 1e6) as u64
    }

    /// The key of `scene` rendered with `pass` over a volume of `dims` voxels and box
    /// half-extent `extent`.
    pub fn new(scene: &Scene, pass: Pass, lut: &Lut, dims: [u32; 3], extent: [f64; 3]) -> MaskKey {
        let r = &scene.render;
        let unlit = unlit_bounds();
        let (lit, alpha_to_zero) = match (&r.shading, pass) {
            (Some(sh), Pass::Dvr) => {
                let l = &scene.light;
                (
                    LitBounds {
                        lo: [0, 1, 2].map(|i| sh.ambient * l.ambient[i]),
                        hi: [0, 1, 2]
                            .map(|i| sh.ambient * l.ambient[i] + sh.diffuse * l.diffuse[i]),
                        add: [0, 1, 2].map(|i| sh.specular * l.specular[i]),
                    },
                    sh.gradient_opacity.is_some(),
                )
            }
            _ => (unlit, false),
        };
        // The step enters only the bricks' error bounds, which only adaptive steps read: the
        // key of a lattice frame leaves it out, so frames at different steps share one mask
        // (an adaptive scene's probes, `stride.rs`).
        let adaptive = r.adaptive_error > 0.0 && pass == Pass::Dvr;
        let step = if adaptive { r.step } else { 0.0 };
        MaskKey {
            pass,
            classification: r.classification,
            threshold: r.threshold,
            window: scene.volume.window,
            rgba: lut.entries.clone(),
            opacity_exponent: if adaptive {
                r.step / r.absorption_reference_step()
            } else {
                1.0
            },
            out_scale: [0, 1, 2].map(|i| r.intensity * r.color[i]),
            lit_by_normals: lit != unlit_bounds(),
            lit,
            alpha_to_zero,
            // A world step of length s moves s / (scale e_a) in U along axis a at most, and
            // n_a / 2 texels per unit of U; the L1 length is at most the Euclidean norm of
            // the per-axis rates times s (Cauchy-Schwarz).
            texels_per_step: step
                * (0..3)
                    .map(|a| {
                        let rate = f64::from(dims[a]) / (2.0 * scene.model.scale * extent[a]);
                        rate * rate
                    })
                    .sum::<f64>()
                    .sqrt(),
        }
    }

    /// Opacity corrected for one lattice step.
    fn corrected(&self, a: f64) -> f64 {
        1.0 - (1.0 - a.clamp(0.0, 1.0)).powf(self.opacity_exponent)
    }

    /// The variation (see the module doc) of samples whose colour channels lie in
    /// `[c_min, c_max]` and opacity in `[a_min, a_max]` (before correction), or that may be at
    /// or below the threshold (`may_vanish`: then they add nothing, a contribution of 0).
    fn variation(&self, c_min: [f64; 3], c_max: [f64; 3], a: [f64; 2], may_vanish: bool) -> f32 {
        let a_lo = if may_vanish || self.alpha_to_zero {
            0.0
        } else {
            self.corrected(a[0])
        };
        let a_hi = self.corrected(a[1]);
        let mut v = a_hi - a_lo;
        for i in 0..3 {
            // Premultiplied: the product of the colour and opacity bounds bounds their product.
            let q_hi = (c_max[i] * self.lit.hi[i] + self.lit.add[i]) * a_hi;
            let q_lo = c_min[i] * self.lit.lo[i] * a_lo;
            v = v.max((q_hi - q_lo) * self.out_scale[i]);
        }
        v as f32
    }
}

impl MaskKey {
    /// The largest contribution (premultiplied, each output channel, and alpha, for one
    /// lattice step) a sample just above the threshold can make: what a step that crosses the
    /// threshold can jump by. LUT(d) at `x = d N - 0.5` interpolates entries `floor(x)` and
    /// `floor(x) + 1`; one more entry on each side covers a sampler's rounding of `x`.
    fn threshold_jump(&self) -> f64 {
        let n = LUT_SIZE as f64;
        let at = (self.threshold * n - 0.5).clamp(0.0, n - 1.0).floor() as usize;
        let entries = &self.rgba[at.saturating_sub(1)..(at + 3).min(self.rgba.len())];
        entries
            .iter()
            .map(|e| {
                let a = self.corrected(e[3]);
                (0..3).fold(a, |q, i| {
                    q.max((e[i] * self.lit.hi[i] + self.lit.add[i]) * a * self.out_scale[i])
                })
            })
            .fold(0.0, f64::max)
    }

    /// The steepest rise of a contribution per unit of density between the LUT entries
    /// `entries` (consecutive, `1 / N` apart): between two entries colour and opacity are both
    /// linear, so their product rises by at most `|dc| a_max + c_max |da|` per entry.
    fn lut_slope(&self, entries: &[[f64; 4]]) -> f64 {
        let n = LUT_SIZE as f64;
        let mut worst: f64 = 0.0;
        for pair in entries.windows(2) {
            let [e0, e1] = [pair[0], pair[1]];
            let (a0, a1) = (self.corrected(e0[3]), self.corrected(e1[3]));
            let (a_max, da) = (a0.max(a1), (a1 - a0).abs());
            worst = worst.max(da);
            for (i, (c0, c1)) in e0.iter().zip(&e1).take(3).enumerate() {
                let c_max = c0.max(*c1) * self.lit.hi[i] + self.lit.add[i];
                let dc = (c1 - c0).abs() * self.lit.hi[i];
                worst = worst.max((dc * a_max + c_max * da) * self.out_scale[i]);
            }
        }
        worst * n
    }
}

impl BrickGrid {
    /// The occupancy grid of `volume` computed on the CPU, value for value what `minmax.comp`
    /// writes (normalized values in f32, one-voxel apron).
    pub fn from_volume(volume: &Volume) -> BrickGrid {
        let dims = grid_dims(volume.dims);
        let [nx, ny, nz] = volume.dims.map(|n| n as usize);
        let value = |i: usize| -> f32 {
            match &volume.voxels {
                Voxels::U8(v) => f32::from(v[i]) / 255.0,
                Voxels::U16(v) => f32::from(v[i]) / 65535.0,
            }
        };
        let side = BRICK_SIDE as usize;
        let span =
            |b: usize, n: usize| (b * side).saturating_sub(1)..=((b + 1) * side + 1).min(n - 1);
        let bricks: usize = dims.iter().map(|&d| d as usize).product();
        let mut ranges = Vec::with_capacity(bricks);
        let mut slopes = Vec::with_capacity(bricks);
        for bz in 0..dims[2] as usize {
            for by in 0..dims[1] as usize {
                for bx in 0..dims[0] as usize {
                    let (mut lo, mut hi, mut slope) = (1.0f32, 0.0f32, 0.0f32);
                    let (sx, sy, sz) = (span(bx, nx), span(by, ny), span(bz, nz));
                    for z in sz.clone() {
                        for y in sy.clone() {
                            for x in sx.clone() {
                                let at =
                                    |x: usize, y: usize, z: usize| value((z * ny + y) * nx + x);
                                let v = at(x, y, z);
                                lo = lo.min(v);
                                hi = hi.max(v);
                                // Neighbours inside the region (clamped: a zero difference).
                                let vx = at((x + 1).min(*sx.end()), y, z);
                                let vy = at(x, (y + 1).min(*sy.end()), z);
                                let vz = at(x, y, (z + 1).min(*sz.end()));
                                slope = slope
                                    .max((vx - v).abs())
                                    .max((vy - v).abs())
                                    .max((vz - v).abs());
                            }
                        }
                    }
                    ranges.push([lo, hi]);
                    slopes.push(slope);
                }
            }
        }
        BrickGrid {
            dims,
            ranges,
            slopes,
        }
    }

    /// The fraction of the bricks `info` leaves non-empty whose smallest density, through
    /// `window`, is at most `clear_below`: those that hold samples adding nothing, where DVR's
    /// lanes can read on together (docs/perf.md §9).
    pub fn clear_fraction(&self, info: &[[f32; 2]], window: [f64; 2], clear_below: f64) -> f64 {
        let density = window_map(window);
        let (mut kept, mut clear) = (0usize, 0usize);
        for (&v, &[min, _]) in info.iter().zip(&self.ranges) {
            if v != EMPTY {
                kept += 1;
                clear += usize::from(density(min) <= clear_below);
            }
        }
        clear as f64 / kept.max(1) as f64
    }

    /// The fraction of the bricks that `info` marks empty and that no path of empty bricks
    /// (through faces) joins to the grid's boundary: cavities, which a ray can meet only between
    /// non-empty bricks. Skipping at a ray's two ends (`FLAG_SKIP_ENTRY`) removes every other
    /// empty brick it crosses before its first non-empty one and after its last, though not the
    /// gaps between two parts.
    pub fn enclosed_fraction(&self, info: &[[f32; 2]]) -> f64 {
        let [nx, ny, nz] = self.dims.map(|n| n as usize);
        let index = |x: usize, y: usize, z: usize| x + nx * (y + ny * z);
        let empty = |i: usize| info.get(i) == Some(&EMPTY);
        let mut reached = vec![false; info.len()];
        let mut queue = Vec::new();
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    let boundary =
                        x == 0 || y == 0 || z == 0 || x + 1 == nx || y + 1 == ny || z + 1 == nz;
                    let i = index(x, y, z);
                    if boundary && empty(i) {
                        reached[i] = true;
                        queue.push([x, y, z]);
                    }
                }
            }
        }
        while let Some([x, y, z]) = queue.pop() {
            let neighbours = [
                (x > 0).then(|| [x - 1, y, z]),
                (x + 1 < nx).then(|| [x + 1, y, z]),
                (y > 0).then(|| [x, y - 1, z]),
                (y + 1 < ny).then(|| [x, y + 1, z]),
                (z > 0).then(|| [x, y, z - 1]),
                (z + 1 < nz).then(|| [x, y, z + 1]),
            ];
            for [a, b, c] in neighbours.into_iter().flatten() {
                let i = index(a, b, c);
                if empty(i) && !reached[i] {
                    reached[i] = true;
                    queue.push([a, b, c]);
                }
            }
        }
        let enclosed = (0..info.len()).filter(|&i| empty(i) && !reached[i]).count();
        enclosed as f64 / info.len().max(1) as f64
    }

    /// The brick info for `key`: [`EMPTY`] for a brick where no sample can add anything, else
    /// the brick's variation and slope (both >= 0; see the module doc).
    pub fn brick_info(&self, key: &MaskKey) -> Vec<[f32; 2]> {
        // prefix[i] = sum of alpha over entries 0..i.
        let mut prefix = Vec::with_capacity(LUT_SIZE + 1);
        prefix.push(0.0);
        for e in &key.rgba {
            prefix.push(prefix[prefix.len() - 1] + e[3].max(0.0));
        }
        // Every sample interpolates voxels of its brick, so its density lies in the range of
        // the brick's min and max mapped by the window (the map is monotonic).
        let density = window_map(key.window);
        // A density step of the field per texel of travel, in density units.
        let density_per_value = f64::from((1.0 / (key.window[1] - key.window[0])) as f32);
        let threshold_jump = key.threshold_jump();
        self.ranges
            .iter()
            .zip(&self.slopes)
            .map(|(&[v_min, v_max], &slope)| {
                let d_max = density(v_max);
                let d_low = density(v_min);
                if key.pass == Pass::DvrPreint {
                    // A segment integrates the TF over the densities between its ends, below
                    // the threshold too where one end is above it: empty only where the TF is
                    // 0 over the whole range, one more LUT entry each side for the table's
                    // bilinear nodes (1 / 512 apart) past the range.
                    let (first, last) = lut_entries(d_low, d_max, 2);
                    if prefix[last + 1] - prefix[first] == 0.0 {
                        return EMPTY;
                    }
                    return [UNBOUNDED as f32; 2];
                }
                // Samples at or below the threshold add nothing, in every pass.
                if d_max <= key.threshold {
                    return EMPTY;
                }
                let may_vanish = d_low <= key.threshold;
                let d_min = d_low.max(key.threshold);
                // Lighting follows the normals, which the grid does not bound: then only the
                // variation bounds a step. Crossing the threshold is a jump of at most the
                // contribution just above it (`jump`), added to each step's change.
                let per_step = |lut_slope: f64, jump: f64| -> f32 {
                    if key.lit_by_normals || key.alpha_to_zero {
                        return UNBOUNDED as f32;
                    }
                    let s = lut_slope * f64::from(slope) * density_per_value * key.texels_per_step
                        + if may_vanish { jump } else { 0.0 };
                    s.min(UNBOUNDED) as f32
                };
                let only_threshold = matches!(key.pass, Pass::Mip | Pass::Iso | Pass::Ceiling);
                if only_threshold || key.classification == Classification::Gray {
                    // MIP and isosurfaces look at d alone; gray opacity is d, > 0 above it.
                    // Gray is the LUT of (d, d, d, d) sampled finely over the range.
                    let gray: Vec<[f64; 4]> = (0..=64)
                        .map(|i| [d_min + (d_max - d_min) * f64::from(i) / 64.0; 4])
                        .collect();
                    let rise = key.lut_slope(&gray) * 64.0
                        / (LUT_SIZE as f64 * (d_max - d_min)).max(1e-12);
                    let rise = if d_max > d_min { rise } else { 0.0 };
                    return [
                        key.variation([d_min; 3], [d_max; 3], [d_min, d_max], may_vanish),
                        // (not bounded at the threshold: gray's jump is left unbounded)
                        per_step(rise, UNBOUNDED),
                    ];
                }
                // LUT(d) interpolates entries floor(x) and floor(x) + 1 at x = d N - 0.5; one
                // more entry below covers a sampler that rounds x down by a sub-texel step.
                let (first, last) = lut_entries(d_min, d_max, 1);
                if prefix[last + 1] - prefix[first] == 0.0 {
                    return EMPTY;
                }
                // Interpolated entries lie between the touched entries' extremes.
                let entries = &key.rgba[first..=last];
                let fold = |f: fn(f64, f64) -> f64, init: f64, i: usize| {
                    entries.iter().map(|e| e[i]).fold(init, f)
                };
                [
                    key.variation(
                        [0, 1, 2].map(|i| fold(f64::min, f64::INFINITY, i)),
                        [0, 1, 2].map(|i| fold(f64::max, f64::NEG_INFINITY, i)),
                        [
                            fold(f64::min, f64::INFINITY, 3),
                            fold(f64::max, f64::NEG_INFINITY, 3),
                        ],
                        may_vanish,
                    ),
                    per_step(key.lut_slope(entries), threshold_jump),
                ]
            })
            .collect()
    }
}

/// The LUT entries `[first, last]` a density in `[d_min, d_max]` can read: LUT(d)
/// interpolates entries `floor(x)` and `floor(x) + 1` at `x = d N - 0.5`, and `margin` entries
/// below and `margin - 1` above that cover a sampler rounding `x` (1), or a lookup a little
/// past the range (2: the pre-integration table's nodes).
fn lut_entries(d_min: f64, d_max: f64, margin: usize) -> (usize, usize) {
    let n = LUT_SIZE as f64;
    let first = ((d_min * n - 0.5).clamp(0.0, n - 1.0).floor() as usize).saturating_sub(margin);
    let last = ((d_max * n - 0.5).clamp(0.0, n - 1.0).floor() as usize + margin).min(LUT_SIZE - 1);
    (first, last)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transfer::TransferFunction;

    /// Transparent up to d = 0.5, then a ramp to opaque white.
    fn opaque_above_half() -> TransferFunction {
        let point = |d, a| crate::transfer::Point { d, rgba: [a; 4] };
        TransferFunction::Points(vec![point(0.0, 0.0), point(0.5, 0.0), point(1.0, 1.0)])
    }

    fn key(scene: &Scene, pass: Pass) -> MaskKey {
        MaskKey::new(
            scene,
            pass,
            &scene.transfer_function.bake(),
            [64; 3],
            [1.0; 3],
        )
    }

    #[test]
    fn enclosed_bricks_are_the_empty_ones_no_empty_path_joins_to_the_boundary() {
        let grid = BrickGrid {
            dims: [5, 5, 5],
            ranges: vec![[0.0, 1.0]; 125],
            slopes: vec![0.0; 125],
        };
        let index = |x: usize, y: usize, z: usize| x + 5 * (y + 5 * z);
        let full = [0.1, 0.0];
        // A hollow 3^3 shell around the centre brick, everything else empty.
        let mut info = vec![EMPTY; 125];
        for z in 1..4 {
            for y in 1..4 {
                for x in 1..4 {
                    info[index(x, y, z)] = full;
                }
            }
        }
        assert_eq!(grid.enclosed_fraction(&info), 0.0, "a solid block");
        info[index(2, 2, 2)] = EMPTY;
        assert_eq!(
            grid.enclosed_fraction(&info),
            1.0 / 125.0,
            "its hollow centre"
        );
        // A hole in the shell joins the centre to the outside.
        info[index(2, 2, 1)] = EMPTY;
        assert_eq!(grid.enclosed_fraction(&info), 0.0, "a shell with a hole");
        // Diagonal neighbours do not join: only faces.
        let mut info = vec![full; 125];
        info[index(1, 1, 1)] = EMPTY;
        info[index(0, 0, 0)] = EMPTY;
        assert_eq!(grid.enclosed_fraction(&info), 1.0 / 125.0, "a corner away");
    }

    /// 1 for an empty brick, else 0.
    fn empties(grid: &BrickGrid, key: &MaskKey) -> Vec<u32> {
        grid.brick_info(key)
            .iter()
            .map(|&v| u32::from(v == EMPTY))
            .collect()
    }

    #[test]
    fn adaptive_steps_pay_only_where_half_the_samples_can_go() {
        let e = 1.0 / 255.0;
        // Constant bricks cost nothing at any stride: every one takes stride 8 (7/8 saved).
        let flat = [[0.0, 0.0]; 4];
        assert!(adaptive_pays(&flat, e, 16));
        // Bricks whose contribution may vary by 0.1: no stride fits, nothing is saved.
        let busy = [[0.1, 0.1]; 4];
        assert!(!adaptive_pays(&busy, e, 16));
        // Half flat, half busy: 7/16 saved, under the bar; empty bricks do not count.
        let half = [flat[0], flat[0], busy[0], busy[0], EMPTY, EMPTY];
        assert!(!adaptive_pays(&half, e, 16));
        assert!(adaptive_pays(&half[..2], e, 16));
        // No brick to sample: nothing to save.
        assert!(!adaptive_pays(&[EMPTY; 3], e, 16));
        // The policy that always runs them.
        assert!(AdaptivePolicy::Always.runs(adaptive_pays(&busy, e, 16)));
        assert!(!AdaptivePolicy::WherePays.runs(adaptive_pays(&busy, e, 16)));
    }

    #[test]
    fn grid_rounds_up() {
        let b = BRICK_SIDE;
        assert_eq!(grid_dims([b, b + 1, 18 * b + 13]), [1, 2, 19]);
    }

    #[test]
    fn mask_follows_tf_alpha_and_threshold() {
        let grid = BrickGrid {
            dims: [3, 1, 1],
            ranges: vec![[0.0, 0.0], [0.1, 0.3], [0.6, 0.9]],
            slopes: vec![0.0; 3],
        };
        let mut scene = Scene::builtin_default();
        // Opaque only above 0.5: the first two bricks are empty, the third is not.
        scene.transfer_function = opaque_above_half();
        assert_eq!(empties(&grid, &key(&scene, Pass::Dvr)), vec![1, 1, 0]);
        // MIP ignores the TF's alpha: only the threshold counts.
        assert_eq!(empties(&grid, &key(&scene, Pass::Mip)), vec![1, 0, 0]);
        scene.render.threshold = 0.95;
        assert_eq!(empties(&grid, &key(&scene, Pass::Mip)), vec![1, 1, 1]);
        // The identity ramp's LUT is opaque even at 0 (entry 0 holds d = 0.5 / 256), but
        // d = 0 is at the threshold 0 and adds nothing: only the all-zero brick is empty.
        scene.render.threshold = 0.0;
        scene.transfer_function = TransferFunction::default();
        assert_eq!(empties(&grid, &key(&scene, Pass::Dvr)), vec![1, 0, 0]);
        // Pre-integration: a segment from a brick below the threshold integrates the TF
        // between its ends, so only a range where the TF is 0 throughout is empty.
        scene.transfer_function = opaque_above_half();
        scene.render.threshold = 0.35;
        assert_eq!(empties(&grid, &key(&scene, Pass::Dvr)), vec![1, 1, 0]);
        assert_eq!(empties(&grid, &key(&scene, Pass::DvrPreint)), vec![1, 1, 0]);
        let point = |d, a| crate::transfer::Point { d, rgba: [a; 4] };
        scene.transfer_function = TransferFunction::Points(vec![
            point(0.0, 0.0),
            point(0.15, 0.0),
            point(0.2, 0.5),
            point(0.25, 0.0),
        ]);
        assert_eq!(empties(&grid, &key(&scene, Pass::Dvr)), vec![1, 1, 1]);
        assert_eq!(empties(&grid, &key(&scene, Pass::DvrPreint)), vec![1, 0, 1]);
    }

    #[test]
    fn a_step_across_the_threshold_is_bounded_by_the_contribution_just_above_it() {
        // One brick straddling the threshold 0.5, neighbouring voxels 0.1 apart.
        let grid = BrickGrid {
            dims: [1, 1, 1],
            ranges: vec![[0.3, 0.9]],
            slopes: vec![0.1],
        };
        let mut scene = Scene::builtin_default();
        scene.render.adaptive_error = 1.0 / 255.0;
        scene.render.threshold = 0.5;
        // Transparent up to the threshold: crossing it jumps by (almost) nothing, and the
        // slope bounds the step.
        scene.transfer_function = opaque_above_half();
        let k = key(&scene, Pass::Dvr);
        let smooth = grid.brick_info(&k)[0][1];
        assert!(k.threshold_jump() < 0.02, "{}", k.threshold_jump());
        assert!(smooth > 0.0 && f64::from(smooth) < UNBOUNDED, "{smooth}");
        // The identity ramp is half opaque at the threshold: a step across it may jump by
        // that much, on top of the slope.
        scene.transfer_function = TransferFunction::default();
        let k = key(&scene, Pass::Dvr);
        let jump = k.threshold_jump();
        assert!(jump >= k.corrected(0.49), "{jump}");
        assert!(
            f64::from(grid.brick_info(&k)[0][1]) >= jump,
            "{:?}",
            grid.brick_info(&k)
        );
        // Under lighting the normals are not bounded: still only the variation.
        scene.render.shading = Some(Default::default());
        let lit = grid.brick_info(&key(&scene, Pass::Dvr))[0][1];
        assert_eq!(f64::from(lit), UNBOUNDED);
    }

    #[test]
    fn a_range_touching_an_opaque_entry_is_not_empty() {
        // Alpha is zero up to d = 0.5 exactly, then rises: a brick reaching 0.5 can see the
        // first non-zero LUT entry through interpolation.
        let grid = BrickGrid {
            dims: [1, 1, 1],
            ranges: vec![[0.0, 0.5]],
            slopes: vec![0.0],
        };
        let mut scene = Scene::builtin_default();
        scene.transfer_function = opaque_above_half();
        assert_eq!(empties(&grid, &key(&scene, Pass::Dvr)), vec![0]);
    }
}
