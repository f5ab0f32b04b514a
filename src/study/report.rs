//! What a study concludes: the Pareto front, the stability limit per method, the winner per
//! time budget, and the files that say so (`study.csv`, `summary.md`).

use std::fmt::Write as _;
use std::path::Path;

use super::method::Method;
use super::sweep::{Floor, GroundTruth, Run};
use crate::error::{Error, Result};

/// The PSNR a method must keep to count as stable.
pub const STABLE_PSNR: f64 = 40.0;

/// The CSV header of `study.csv`.
pub const CSV_HEADER: &str = "method,step,gpu_ms_median,gpu_ms_p10,gpu_ms_p90,samples,\
samples_per_s,rmse,psnr,ssim,max_err,nan_count";

/// Indices of the runs no other run beats in both GPU time and RMSE, by increasing time.
pub fn pareto_front(runs: &[Run]) -> Vec<usize> {
    // Runs without a GPU time (CPU-only methods) are not on the front.
    let mut order: Vec<usize> = (0..runs.len())
        .filter(|&i| runs[i].gpu_ms.is_finite())
        .collect();
    order.sort_by(|&a, &b| {
        runs[a]
            .gpu_ms
            .total_cmp(&runs[b].gpu_ms)
            .then(runs[a].metrics.rmse.total_cmp(&runs[b].metrics.rmse))
    });
    let mut best = f64::INFINITY;
    let mut front = Vec::new();
    for i in order {
        let e = runs[i].metrics.rmse;
        if e < best {
            best = e;
            front.push(i);
        }
    }
    front
}

/// Why a method stops being good enough at a step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Failure {
    /// Non-finite pixels.
    NonFinite,
    /// The error grew much faster than the step (more than twice the step ratio).
    ErrorJump,
    /// PSNR fell below [`STABLE_PSNR`].
    BelowThreshold,
}

impl Failure {
    /// A short description.
    pub fn describe(self) -> &'static str {
        match self {
            Failure::NonFinite => "NaN/Inf pixels",
            Failure::ErrorJump => "error jump (RMSE grows faster than twice the step)",
            Failure::BelowThreshold => "PSNR below 40 dB",
        }
    }
}

/// A method's stability limit.
#[derive(Clone, Debug)]
pub struct Stability {
    /// The method.
    pub method: Method,
    /// The largest step such that it and every smaller studied step keep PSNR >= 40 dB.
    pub largest_ok: Option<f64>,
    /// The first studied step past that, and why it fails.
    pub failure: Option<(f64, Failure)>,
}

/// The stability limit of each method in `methods`.
pub fn stability(runs: &[Run], methods: &[Method]) -> Vec<Stability> {
    methods
        .iter()
        .map(|&method| {
            let mut mine: Vec<&Run> = runs.iter().filter(|r| r.method == method).collect();
            mine.sort_by(|a, b| a.step.total_cmp(&b.step));
            let mut largest_ok = None;
            let mut failure = None;
            let mut prev: Option<&Run> = None;
            for r in mine {
                let m = &r.metrics;
                let why = if m.nan_count > 0 {
                    Some(Failure::NonFinite)
                } else if m.psnr < STABLE_PSNR {
                    let jump = prev.is_some_and(|p| {
                        p.metrics.rmse > 0.0 && m.rmse / p.metrics.rmse > 2.0 * r.step / p.step
                    });
                    Some(if jump {
                        Failure::ErrorJump
                    } else {
                        Failure::BelowThreshold
                    })
                } else {
                    None
                };
                if let Some(why) = why {
                    failure = Some((r.step, why));
                    break;
                }
                largest_ok = Some(r.step);
                prev = Some(r);
            }
            Stability {
                method,
                largest_ok,
                failure,
            }
        })
        .collect()
}

/// For each budget (GPU ms), the run with the lowest RMSE among those that fit in it.
pub fn budget_winners(runs: &[Run], budgets: &[f64]) -> Vec<(f64, Option<usize>)> {
    budgets
        .iter()
        .map(|&b| {
            let best = (0..runs.len())
                .filter(|&i| runs[i].gpu_ms <= b)
                .min_by(|&i, &j| runs[i].metrics.rmse.total_cmp(&runs[j].metrics.rmse));
            (b, best)
        })
        .collect()
}

