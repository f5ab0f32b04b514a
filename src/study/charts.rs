//! The study's charts, drawn with plotters as PNG and SVG.
//!
//! Three charts: PSNR against step (log x), with the 40 dB line and each method's failure step
//! marked; RMSE against step (log-log) with the expected slopes 1, 2 and 3, the ground truth's
//! estimated error and each method's fitted order; RMSE against GPU time (log-log), one curve
//! per method, the Pareto front dashed.
//! Text needs a TrueType font, loaded at run time from `VKVOL_FONT` or DejaVu Sans (Debian's
//! `fonts-dejavu-core`); without one the charts are drawn without any text, and
//! [`font_status`] says why.

use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::method::Method;
use super::report::{FIT_SATURATION, OrderFit, STABLE_PSNR, pareto_front, stability};
use super::sweep::Run;
use crate::error::{Error, Result};

/// Where the font is looked for when `VKVOL_FONT` is not set.
pub const DEFAULT_FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";
/// Chart size in pixels (PNG) and user units (SVG).
const SIZE: (u32, u32) = (900, 600);
/// Highest PSNR drawn: identical images have infinite PSNR.
const PSNR_CAP: f64 = 80.0;

static FONT: OnceLock<std::result::Result<(), String>> = OnceLock::new();

/// Registers the chart font once; `Err` says why charts will have no text.
pub fn font_status() -> std::result::Result<(), String> {
    FONT.get_or_init(|| {
        let path = std::env::var("VKVOL_FONT").unwrap_or_else(|_| DEFAULT_FONT.to_string());
        let bytes = std::fs::read(&path).map_err(|e| {
            format!(
                "font {path}: {e} (install fonts-dejavu-core or set VKVOL_FONT); charts have no text"
            )
        })?;
        // Registered fonts live for the whole process: plotters asks for 'static bytes.
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| format!("font {path} is not a TrueType font; charts have no text"))
    })
    .clone()
}

/// The colour a method is drawn in (the same in every chart).
fn color(method: Method) -> RGBColor {
    const PALETTE: [RGBColor; 12] = [
        RGBColor(214, 39, 40),
        RGBColor(31, 119, 180),
        RGBColor(44, 160, 44),
        RGBColor(23, 190, 207),
        RGBColor(255, 127, 14),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(0, 0, 0),
        RGBColor(90, 90, 90),
    ];
    if let Method::Accumulate(n) = method {
        // Gold through green to indigo as N grows by 4x, so that the family reads as one.
        const RAMP: [RGBColor; 5] = [
            RGBColor(230, 171, 2),
            RGBColor(102, 166, 30),
            RGBColor(27, 158, 119),
            RGBColor(0, 90, 140),
            RGBColor(70, 20, 120),
        ];
        return RAMP[(n.max(1).ilog2().div_ceil(2) as usize).min(RAMP.len() - 1)];
    }
    let i = Method::ALL.iter().position(|m| *m == method).unwrap_or(0);
    PALETTE[i % PALETTE.len()]
}

/// What the charts draw.
pub struct ChartDesc<'a> {
    /// The runs.
    pub runs: &'a [Run],
    /// The methods, in legend order.
    pub methods: &'a [Method],
    /// The scene's name.
    pub title: &'a str,
    /// The fitted orders (may be empty).
    pub orders: &'a [OrderFit],
    /// The ground truth's estimated RMSE, when known.
    pub truth_error: Option<f64>,
}

