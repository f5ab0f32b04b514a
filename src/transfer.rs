//! Transfer functions: density to colour and opacity, and the LUT the passes sample (SPEC §4).
//!
//! A [`TransferFunction`] is either piecewise linear `points` or the lab's piecewise constant
//! `intervals`. Both are baked into an N = 256 entry LUT whose entry `i` holds the function at
//! `(i + 0.5) / N`; [`Lut::sample`] is the linear, clamp-to-edge lookup a 1D texture does. No
//! Vulkan. Pre-integration tables, integrals of the LUT over ray segments, are in [`preint`].

pub mod auto;
pub mod preint;
pub mod presets;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, readable};

/// LUT entries (SPEC §4).
pub const LUT_SIZE: usize = 256;

/// One control point of a piecewise linear transfer function.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Point {
    /// Density in [0, 1].
    pub d: f64,
    /// Colour and opacity, each in [0, 1].
    pub rgba: [f64; 4],
}

/// One interval of the lab's piecewise constant transfer function.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Interval {
    /// This interval covers densities from the previous `upto` (or 0) up to this one.
    pub upto: f64,
    /// Colour and opacity, each in [0, 1].
    pub rgba: [f64; 4],
}

/// Density to RGBA.
///
/// A scene may also name a preset, `{"preset": "ct-bone"}` (see [`presets`]); it is expanded
/// on reading, so a saved scene holds the preset's points.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(
    rename_all = "snake_case",
    deny_unknown_fields,
    try_from = "TransferFunctionFile"
)]
pub enum TransferFunction {
    /// Piecewise linear between sorted points; the first at d = 0, the last at d = 1.
    Points(Vec<Point>),
    /// Piecewise constant; `upto` increasing, the last 1.
    Intervals(Vec<Interval>),
}

/// What a scene file may hold under `transfer_function`: the two forms or a preset's name.
#[derive(Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
enum TransferFunctionFile {
    Points(Vec<Point>),
    Intervals(Vec<Interval>),
    Preset(String),
}

impl TryFrom<TransferFunctionFile> for TransferFunction {
    type Error = String;

    fn try_from(file: TransferFunctionFile) -> std::result::Result<Self, String> {
        match file {
            TransferFunctionFile::Points(p) => Ok(TransferFunction::Points(p)),
            TransferFunctionFile::Intervals(i) => Ok(TransferFunction::Intervals(i)),
            TransferFunctionFile::Preset(name) => presets::lookup(&name),
        }
    }
}

impl Default for TransferFunction {
    /// The identity ramp: black and transparent at 0, white and opaque at 1.
    fn default() -> Self {
        TransferFunction::Points(vec![
            Point {
                d: 0.0,
                rgba: [0.0; 4],
            },
            Point {
                d: 1.0,
                rgba: [1.0; 4],
            },
        ])
    }
}

fn point(d: f64, rgba: [f64; 4]) -> Point {
    Point { d, rgba }
}

impl TransferFunction {
    /// Coloured, semi-transparent bands that show the shells of a smooth field (the built-in
    /// default scene's transfer function).
    pub fn default_banded() -> Self {
        TransferFunction::Points(vec![
            point(0.0, [0.0, 0.0, 0.0, 0.0]),
            point(0.30, [0.0, 0.0, 0.0, 0.0]),
            point(0.36, [0.15, 0.35, 0.9, 0.05]),
            point(0.42, [0.0, 0.0, 0.0, 0.0]),
            point(0.52, [0.0, 0.0, 0.0, 0.0]),
            point(0.58, [0.95, 0.55, 0.15, 0.12]),
            point(0.64, [0.0, 0.0, 0.0, 0.0]),
            point(0.74, [0.0, 0.0, 0.0, 0.0]),
            point(0.80, [1.0, 0.95, 0.85, 0.25]),
            point(1.0, [1.0, 1.0, 1.0, 0.5]),
        ])
    }