/// A fit counts only errors at least this many times the larger of the ground truth's estimated
/// error and the device floor: closer to them, their error is part of what is measured.
pub const FIT_FLOOR_FACTOR: f64 = 4.0;
/// A fit counts only errors up to this RMSE (40 dB, [`STABLE_PSNR`]): beyond it the error
/// saturates (narrow TF bands are missed or smeared as a whole) and no longer follows the
/// method's leading error term.
pub const FIT_SATURATION: f64 = 0.01;

/// A fitted convergence order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fit {
    /// The slope of log RMSE against log step (least squares).
    pub order: f64,
    /// The smallest and largest step fitted.
    pub steps: (f64, f64),
    /// Steps fitted.
    pub points: usize,
}

/// One method's convergence order, or why it has none.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrderFit {
    /// The method.
    pub method: Method,
    /// What the literature predicts ([`Method::expected_order`]).
    pub expected: Option<f64>,
    /// The error below which nothing is fitted: [`FIT_FLOOR_FACTOR`] times the largest of the
    /// truth's error estimate and the method's [`Floor`]s.
    pub floor: f64,
    /// The method's floors, when measured.
    pub floors: Option<Floor>,
    /// How many of its steps the floor kept out of the fit.
    pub below_floor: usize,
    /// The fit over the valid steps; `None` with fewer than 3 of them.
    pub fit: Option<Fit>,
}

/// Least-squares slope of `ln y` against `ln x`.
pub fn log_slope(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    let (sx, sy) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), &(x, y)| (a + x.ln(), b + y.ln()));
    let (mx, my) = (sx / n, sy / n);
    let (mut num, mut den) = (0.0, 0.0);
    for &(x, y) in points {
        num += (x.ln() - mx) * (y.ln() - my);
        den += (x.ln() - mx).powi(2);
    }
    num / den
}

/// Fits each method's order over the steps whose RMSE lies between its floor and
/// [`FIT_SATURATION`]; `truth_error` is the ground truth's estimated RMSE (0 when unknown),
/// `floors` the device and table floors per method at the smallest step.
pub fn fit_orders(
    runs: &[Run],
    methods: &[Method],
    truth_error: f64,
    floors: &[Floor],
) -> Vec<OrderFit> {
    methods
        .iter()
        .map(|&method| {
            let mine = floors.iter().find(|f| f.method == method).copied();
            let floor = FIT_FLOOR_FACTOR * truth_error.max(mine.map_or(0.0, |f| f.rmse()));
            let all = runs
                .iter()
                .filter(|r| r.method == method)
                .map(|r| (r.step, r.metrics.rmse));
            let below_floor = all.clone().filter(|&(_, e)| e <= floor).count();
            let mut valid: Vec<(f64, f64)> = all
                .filter(|&(_, e)| e.is_finite() && e > floor && e > 0.0 && e <= FIT_SATURATION)
                .collect();
            valid.sort_by(|a, b| a.0.total_cmp(&b.0));
            let fit = (valid.len() >= 3).then(|| Fit {
                order: log_slope(&valid),
                steps: (valid[0].0, valid[valid.len() - 1].0),
                points: valid.len(),
            });
            OrderFit {
                method,
                expected: method.expected_order(),
                floor,
                floors: mine,
                below_floor,
                fit,
            }
        })
        .collect()
}

/// Budgets spread in log scale from the fastest run's time to the slowest's (six of them).
pub fn default_budgets(runs: &[Run]) -> Vec<f64> {
    let times = runs.iter().map(|r| r.gpu_ms).filter(|t| *t > 0.0);
    let lo = times.clone().fold(f64::INFINITY, f64::min);
    let hi = times.fold(0.0, f64::max);
    if !(lo.is_finite() && hi >= lo) {
        return Vec::new();
    }
    super::sweep::log_steps(lo, hi, if hi > lo { 6 } else { 1 }).unwrap_or_default()
}