/// Writes `<stem>.png` and `<stem>.svg` of the three charts into `dir`: `psnr_vs_step`,
/// `rmse_vs_step` and `rmse_vs_time`. Returns the paths written.
///
/// # Errors
/// [`Error::Image`] when drawing or encoding fails, [`Error::Io`] when a file cannot be written.
pub fn write_all(dir: &Path, desc: &ChartDesc<'_>) -> Result<Vec<String>> {
    let text = font_status().is_ok();
    let mut written = Vec::new();
    for kind in [Kind::PsnrVsStep, Kind::RmseVsStep, Kind::RmseVsTime] {
        let stem = kind.stem();
        let svg_path = dir.join(format!("{stem}.svg"));
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
            draw(kind, desc, text, &root).map_err(|e| chart_error(&svg_path, e))?;
            root.present()
                .map_err(|e| chart_error(&svg_path, e.to_string()))?;
        }
        std::fs::write(&svg_path, svg).map_err(|e| Error::io(&svg_path, e))?;
        let png_path = dir.join(format!("{stem}.png"));
        let mut rgb = vec![0u8; (SIZE.0 * SIZE.1 * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut rgb, SIZE).into_drawing_area();
            draw(kind, desc, text, &root).map_err(|e| chart_error(&png_path, e))?;
            root.present()
                .map_err(|e| chart_error(&png_path, e.to_string()))?;
        }
        image::save_buffer(
            &png_path,
            &rgb,
            SIZE.0,
            SIZE.1,
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| chart_error(&png_path, e.to_string()))?;
        written.push(svg_path.display().to_string());
        written.push(png_path.display().to_string());
    }
    Ok(written)
}

/// The two charts.
#[derive(Clone, Copy)]
enum Kind {
    PsnrVsStep,
    RmseVsStep,
    RmseVsTime,
}

impl Kind {
    fn stem(self) -> &'static str {
        match self {
            Kind::PsnrVsStep => "psnr_vs_step",
            Kind::RmseVsStep => "rmse_vs_step",
            Kind::RmseVsTime => "rmse_vs_time",
        }
    }
}

fn draw<DB: DrawingBackend>(
    kind: Kind,
    d: &ChartDesc<'_>,
    text: bool,
    root: &DrawingArea<DB, Shift>,
) -> Chart {
    match kind {
        Kind::PsnrVsStep => psnr_vs_step(d.runs, d.methods, d.title, text, root),
        Kind::RmseVsStep => rmse_vs_step(d, text, root),
        Kind::RmseVsTime => rmse_vs_time(d.runs, d.methods, d.title, text, root),
    }
}

fn chart_error(path: &Path, reason: String) -> Error {
    Error::Image {
        path: path.to_path_buf(),
        reason: format!("chart: {reason}"),
    }
}

/// A chart's outcome: plotters' error as text (its type depends on the backend).
type Chart = std::result::Result<(), String>;

// Log axes are drawn as linear axes over log10 of the value, labelled with the value: plotters'
// own log scale puts its labels at uneven places (crowded at one end, none at the other).

/// `[log10 lo, log10 hi]` of the positive finite values, widened by a margin; a safe range for
/// empty input.
fn log_range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !(lo.is_finite() && hi > 0.0) {
        return -3.0..0.0;
    }
    let margin = 0.1 * (hi / lo).log10().max(0.5);
    (lo.log10() - margin)..(hi.log10() + margin)
}

/// The label of a log axis at `log10 v`: `v` with two significant digits (ticks a fifth of a
/// decade apart then read as the preferred numbers 1, 1.6, 2.5, 4, 6.3).
fn log_label(log_v: &f64) -> String {
    let v = 10f64.powf(*log_v);
    let digits = (1 - v.log10().floor() as i32).max(0) as usize;
    format!("{v:.digits$}")
}

fn method_runs(runs: &[Run], method: Method) -> Vec<&Run> {
    let mut mine: Vec<&Run> = runs.iter().filter(|r| r.method == method).collect();
    mine.sort_by(|a, b| a.step.total_cmp(&b.step));
    mine
}

fn shown_psnr(r: &Run) -> f64 {
    r.metrics.psnr.min(PSNR_CAP)
}

/// The legend box of both charts, upper right (only with text: labels need the font).
fn draw_legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
) -> Chart {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .draw()
        .map_err(|e| e.to_string())
}

