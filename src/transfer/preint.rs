//! Pre-integration tables (SPEC §4): the transfer function integrated over one ray segment.
//!
//! # The model
//!
//! The absorption model is the one the opacity-corrected method converges to. A TF opacity
//! `α(d)` is meant per `Δref` (the scene's `render.opacity_correction.reference_step`; without
//! opacity correction, the step itself, so the table then agrees with the plain method on a
//! constant density). That defines an extinction `τ(d) = -ln(1 - α(d)) / Δref` and an emission
//! `τ(d) c(d)` with `c` the TF's colour. Along a segment of length `Δ` (the step) between a
//! front sample of density `d_f` and a back sample `d_b`, density is taken linear,
//! `d(w) = d_f + w (d_b - d_f)` for `w` in [0, 1], and the segment's opacity and premultiplied
//! colour are
//!
//! ```text
//! α(d_f, d_b) = 1 - exp(-Δ ∫₀¹ τ(d(w)) dw)
//! C(d_f, d_b) = Δ ∫₀¹ τ(d(w)) c(d(w)) exp(-Δ ∫₀ʷ τ(d(v)) dv) dw
//! ```
//!
//! the emission-absorption integral with the segment's own attenuation (no "no
//! self-attenuation" shortcut). It is evaluated with `M` midpoint sub-segments, each composited
//! exactly for its constant density: `α_k = 1 - (1 - α(d_k))^(Δ / (M Δref))`,
//! `C += T c(d_k) α_k`, `T *= 1 - α_k`. `M` grows with `|d_b - d_f|` so every LUT texel the
//! segment crosses gets at least two sub-segments. On the diagonal (`d_f = d_b`) the entry is
//! exactly the opacity-corrected point sample, `α = 1 - (1 - α(d))^(Δ / Δref)`.
//!
//! The TF is read through the baked [`Lut`] (as every other method reads it), so the table and
//! the point methods see the same function.
//!
//! # The table
//!
//! `PREINT_SIZE²` entries, front density along x, back density along y; entry `(i, j)` holds
//! `d_f = i / (n - 1)`, `d_b = j / (n - 1)`, so 0 and 1 are texel centres. [`PreintTable::sample`]
//! is the bilinear, clamp-to-edge lookup a linear sampler does at texel coordinate
//! `d (n - 1)`, i.e. normalized coordinate `(d (n - 1) + 0.5) / n`. No Vulkan.

use rayon::prelude::*;

use super::{LUT_SIZE, Lut};

/// Entries per side of the table: 513 puts a table node on every knot of the 256-entry LUT
/// (`(i + 0.5) / 256` is node `2 i + 1` of 512 intervals), so bilinear lookups never straddle a
/// kink of the TF's extinction, and halves the spacing; its interpolation error, a floor of the
/// method independent of the step, falls about 8x against 256 entries on the smooth sphere
/// study (7.7e-6 to 1.0e-6 RMSE at step 0.005; `docs/studies/README.md`).
pub const PREINT_SIZE: usize = 2 * LUT_SIZE + 1;

/// Sub-segments at least, for segments of (nearly) constant density.
const MIN_SUBSTEPS: usize = 4;

/// The integrated colour and opacity of one segment for every (front, back) density pair.
#[derive(Clone, Debug, PartialEq)]
pub struct PreintTable {
    /// Entries per side.
    pub size: usize,
    /// The segment length `Δ` (world units) it was built for.
    pub step: f64,
    /// The `Δref` the TF's opacity is meant for.
    pub reference_step: f64,
    /// `size * size` premultiplied RGBA, row `j` (back density) after row `j - 1`.
    pub entries: Vec<[f64; 4]>,
}

impl PreintTable {
    /// Builds the table for `lut` over segments of length `step`, the TF's opacity meant per
    /// `reference_step` (both > 0; the scene check guarantees it).
    pub fn build(lut: &Lut, step: f64, reference_step: f64) -> PreintTable {
        PreintTable::build_sized(lut, step, reference_step, PREINT_SIZE)
    }