/// `study.csv`: one row per run.
pub fn csv(runs: &[Run]) -> String {
    let mut text = format!("{CSV_HEADER}\n");
    for r in runs {
        let m = &r.metrics;
        let _ = writeln!(
            text,
            "{},{:.6},{:.4},{:.4},{:.4},{},{:.0},{:.6e},{:.3},{:.5},{:.6},{}",
            r.method,
            r.step,
            r.gpu_ms,
            r.gpu_ms_p10,
            r.gpu_ms_p90,
            r.samples,
            r.samples_per_s,
            m.rmse,
            m.psnr,
            m.ssim,
            m.max_err,
            m.nan_count
        );
    }
    text
}

/// What `summary.md` needs beyond the runs.
pub struct SummaryDesc<'a> {
    /// The scene's name (file stem).
    pub scene: &'a str,
    /// The device the GPU figures come from.
    pub device: &'a str,
    /// Image size.
    pub size: (u32, u32),
    /// The ground truth.
    pub truth: &'a GroundTruth,
    /// The methods, in order.
    pub methods: &'a [Method],
    /// Milliseconds of the last pre-integration table build, when one ran.
    pub preint_build_ms: Option<f64>,
    /// The fitted orders ([`fit_orders`]).
    pub orders: &'a [OrderFit],
    /// What caps each order (`study::caps`): a sentence on the scene's boundaries and one
    /// per entry of `orders`; `None` leaves that column out.
    pub caps: Option<(String, Vec<String>)>,
}

/// `summary.md`: the stability table, the Pareto front and the winner per time budget.
pub fn summary(runs: &[Run], d: &SummaryDesc<'_>) -> String {
    let mut t = String::new();
    let _ = writeln!(t, "# Step-length study: {}\n", d.scene);
    let iso = d
        .methods
        .iter()
        .all(|m| m.mode() == crate::scene::Mode::Iso);
    if iso {
        let _ = writeln!(
            t,
            "{}x{} pixels on {}. Ground truth: the CPU reference (f64) at step {:.6} with \
             8 bisection halvings and exact f64 gradients ({:.1} s). Errors are over RGB of \
             float (RGBA32F) images.\n",
            d.size.0, d.size.1, d.device, d.truth.step, d.truth.seconds
        );
    } else if d.truth.error.is_none() {
        let _ = writeln!(
            t,
            "{}x{} pixels on {}. Ground truth: the CPU reference (f64) Riemann sum at step \
             {:.6} with opacity correction, no jitter ({:.1} s): the scene is shaded, which the \
             adaptive quadrature does not do, so this stands in for the converged image and \
             states no error of its own. Errors are over RGB of float (RGBA32F) images.\n",
            d.size.0, d.size.1, d.device, d.truth.step, d.truth.seconds
        );
    } else {
        let _ = writeln!(
            t,
            "{}x{} pixels on {}. Ground truth: the emission-absorption ray integral of the \
             opacity-corrected model by adaptive quadrature in f64 (RK4 on the pieces between \
             voxel-centre planes, refined from sub-step {:.6} until two refinements agree to \
             {:.0e} per unit length; {:.1} s). Its estimated error (RMSE against the coarser \
             refinement, a conservative bound) is **{:.1e}**. Errors are over RGB of float \
             (RGBA32F) images.\n",
            d.size.0,
            d.size.1,
            d.device,
            d.truth.step,
            super::sweep::TRUTH_TOLERANCE,
            d.truth.seconds,
            d.truth.error.unwrap_or(0.0)
        );
    }
    if d.methods
        .iter()
        .any(|m| matches!(m, Method::Plain | Method::PlainJitter))
    {
        t.push_str(
            "The plain method converges to a different image: without opacity correction each \
             sample adds the TF's full opacity, so opacity per unit length grows with the sample \
             count and the image gets more opaque as the step shrinks. Its error against the \
             opacity-corrected ground truth therefore stops falling (or grows) at small steps; \
             the charts show it as it is.\n\n",
        );
    }
    if let Some(ms) = d.preint_build_ms {
        let _ = writeln!(
            t,
            "Pre-integration table ({n}x{n} RGBA32F) built on the CPU in {ms:.1} ms per step.\n",
            n = crate::transfer::preint::PREINT_SIZE
        );
    }
    if !d.orders.is_empty() && !iso {
        t.push_str(&orders_table(d.orders, d.caps.as_ref()));
    }
    t.push_str("## Stability: the largest step that keeps PSNR >= 40 dB\n\n");
    t.push_str("| method | largest step with PSNR >= 40 dB | fails at | why |\n");
    t.push_str("| --- | --- | --- | --- |\n");
    for s in stability(runs, d.methods) {
        let ok = s
            .largest_ok
            .map_or("none (below 40 dB at every step)".to_string(), |v| {
                format!("{v:.5}")
            });
        let (at, why) = s
            .failure
            .map_or(("-".into(), "keeps 40 dB at every step"), |f| {
                (format!("{:.5}", f.0), f.1.describe())
            });
        let _ = writeln!(t, "| {} | {ok} | {at} | {why} |", s.method);
    }
    t.push_str("\n## Pareto front (GPU time against RMSE)\n\n");
    t.push_str(
        "| GPU ms (median) | method | step | RMSE | PSNR dB |\n| --- | --- | --- | --- | --- |\n",
    );
    for i in pareto_front(runs) {
        let r = &runs[i];
        let _ = writeln!(
            t,
            "| {:.2} | {} | {:.5} | {:.2e} | {:.1} |",
            r.gpu_ms, r.method, r.step, r.metrics.rmse, r.metrics.psnr
        );
    }
    t.push_str("\n## Winner per time budget\n\n");
    t.push_str("| budget (GPU ms) | best method | step | PSNR dB |\n| --- | --- | --- | --- |\n");
    for (b, w) in budget_winners(runs, &default_budgets(runs)) {
        match w {
            Some(i) => {
                let r = &runs[i];
                let _ = writeln!(
                    t,
                    "| {b:.2} | {} | {:.5} | {:.1} |",
                    r.method, r.step, r.metrics.psnr
                );
            }
            None => {
                let _ = writeln!(t, "| {b:.2} | (nothing this fast) | - | - |");
            }
        }
    }
    t
}