    /// Checks sorting, end points and ranges.
    ///
    /// # Errors
    /// [`Error::Scene`] naming `transfer_function.<kind>[i].<field>`.
    pub fn validate(&self) -> Result<()> {
        let rgba_ok = |key: String, rgba: &[f64; 4]| -> Result<()> {
            for (c, v) in rgba.iter().enumerate() {
                if !(v.is_finite() && (0.0..=1.0).contains(v)) {
                    return Err(Error::scene(
                        format!("{key}.rgba[{c}]"),
                        format!("{} is outside [0, 1]", readable(*v)),
                    ));
                }
            }
            Ok(())
        };
        match self {
            TransferFunction::Points(points) => {
                if points.len() < 2 {
                    return Err(Error::scene(
                        "transfer_function.points",
                        "needs at least two points (at d = 0 and d = 1)",
                    ));
                }
                for (i, p) in points.iter().enumerate() {
                    let key = format!("transfer_function.points[{i}]");
                    if !(p.d.is_finite() && (0.0..=1.0).contains(&p.d)) {
                        return Err(Error::scene(
                            format!("{key}.d"),
                            format!("{} is outside [0, 1]", readable(p.d)),
                        ));
                    }
                    if i > 0 && p.d < points[i - 1].d {
                        return Err(Error::scene(
                            format!("{key}.d"),
                            format!(
                                "{} is below the previous point's {}: points must be sorted by d",
                                readable(p.d),
                                readable(points[i - 1].d)
                            ),
                        ));
                    }
                    rgba_ok(key, &p.rgba)?;
                }
                if points[0].d != 0.0 {
                    return Err(Error::scene(
                        "transfer_function.points[0].d",
                        format!(
                            "{} must be 0: the first point is at d = 0",
                            readable(points[0].d)
                        ),
                    ));
                }
                let last = points.len() - 1;
                if points[last].d != 1.0 {
                    return Err(Error::scene(
                        format!("transfer_function.points[{last}].d"),
                        format!(
                            "{} must be 1: the last point is at d = 1",
                            readable(points[last].d)
                        ),
                    ));
                }
            }
            TransferFunction::Intervals(intervals) => {
                if intervals.is_empty() {
                    return Err(Error::scene(
                        "transfer_function.intervals",
                        "needs at least one interval",
                    ));
                }
                let mut previous = 0.0;
                for (i, iv) in intervals.iter().enumerate() {
                    let key = format!("transfer_function.intervals[{i}]");
                    if !(iv.upto.is_finite() && iv.upto > previous && iv.upto <= 1.0) {
                        return Err(Error::scene(
                            format!("{key}.upto"),
                            format!(
                                "{} is outside ({}, 1]: `upto` must increase",
                                readable(iv.upto),
                                readable(previous)
                            ),
                        ));
                    }
                    previous = iv.upto;
                    rgba_ok(key, &iv.rgba)?;
                }
                let last = intervals.len() - 1;
                if intervals[last].upto != 1.0 {
                    return Err(Error::scene(
                        format!("transfer_function.intervals[{last}].upto"),
                        format!(
                            "{} must be 1: the last interval ends at 1",
                            readable(intervals[last].upto)
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The transfer function's exact value at density `d` (clamped to [0, 1]).
    pub fn eval(&self, d: f64) -> [f64; 4] {
        let d = d.clamp(0.0, 1.0);
        match self {
            TransferFunction::Points(points) => {
                // The first segment whose right end reaches d; validation guarantees d in range.
                let i = points
                    .windows(2)
                    .position(|w| d <= w[1].d)
                    .unwrap_or(points.len().saturating_sub(2));
                let (a, b) = (&points[i], &points[i + 1]);
                let span = b.d - a.d;
                let w = if span > 0.0 { (d - a.d) / span } else { 1.0 };
                std::array::from_fn(|c| a.rgba[c] + w * (b.rgba[c] - a.rgba[c]))
            }
            TransferFunction::Intervals(intervals) => intervals
                .iter()
                .find(|iv| d <= iv.upto)
                .or(intervals.last())
                .map_or([0.0; 4], |iv| iv.rgba),
        }
    }

    /// Bakes the LUT: entry `i` holds the function at `(i + 0.5) / N`.
    pub fn bake(&self) -> Lut {
        Lut {
            entries: (0..LUT_SIZE)
                .map(|i| self.eval((i as f64 + 0.5) / LUT_SIZE as f64))
                .collect(),
        }
    }
}

/// The baked transfer function, as the GPU's 1D texture holds it.
#[derive(Clone, Debug, PartialEq)]
pub struct Lut {
    /// `LUT_SIZE` RGBA entries.
    pub entries: Vec<[f64; 4]>,
}

impl Lut {
    /// Linear, clamp-to-edge lookup at texel coordinate `d * N - 0.5` (SPEC §4).
    pub fn sample(&self, d: f64) -> [f64; 4] {
        let n = self.entries.len();
        let x = (d * n as f64 - 0.5).clamp(0.0, (n - 1) as f64);
        // `x` is clamped to [0, n - 1] (NaN casts to 0 either way), so the cast is its floor,
        // without a call to libm's floor.
        let i = (x as usize).min(n - 1);
        let j = (i + 1).min(n - 1);
        let w = x - i as f64;
        let (a, b) = (self.entries[i], self.entries[j]);
        std::array::from_fn(|c| a[c] + w * (b[c] - a[c]))
    }

    /// The densities at most this get opacity exactly 0 from the GPU's lookup, whatever its
    /// filter weights: those whose texel coordinate lies a texel or more below the first entry
    /// with opacity, so both entries it blends have none. -1 when the first entry has opacity,
    /// 2 when none has.
    pub fn clear_below(&self) -> f64 {
        match self.entries.iter().position(|e| e[3] > 0.0) {
            Some(0) => -1.0,
            Some(j) => (j - 1) as f64 / self.entries.len() as f64,
            None => 2.0,
        }
    }

    /// The entries as f32 RGBA, for upload.
    pub fn to_f32(&self) -> Vec<[f32; 4]> {
        self.entries.iter().map(|e| e.map(|v| v as f32)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clear_below_bounds_the_densities_of_no_opacity() {
        let lut = TransferFunction::Points(vec![
            point(0.0, [0.5, 0.5, 0.5, 0.0]),
            point(0.3, [0.5, 0.5, 0.5, 0.0]),
            point(0.5, [1.0, 1.0, 1.0, 0.5]),
            point(1.0, [1.0, 1.0, 1.0, 1.0]),
        ])
        .bake();
        let clear = lut.clear_below();
        // Entry i is at (i + 0.5) / 256: the first with opacity is the first past 0.3.
        let first = lut
            .entries
            .iter()
            .position(|e| e[3] > 0.0)
            .expect("opacity");
        assert_eq!(clear, (first - 1) as f64 / 256.0);
        // Every density up to the bound reads opacity 0, whatever the weight between the two
        // entries it blends (the GPU's are fixed point): both have none.
        for i in 0..=1000 {
            let d = clear * i as f64 / 1000.0;
            let x = (d * 256.0 - 0.5).clamp(0.0, 255.0);
            let lo = x.floor() as usize;
            assert_eq!(
                lut.entries[lo][3] + lut.entries[(lo + 1).min(255)][3],
                0.0,
                "d {d}"
            );
        }
        // Two texels further the lookup has opacity: the bound is not far below the truth.
        assert!(lut.sample(clear + 2.0 / 256.0)[3] > 0.0);
        // Opacity from the first entry: nothing is clear; none anywhere: everything is.
        assert_eq!(TransferFunction::default().bake().clear_below(), -1.0);
        let none = TransferFunction::Points(vec![
            point(0.0, [1.0, 1.0, 1.0, 0.0]),
            point(1.0, [1.0, 1.0, 1.0, 0.0]),
        ]);
        assert_eq!(none.bake().clear_below(), 2.0);
    }

    #[test]
    fn points_interpolate_and_lut_matches_at_centres() {
        let tf = TransferFunction::default();
        assert_eq!(tf.eval(0.25), [0.25; 4]);
        let lut = tf.bake();
        // At a texel centre the lookup returns the entry exactly.
        let d = 10.5 / 256.0;
        assert!((lut.sample(d)[3] - d).abs() < 1e-12);
        // Clamped below the first centre.
        assert_eq!(lut.sample(0.0), lut.entries[0]);
        assert_eq!(lut.sample(1.0), lut.entries[255]);
    }

    #[test]
    fn intervals_are_piecewise_constant() {
        let tf = TransferFunction::Intervals(vec![
            Interval {
                upto: 0.3,
                rgba: [1.0, 0.0, 0.0, 0.0],
            },
            Interval {
                upto: 1.0,
                rgba: [0.0, 1.0, 0.0, 1.0],
            },
        ]);
        tf.validate().unwrap();
        assert_eq!(tf.eval(0.1), [1.0, 0.0, 0.0, 0.0]);
        assert_eq!(tf.eval(0.31), [0.0, 1.0, 0.0, 1.0]);
    }

    #[test]
    fn validation_names_the_key() {
        let tf = TransferFunction::Points(vec![
            point(0.0, [0.0; 4]),
            point(0.7, [0.0; 4]),
            point(0.5, [0.0; 4]),
            point(1.0, [0.0; 4]),
        ]);
        let e = tf.validate().unwrap_err().to_string();
        assert!(e.contains("transfer_function.points[2].d"), "{e}");
        let tf =
            TransferFunction::Points(vec![point(0.0, [0.0; 4]), point(0.9, [0.0, 0.0, 2.0, 0.0])]);
        let e = tf.validate().unwrap_err().to_string();
        assert!(e.contains("points[1].rgba[2]"), "{e}");
    }
}