    /// [`PreintTable::build`] with `size` entries per side (at least 2), for measuring how the
    /// table's resolution bounds the method's error.
    pub fn build_sized(lut: &Lut, step: f64, reference_step: f64, size: usize) -> PreintTable {
        let n = size.max(2);
        let entries: Vec<[f64; 4]> = (0..n)
            .into_par_iter()
            .flat_map_iter(|j| (0..n).map(move |i| (i, j)))
            .map(|(i, j)| {
                let (df, db) = (density(i, n), density(j, n));
                segment(lut, df, db, step / reference_step)
            })
            .collect();
        PreintTable {
            size: n,
            step,
            reference_step,
            entries,
        }
    }

    /// Whether this table was built for `step` and `reference_step` (the LUT is the caller's
    /// part of the key).
    pub fn is_for(&self, step: f64, reference_step: f64) -> bool {
        self.step == step && self.reference_step == reference_step
    }

    /// Bilinear, clamp-to-edge lookup at front density `df` and back density `db`.
    pub fn sample(&self, df: f64, db: f64) -> [f64; 4] {
        let n = self.size;
        let last = (n - 1) as f64;
        let axis = |d: f64| {
            let x = (d * last).clamp(0.0, last);
            let i = (x.floor() as usize).min(n - 1);
            (i, (i + 1).min(n - 1), x - i as f64)
        };
        let (i0, i1, wx) = axis(df);
        let (j0, j1, wy) = axis(db);
        let e = |i: usize, j: usize| self.entries[j * n + i];
        let (a, b, c, d) = (e(i0, j0), e(i1, j0), e(i0, j1), e(i1, j1));
        std::array::from_fn(|k| {
            let lo = a[k] + wx * (b[k] - a[k]);
            let hi = c[k] + wx * (d[k] - c[k]);
            lo + wy * (hi - lo)
        })
    }

    /// The entries as f32 RGBA, for upload.
    pub fn to_f32(&self) -> Vec<[f32; 4]> {
        self.entries.iter().map(|e| e.map(|v| v as f32)).collect()
    }
}

/// The density of table entry `i` of `n`.
fn density(i: usize, n: usize) -> f64 {
    i as f64 / (n - 1) as f64
}

/// One segment from `df` to `db` whose length is `exponent` reference steps: premultiplied
/// colour and opacity (the module's formula, by midpoint sub-segments).
pub fn segment(lut: &Lut, df: f64, db: f64, exponent: f64) -> [f64; 4] {
    composite(lut, df, db, exponent, substeps(df, db))
}

/// The most sub-segments a partial segment takes (`glsl/dvr_preint.comp` uses the same cap).
pub const PARTIAL_MAX_SUBSTEPS: usize = 32;

/// A partial segment (SPEC §4: from a ray's entry to its first sample, from its last sample to
/// its exit, and where the clip plane cuts a segment) from `df` to `db` over its own length,
/// `exponent` reference steps: the table's formula evaluated for that length, not the table's
/// entry for a full step (whose self-attenuation belongs to another length). A ray has at most
/// a few such segments, so they are integrated directly: the midpoint sub-segments of
/// [`segment`], at most [`PARTIAL_MAX_SUBSTEPS`] of them. Its error is third order in the
/// segment's length, as a full segment's; `glsl/dvr_preint.comp` does the same in f32.
pub fn partial_segment(lut: &Lut, df: f64, db: f64, exponent: f64) -> [f64; 4] {
    let m = substeps(df, db).min(PARTIAL_MAX_SUBSTEPS);
    composite(lut, df, db, exponent, m)
}

/// Sub-segments for a segment from `df` to `db`: two per LUT texel crossed (the LUT is linear
/// inside a texel, so the midpoint rule's error there is second order in the sub-segment
/// length), at least [`MIN_SUBSTEPS`].
fn substeps(df: f64, db: f64) -> usize {
    let crossed = ((db - df).abs() * LUT_SIZE as f64).ceil() as usize;
    (2 * crossed).max(MIN_SUBSTEPS)
}