/// The convergence-order section of `summary.md`, with what caps each order where `caps`
/// (a note, then one sentence per order) says it.
pub fn orders_table(orders: &[OrderFit], caps: Option<&(String, Vec<String>)>) -> String {
    let mut t = String::from("## Convergence order (RMSE against step)\n\n");
    let _ = writeln!(
        t,
        "Fitted by least squares of log RMSE against log step over the steps whose RMSE is \
         above the floor ({FIT_FLOOR_FACTOR} times the largest of the truth's estimated error, \
         the method's device floor, its GPU image against the CPU reference of the same method \
         at the smallest step, and for table pre-integration the table floor, the CPU table \
         image against the same linear model integrated without a table) and at most \
         {FIT_SATURATION} (40 dB; beyond it the error saturates). Fewer than 3 such steps: no \
         order is quoted.\n"
    );
    if let Some((note, _)) = caps {
        let _ = writeln!(t, "{note}\n");
    }
    t.push_str(
        "| method | expected | fitted order | steps fitted | device floor | table floor | \
         fit floor | what caps it |\n| --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for (i, o) in orders.iter().enumerate() {
        let expected = o.expected.map_or("-".to_string(), |e| format!("{e:.0}"));
        let (order, range) = match o.fit {
            Some(f) => (
                format!("{:.2}", f.order),
                format!("{:.5} to {:.5} ({} steps)", f.steps.0, f.steps.1, f.points),
            ),
            None => ("-".to_string(), "fewer than 3 valid steps".to_string()),
        };
        let device = o.floors.map_or("-".into(), |f| format!("{:.1e}", f.device));
        let table = o
            .floors
            .and_then(|f| f.table)
            .map_or("-".into(), |v| format!("{v:.1e}"));
        let cap = caps.and_then(|(_, c)| c.get(i)).map_or("-", String::as_str);
        let _ = writeln!(
            t,
            "| {} | {expected} | {order} | {range} | {device} | {table} | {:.1e} | {cap} |",
            o.method, o.floor
        );
    }
    t.push('\n');
    t
}

