//! GPU timings of repeated dispatches: median and spread.

/// GPU timings of repeated dispatches of one pass.
#[derive(Clone, Debug)]
pub struct Timing {
    /// Milliseconds per dispatch, in the order they ran (warm-up excluded).
    pub ms: Vec<f64>,
    /// Samples one dispatch takes, over all pixels.
    pub samples: u64,
}

impl Timing {
    /// The median of `ms`.
    pub fn median_ms(&self) -> f64 {
        percentile(&self.ms, 0.5)
    }

    /// The 10th percentile of `ms` (the spread's low end).
    pub fn p10_ms(&self) -> f64 {
        percentile(&self.ms, 0.1)
    }

    /// The 90th percentile of `ms` (the spread's high end).
    pub fn p90_ms(&self) -> f64 {
        percentile(&self.ms, 0.9)
    }

    /// Samples per second at the median time.
    pub fn samples_per_second(&self) -> f64 {
        self.samples as f64 / (self.median_ms() / 1e3)
    }
}

/// The `q` quantile (0..=1) of `values` by linear interpolation; NaN when empty.
pub fn percentile(values: &[f64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let x = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (i, w) = (x.floor() as usize, x - x.floor());
    let j = (i + 1).min(v.len() - 1);
    v[i] + w * (v[j] - v[i])
}