/// `m` midpoint sub-segments of a segment from `df` to `db`, `exponent` reference steps long,
/// each composited exactly for its constant density.
fn composite(lut: &Lut, df: f64, db: f64, exponent: f64, m: usize) -> [f64; 4] {
    let sub_exponent = exponent / m as f64;
    let mut color = [0.0; 3];
    let mut transmit = 1.0;
    for k in 0..m {
        let w = (k as f64 + 0.5) / m as f64;
        let c = lut.sample(df + w * (db - df));
        let a = 1.0 - (1.0 - c[3]).max(0.0).powf(sub_exponent);
        for (acc, ch) in color.iter_mut().zip(c) {
            *acc += transmit * ch * a;
        }
        transmit *= 1.0 - a;
    }
    [color[0], color[1], color[2], 1.0 - transmit]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transfer::{Point, TransferFunction};

    fn peak() -> Lut {
        TransferFunction::Points(vec![
            Point {
                d: 0.0,
                rgba: [0.0; 4],
            },
            Point {
                d: 0.48,
                rgba: [0.0; 4],
            },
            Point {
                d: 0.5,
                rgba: [1.0, 0.5, 0.2, 0.9],
            },
            Point {
                d: 0.52,
                rgba: [0.0; 4],
            },
            Point {
                d: 1.0,
                rgba: [0.0; 4],
            },
        ])
        .bake()
    }

    #[test]
    fn the_diagonal_is_the_opacity_corrected_point_sample() {
        let lut = peak();
        let table = PreintTable::build(&lut, 0.02, 0.01);
        for i in [0, 100, 127, 128, 200, 255] {
            let d = density(i, PREINT_SIZE);
            let c = lut.sample(d);
            let a = 1.0 - (1.0 - c[3]).powf(2.0);
            let e = table.sample(d, d);
            assert!((e[3] - a).abs() < 1e-9, "alpha at {d}: {} vs {a}", e[3]);
            for k in 0..3 {
                assert!((e[k] - c[k] * a).abs() < 1e-9, "colour {k} at {d}");
            }
        }
    }

    #[test]
    fn a_segment_across_a_peak_sees_it() {
        // Both ends transparent, the peak in between: point sampling sees nothing, the table
        // sees the peak.
        let lut = peak();
        let table = PreintTable::build(&lut, 0.01, 0.01);
        let e = table.sample(0.3, 0.7);
        assert!(e[3] > 0.01, "{e:?}");
        assert_eq!(lut.sample(0.3)[3] + lut.sample(0.7)[3], 0.0);
        // Symmetric in opacity (attenuation order changes only the colour).
        let r = table.sample(0.7, 0.3);
        assert!((e[3] - r[3]).abs() < 1e-9);
    }

    #[test]
    fn two_half_segments_compose_to_one() {
        // The table's segment must equal two half-length segments composited front to back.
        let lut = TransferFunction::default_banded().bake();
        let (df, db) = (0.3, 0.9);
        let dm = 0.5 * (df + db);
        let whole = segment(&lut, df, db, 2.0);
        let a = segment(&lut, df, dm, 1.0);
        let b = segment(&lut, dm, db, 1.0);
        let alpha = a[3] + (1.0 - a[3]) * b[3];
        assert!((whole[3] - alpha).abs() < 1e-4, "{} vs {alpha}", whole[3]);
        for k in 0..3 {
            let c = a[k] + (1.0 - a[3]) * b[k];
            assert!(
                (whole[k] - c).abs() < 1e-4,
                "channel {k}: {} vs {c}",
                whole[k]
            );
        }
    }

    #[test]
    fn a_partial_segment_is_integrated_over_its_own_length() {
        // Two partial halves composite to the whole segment; the full-step entry with its
        // depth scaled would not (its self-attenuation is that of the full length).
        let lut = TransferFunction::default_banded().bake();
        let (df, db) = (0.55, 0.6);
        let dm = 0.5 * (df + db);
        let whole = partial_segment(&lut, df, db, 2.0);
        let a = partial_segment(&lut, df, dm, 1.0);
        let b = partial_segment(&lut, dm, db, 1.0);
        assert!((whole[3] - (a[3] + (1.0 - a[3]) * b[3])).abs() < 1e-4);
        for k in 0..3 {
            let c = a[k] + (1.0 - a[3]) * b[k];
            assert!(
                (whole[k] - c).abs() < 1e-4,
                "channel {k}: {} vs {c}",
                whole[k]
            );
        }
        // Where the cap does not bind it is the table's formula.
        assert_eq!(
            partial_segment(&lut, df, db, 0.7),
            segment(&lut, df, db, 0.7)
        );
    }

    #[test]
    fn opaque_entries_stay_finite() {
        let lut = TransferFunction::default().bake();
        let table = PreintTable::build(&lut, 0.05, 0.001);
        assert!(table.entries.iter().flatten().all(|v| v.is_finite()));
        assert!(table.sample(1.0, 1.0)[3] > 0.999);
    }
}