/// Writes `text` to `path`.
///
/// # Errors
/// [`Error::Io`].
pub fn write(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::Frame;
    use crate::study::metrics::{Metrics, psnr};

    fn run(method: Method, step: f64, ms: f64, rmse: f64) -> Run {
        Run {
            method,
            step,
            gpu_ms: ms,
            gpu_ms_p10: ms,
            gpu_ms_p90: ms,
            samples: 1,
            samples_per_s: 1.0,
            metrics: Metrics {
                rmse,
                psnr: psnr(rmse),
                max_err: rmse,
                ssim: 1.0,
                nan_count: 0,
            },
            frame: Frame::filled(1, 1, [0.0; 4]),
        }
    }

    #[test]
    fn pareto_front_keeps_only_non_dominated_points() {
        let runs = vec![
            run(Method::Plain, 0.04, 1.0, 0.05),
            run(Method::Corrected, 0.04, 1.1, 0.02),
            run(Method::Plain, 0.02, 2.0, 0.03), // dominated by the corrected run
            run(Method::Preintegrated, 0.04, 1.5, 0.005),
        ];
        assert_eq!(pareto_front(&runs), vec![0, 1, 3]);
        let w = budget_winners(&runs, &[0.5, 1.05, 1.2, 10.0]);
        assert_eq!(
            w.iter().map(|x| x.1).collect::<Vec<_>>(),
            [None, Some(0), Some(1), Some(3)]
        );
    }

    #[test]
    fn stability_finds_the_limit_and_the_reason() {
        // 40 dB is RMSE 0.01.
        let runs = vec![
            run(Method::Corrected, 0.01, 4.0, 0.002),
            run(Method::Corrected, 0.02, 2.0, 0.004),
            run(Method::Corrected, 0.04, 1.0, 0.03), // x7.5 for a x2 step: a jump
            run(Method::Plain, 0.01, 4.0, 0.02),
        ];
        let s = stability(&runs, &[Method::Corrected, Method::Plain]);
        assert_eq!(s[0].largest_ok, Some(0.02));
        assert_eq!(s[0].failure, Some((0.04, Failure::ErrorJump)));
        assert_eq!(s[1].largest_ok, None);
        assert_eq!(s[1].failure, Some((0.01, Failure::BelowThreshold)));
    }

    #[test]
    fn orders_are_fitted_only_between_the_floor_and_saturation() {
        // Error h^2 / 8 above a truth error of 1e-6: the floor (4e-6) drops the smallest
        // step, saturation (0.01) the largest.
        let steps = [0.001, 0.008, 0.01, 0.02, 0.04, 0.3];
        let runs: Vec<Run> = steps
            .iter()
            .map(|&h| run(Method::Preintegrated, h, 1.0, h * h / 8.0))
            .collect();
        let fits = fit_orders(&runs, &[Method::Preintegrated, Method::Plain], 1e-6, &[]);
        let f = fits[0].fit.expect("a fit");
        assert!((f.order - 2.0).abs() < 1e-9, "{f:?}");
        assert_eq!((f.steps, f.points), ((0.008, 0.04), 4));
        assert_eq!(fits[0].expected, Some(2.0));
        assert!(fits[1].fit.is_none(), "no plain runs: no fit");
        // A device floor above the truth's error raises the cut.
        let fits = fit_orders(
            &runs,
            &[Method::Preintegrated],
            1e-6,
            &[Floor {
                method: Method::Preintegrated,
                device: 2.5e-6,
                table: None,
            }],
        );
        assert_eq!(fits[0].fit.map(|f| f.points), Some(3));
    }

    #[test]
    fn csv_has_a_row_per_run_with_every_column() {
        let runs = vec![run(Method::Plain, 0.01, 1.0, 0.1)];
        let text = csv(&runs);
        let lines: Vec<_> = text.lines().collect();
        assert_eq!(lines.len(), 2);
        let cols = CSV_HEADER.split(',').count();
        assert_eq!(cols, 12);
        assert_eq!(lines[1].split(',').count(), cols);
    }
}