fn psnr_vs_step<DB: DrawingBackend>(
    runs: &[Run],
    methods: &[Method],
    title: &str,
    text: bool,
    root: &DrawingArea<DB, Shift>,
) -> Chart {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let x = log_range(runs.iter().map(|r| r.step));
    let y_hi = runs
        .iter()
        .map(shown_psnr)
        .fold(STABLE_PSNR + 5.0, f64::max)
        + 3.0;
    let y_lo = runs
        .iter()
        .map(shown_psnr)
        .fold(STABLE_PSNR - 5.0, f64::min)
        - 3.0;
    let mut builder = ChartBuilder::on(root);
    builder
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(64);
    if text {
        builder.caption(format!("{title}: PSNR against step"), ("sans-serif", 24));
    }
    let mut chart = builder
        .build_cartesian_2d(x.clone(), y_lo..y_hi)
        .map_err(e)?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("step (world units, log scale)")
            .x_labels(10)
            .x_label_formatter(&log_label)
            .y_desc("PSNR against ground truth (dB)")
            .label_style(("sans-serif", 16));
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(e)?;
    // The stability line.
    let gray = RGBColor(90, 90, 90);
    let line = chart
        .draw_series(DashedLineSeries::new(
            [(x.start, STABLE_PSNR), (x.end, STABLE_PSNR)],
            8,
            6,
            gray.stroke_width(2),
        ))
        .map_err(e)?;
    if text {
        line.label("PSNR 40 dB")
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], gray.stroke_width(2)));
        // A legend entry only: the crosses are drawn per method below.
        chart
            .draw_series(std::iter::empty::<Cross<(f64, f64), i32>>())
            .map_err(e)?
            .label("first failing step")
            .legend(|(x, y)| Cross::new((x + 10, y), 6, BLACK.stroke_width(2)));
    }
    let limits = stability(runs, methods);
    for &m in methods {
        let c = color(m);
        let pts: Vec<(f64, f64)> = method_runs(runs, m)
            .iter()
            .map(|r| (r.step.log10(), shown_psnr(r)))
            .collect();
        let series = chart
            .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
            .map_err(e)?;
        if text {
            series
                .label(m.name())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(3)));
        }
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))
            .map_err(e)?;
        // The failure step: a large cross on the curve.
        let failed = limits
            .iter()
            .find(|s| s.method == m)
            .and_then(|s| s.failure)
            .and_then(|(step, _)| pts.iter().find(|p| p.0 == step.log10()));
        if let Some(&(sx, sy)) = failed {
            chart
                .draw_series([Cross::new((sx, sy), 10, c.stroke_width(3))])
                .map_err(e)?;
        }
    }
    if text {
        draw_legend(&mut chart)?;
    }
    Ok(())
}

fn rmse_vs_step<DB: DrawingBackend>(
    d: &ChartDesc<'_>,
    text: bool,
    root: &DrawingArea<DB, Shift>,
) -> Chart {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let finite = |r: &&Run| r.metrics.rmse.is_finite() && r.metrics.rmse > 0.0;
    let x = log_range(d.runs.iter().map(|r| r.step));
    // The data's range; the truth's error line only where it falls inside (its value is in
    // the legend either way).
    let y = log_range(d.runs.iter().filter(finite).map(|r| r.metrics.rmse));
    let mut builder = ChartBuilder::on(root);
    builder
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(96);
    if text {
        builder.caption(
            format!("{}: error against step, expected slopes 1, 2, 3", d.title),
            ("sans-serif", 24),
        );
    }
    let mut chart = builder
        .build_cartesian_2d(x.clone(), y.clone())
        .map_err(e)?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("step (world units, log scale)")
            .x_labels(10)
            .x_label_formatter(&log_label)
            .y_desc("RMSE against ground truth (log scale)")
            .y_labels(10)
            .y_label_formatter(&log_label)
            .label_style(("sans-serif", 16));
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(e)?;
    // The expected slopes: lines through the largest step at the saturation error (or the top
    // of the chart), falling to the left with slope 1, 2 and 3 in log-log.
    let x_top = x.end - 0.05 * (x.end - x.start);
    let y_top = FIT_SATURATION.log10().min(y.end);
    let gray = RGBColor(110, 110, 110);
    for slope in [1.0, 2.0, 3.0] {
        chart
            .draw_series(DashedLineSeries::new(
                [(x.start, y_top - slope * (x_top - x.start)), (x_top, y_top)],
                6,
                5,
                gray.stroke_width(1),
            ))
            .map_err(e)?;
        if text {
            // The slope's number where its line meets the chart's lower or left edge.
            let xs = (x_top - (y_top - y.start) / slope).max(x.start);
            let ys = y_top - slope * (x_top - xs);
            let at = (xs + 0.01 * (x.end - x.start), ys + 0.04 * (y.end - y.start));
            chart
                .draw_series([Text::new(
                    format!("slope {slope:.0}"),
                    at,
                    ("sans-serif", 14).into_font().color(&gray),
                )])
                .map_err(e)?;
        }
    }
    if let Some(floor) = d.truth_error.filter(|v| *v > 0.0) {
        let black = BLACK.stroke_width(2);
        let inside = y.contains(&floor.log10());
        let pts = if inside {
            vec![(x.start, floor.log10()), (x.end, floor.log10())]
        } else {
            Vec::new()
        };
        let line = chart
            .draw_series(DashedLineSeries::new(pts, 2, 4, black))
            .map_err(e)?;
        if text {
            let below = if inside { "" } else { ", below the chart" };
            line.label(format!("ground truth's estimated error {floor:.1e}{below}"))
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], black));
        }
    }
    for &m in d.methods {
        let c = color(m);
        let pts: Vec<(f64, f64)> = method_runs(d.runs, m)
            .into_iter()
            .filter(finite)
            .map(|r| (r.step.log10(), r.metrics.rmse.log10()))
            .collect();
        let series = chart
            .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
            .map_err(e)?;
        if text {
            let fit = d
                .orders
                .iter()
                .find(|o| o.method == m)
                .and_then(|o| o.fit)
                .map_or(String::new(), |f| format!(" (order {:.2})", f.order));
            series
                .label(format!("{m}{fit}"))
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(3)));
        }
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))
            .map_err(e)?;
    }
    if text {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

fn rmse_vs_time<DB: DrawingBackend>(
    runs: &[Run],
    methods: &[Method],
    title: &str,
    text: bool,
    root: &DrawingArea<DB, Shift>,
) -> Chart {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let x = log_range(runs.iter().map(|r| r.gpu_ms));
    let y = log_range(runs.iter().map(|r| r.metrics.rmse));
    let mut builder = ChartBuilder::on(root);
    builder
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(72);
    if text {
        builder.caption(
            format!("{title}: error against GPU time"),
            ("sans-serif", 24),
        );
    }
    let mut chart = builder.build_cartesian_2d(x, y).map_err(e)?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("GPU time per image, median (ms, log scale; accumulate-N: N frames)")
            .x_labels(10)
            .x_label_formatter(&log_label)
            .y_desc("RMSE against ground truth (log scale)")
            .y_labels(10)
            .y_label_formatter(&log_label)
            .label_style(("sans-serif", 16));
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(e)?;
    for &m in methods {
        let c = color(m);
        let pts: Vec<(f64, f64)> = method_runs(runs, m)
            .iter()
            .filter(|r| r.gpu_ms > 0.0 && r.metrics.rmse.is_finite() && r.metrics.rmse > 0.0)
            .map(|r| (r.gpu_ms.log10(), r.metrics.rmse.log10()))
            .collect();
        let series = chart
            .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
            .map_err(e)?;
        if text {
            series
                .label(m.name())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(3)));
        }
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))
            .map_err(e)?;
    }
    let front: Vec<(f64, f64)> = pareto_front(runs)
        .into_iter()
        .map(|i| (runs[i].gpu_ms, runs[i].metrics.rmse))
        .filter(|p| p.0 > 0.0 && p.1.is_finite() && p.1 > 0.0)
        .map(|(t, e)| (t.log10(), e.log10()))
        .collect();
    let series = chart
        .draw_series(DashedLineSeries::new(
            front.clone(),
            10,
            6,
            BLACK.stroke_width(2),
        ))
        .map_err(e)?;
    if text {
        series
            .label("Pareto front")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(2)));
    }
    chart
        .draw_series(
            front
                .iter()
                .map(|&p| Circle::new(p, 7, BLACK.stroke_width(2))),
        )
        .map_err(e)?;
    if text {
        draw_legend(&mut chart)?;
    }
    Ok(())
}
