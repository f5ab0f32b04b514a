//! The transfer-function editor: the volume's histogram behind the opacity curve; points to
//! add (click), drag (density and opacity), remove (right click) and colour (picker with
//! alpha); the lab's intervals; a few presets. Every edit keeps the function valid (sorted,
//! first point at 0, last at 1).

use egui::{Color32, Pos2, Rect, Sense, Stroke, Ui, pos2, vec2};

use crate::scene::Scene;
use crate::transfer::{Interval, Point, TransferFunction};

/// The editor's selection and drag state.
#[derive(Clone, Debug, Default)]
pub struct TfEditor {
    /// The point (or interval) whose colour is edited.
    pub selected: Option<usize>,
    dragging: Option<usize>,
}

fn point(d: f64, rgba: [f64; 4]) -> Point {
    Point { d, rgba }
}

/// Named presets: the transfer-function data file's ([`crate::transfer::presets`]).
pub fn presets() -> Vec<(&'static str, TransferFunction)> {
    crate::transfer::presets::all()
        .iter()
        .map(|p| (p.name.as_str(), p.tf.clone()))
        .collect()
}

fn to_color(rgba: [f64; 4], alpha: bool) -> Color32 {
    let c = rgba.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8);
    if alpha {
        Color32::from_rgba_unmultiplied(c[0], c[1], c[2], c[3])
    } else {
        Color32::from_rgb(c[0], c[1], c[2])
    }
}

/// Draws the editor for the scene's transfer function over `histogram`.
pub fn draw(ui: &mut Ui, scene: &mut Scene, state: &mut TfEditor, histogram: Option<&[u32]>) {
    let tf = &mut scene.transfer_function;
    ui.horizontal_wrapped(|ui| {
        ui.label("presets:")
            .on_hover_text("Replace the transfer function");
        for (name, preset) in presets() {
            if ui.small_button(name).clicked() {
                *tf = preset;
                state.selected = None;
            }
        }
    });
    ui.horizontal(|ui| {
        let points = matches!(tf, TransferFunction::Points(_));
        if ui
            .selectable_label(points, "points")
            .on_hover_text("Piecewise linear between points")
            .clicked()
            && !points
        {
            *tf = to_points(tf);
            state.selected = None;
        }
        if ui
            .selectable_label(!points, "intervals")
            .on_hover_text("The lab's piecewise constant intervals")
            .clicked()
            && points
        {
            *tf = to_intervals(tf);
            state.selected = None;
        }
    });
    let width = ui.available_width().clamp(160.0, 400.0);
    let (response, painter) = ui.allocate_painter(vec2(width, 110.0), Sense::click_and_drag());
    let rect = response.rect;
    painter.rect_filled(rect, 2.0, Color32::from_gray(20));
    if let Some(h) = histogram {
        paint_histogram(&painter, rect, h, scene.volume.window);
    }
    let to_screen = |d: f64, a: f64| {
        pos2(
            rect.left() + d as f32 * rect.width(),
            rect.bottom() - a as f32 * rect.height(),
        )
    };
    let from_screen = |p: Pos2| {
        (
            f64::from((p.x - rect.left()) / rect.width()).clamp(0.0, 1.0),
            f64::from((rect.bottom() - p.y) / rect.height()).clamp(0.0, 1.0),
        )
    };
    // The colour strip along the bottom and the opacity curve.
    let n = 96;
    let mut curve = Vec::with_capacity(n + 1);
    for i in 0..=n {
        let d = i as f64 / n as f64;
        let c = tf.eval(d);
        curve.push(to_screen(d, c[3]));
        if i < n {
            let x0 = rect.left() + (i as f32 / n as f32) * rect.width();
            let x1 = rect.left() + ((i + 1) as f32 / n as f32) * rect.width();
            painter.rect_filled(
                Rect::from_min_max(pos2(x0, rect.bottom() - 8.0), pos2(x1, rect.bottom())),
                0.0,
                to_color(c, false),
            );
        }
    }
    painter.add(egui::Shape::line(curve, Stroke::new(1.5, Color32::WHITE)));
    let response = response.on_hover_text(
        "Click: add a point; drag: move it (density, opacity); right click: remove it",
    );
    if let TransferFunction::Points(points) = tf {
        edit_points(
            ui,
            points,
            state,
            &response,
            &painter,
            to_screen,
            from_screen,
        );
    } else if let TransferFunction::Intervals(intervals) = tf {
        edit_intervals(ui, intervals, state);
    }
}

/// Bars the editor draws across its d axis.
const DISPLAY_BINS: usize = 128;

/// The histogram of windowed densities `d` (SPEC 2: `(v - lo) / (hi - lo)` clamped to [0, 1])
/// in `DISPLAY_BINS` bars, from `h`'s bins over normalized values (bin i holds v in
/// [i, i + 1) / len): each raw bin's count spreads over the bars its windowed range covers, in
/// proportion; values under the window pile into the first bar, those over it into the last,
/// as the renderer clamps them.
fn windowed_histogram(h: &[u32], window: [f64; 2]) -> Vec<f64> {
    let mut out = vec![0.0; DISPLAY_BINS];
    let bins = h.len() as f64;
    let last = DISPLAY_BINS - 1;
    let d = |v: f64| (v - window[0]) / (window[1] - window[0]);
    for (i, &c) in h.iter().enumerate() {
        let c = f64::from(c);
        let (d0, d1) = (d(i as f64 / bins), d((i as f64 + 1.0) / bins));
        let (lo, hi) = (d0.min(d1), d0.max(d1));
        if hi <= 0.0 || lo >= 1.0 || hi.partial_cmp(&lo) != Some(std::cmp::Ordering::Greater) {
            out[if lo >= 1.0 { last } else { 0 }] += c;
            continue;
        }
        // The parts under 0 and over 1 clamp to the ends; the rest spreads over the bars.
        out[0] += c * ((0.0 - lo).max(0.0) / (hi - lo)).min(1.0);
        out[last] += c * ((hi - 1.0).max(0.0) / (hi - lo)).min(1.0);
        let (a, b) = (lo.max(0.0), hi.min(1.0));
        let n = DISPLAY_BINS as f64;
        let (first, end) = (
            (a * n) as usize,
            ((b * n).ceil() as usize).min(DISPLAY_BINS),
        );
        for (k, bar) in out.iter_mut().enumerate().take(end).skip(first) {
            let (k0, k1) = (k as f64 / n, (k as f64 + 1.0) / n);
            let overlap = (b.min(k1) - a.max(k0)).max(0.0);
            *bar += c * overlap / (hi - lo);
        }
    }
    out
}

fn paint_histogram(painter: &egui::Painter, rect: Rect, h: &[u32], window: [f64; 2]) {
    let bars = windowed_histogram(h, window);
    // Log counts, so the few bins of a large empty background do not flatten the rest.
    let max = bars.iter().map(|&c| c.ln_1p()).fold(0.0, f64::max);
    if max <= 0.0 {
        return;
    }
    let width = rect.width() / DISPLAY_BINS as f32;
    for (k, &c) in bars.iter().enumerate() {
        let top = rect.bottom() - (c.ln_1p() / max) as f32 * rect.height();
        let left = rect.left() + k as f32 * width;
        painter.rect_filled(
            Rect::from_min_max(pos2(left, top), pos2(left + width, rect.bottom())),
            0.0,
            Color32::from_gray(60),
        );
    }
}

#[allow(clippy::too_many_arguments)]
fn edit_points(
    ui: &mut Ui,
    points: &mut Vec<Point>,
    state: &mut TfEditor,
    response: &egui::Response,
    painter: &egui::Painter,
    to_screen: impl Fn(f64, f64) -> Pos2,
    from_screen: impl Fn(Pos2) -> (f64, f64),
) {
    let near = |pos: Pos2, points: &[Point]| {
        points
            .iter()
            .position(|p| to_screen(p.d, p.rgba[3]).distance(pos) < 7.0)
    };
    if response.drag_started()
        && let Some(pos) = response.interact_pointer_pos()
    {
        state.dragging = near(pos, points);
        state.selected = state.dragging.or(state.selected);
    }
    if response.dragged()
        && let (Some(i), Some(pos)) = (state.dragging, response.interact_pointer_pos())
        && i < points.len()
    {
        let (d, a) = from_screen(pos);
        let last = points.len() - 1;
        // The ends stay at 0 and 1; inner points stay between their neighbours.
        points[i].d = match i {
            0 => 0.0,
            _ if i == last => 1.0,
            _ => d.clamp(points[i - 1].d, points[i + 1].d),
        };
        points[i].rgba[3] = a;
    }
    if response.drag_stopped() {
        state.dragging = None;
    }
    if response.clicked()
        && let Some(pos) = response.interact_pointer_pos()
    {
        match near(pos, points) {
            Some(i) => state.selected = Some(i),
            None => {
                let (d, a) = from_screen(pos);
                let tf = TransferFunction::Points(points.clone());
                let mut rgba = tf.eval(d);
                rgba[3] = a;
                let at = points.iter().position(|p| p.d > d).unwrap_or(points.len());
                // Never before the first (d = 0) nor after the last (d = 1) point.
                let at = at.clamp(1, points.len() - 1);
                points.insert(at, point(d, rgba));
                state.selected = Some(at);
            }
        }
    }
    if response.secondary_clicked()
        && let Some(pos) = response.interact_pointer_pos()
        && let Some(i) = near(pos, points)
        && i > 0
        && i + 1 < points.len()
    {
        points.remove(i);
        state.selected = None;
    }
    for (i, p) in points.iter().enumerate() {
        let c = to_screen(p.d, p.rgba[3]);
        painter.circle_filled(c, 5.0, to_color(p.rgba, false));
        let ring = if state.selected == Some(i) {
            Color32::YELLOW
        } else {
            Color32::WHITE
        };
        painter.circle_stroke(c, 5.0, Stroke::new(1.0, ring));
    }
    if let Some(i) = state.selected.filter(|&i| i < points.len()) {
        ui.horizontal(|ui| {
            let mut c = points[i].rgba.map(|v| v as f32);
            if ui
                .color_edit_button_rgba_unmultiplied(&mut c)
                .on_hover_text("The selected point's colour and opacity")
                .changed()
            {
                points[i].rgba = c.map(f64::from);
            }
            let last = points.len() - 1;
            let (lo, hi) = match i {
                0 => (0.0, 0.0),
                _ if i == last => (1.0, 1.0),
                _ => (points[i - 1].d, points[i + 1].d),
            };
            ui.add(
                egui::DragValue::new(&mut points[i].d)
                    .speed(0.002)
                    .range(lo..=hi)
                    .prefix("d "),
            )
            .on_hover_text("The selected point's density (between its neighbours)");
            if i > 0
                && i < last
                && ui
                    .small_button("remove")
                    .on_hover_text("Remove the point")
                    .clicked()
            {
                points.remove(i);
                state.selected = None;
            }
        });
    }
}

fn edit_intervals(ui: &mut Ui, intervals: &mut Vec<Interval>, state: &mut TfEditor) {
    let mut remove = None;
    let n = intervals.len();
    for i in 0..n {
        ui.horizontal(|ui| {
            let lo = if i == 0 { 0.0 } else { intervals[i - 1].upto };
            let hi = if i + 1 == n {
                1.0
            } else {
                intervals[i + 1].upto
            };
            let mut c = intervals[i].rgba.map(|v| v as f32);
            if ui
                .color_edit_button_rgba_unmultiplied(&mut c)
                .on_hover_text("The interval's colour and opacity")
                .changed()
            {
                intervals[i].rgba = c.map(f64::from);
                state.selected = Some(i);
            }
            if i + 1 < n {
                // `upto` must increase strictly: keep a small gap to the neighbours.
                let gap = 1e-3;
                ui.add(
                    egui::Slider::new(&mut intervals[i].upto, (lo + gap)..=(hi - gap))
                        .text("up to"),
                )
                .on_hover_text("This interval covers densities up to here");
            } else {
                ui.label("up to 1");
            }
            if n > 1 && ui.small_button("x").on_hover_text("Remove").clicked() {
                remove = Some(i);
            }
        });
    }
    if let Some(i) = remove {
        intervals.remove(i);
        if let Some(last) = intervals.last_mut() {
            last.upto = 1.0;
        }
    }
    if ui
        .small_button("split last")
        .on_hover_text("Add an interval by splitting the last one")
        .clicked()
        && let Some(last) = intervals.last().cloned()
    {
        let lo = if intervals.len() > 1 {
            intervals[intervals.len() - 2].upto
        } else {
            0.0
        };
        let k = intervals.len() - 1;
        intervals[k].upto = (lo + 1.0) / 2.0;
        intervals.push(Interval {
            upto: 1.0,
            rgba: last.rgba,
        });
    }
}

/// Points that follow `tf` (intervals become steps).
fn to_points(tf: &TransferFunction) -> TransferFunction {
    match tf {
        TransferFunction::Points(_) => tf.clone(),
        TransferFunction::Intervals(iv) => {
            let mut pts = Vec::new();
            let mut lo = 0.0f64;
            for (i, v) in iv.iter().enumerate() {
                // A narrow ramp at each edge approximates the step.
                let start = if i == 0 { 0.0 } else { (lo + 1e-3).min(v.upto) };
                pts.push(point(start, v.rgba));
                pts.push(point(v.upto, v.rgba));
                lo = v.upto;
            }
            pts.dedup_by(|b, a| a.d == b.d && a.rgba == b.rgba);
            TransferFunction::Points(pts)
        }
    }
}

/// Intervals that sample `tf` at their midpoints (points become steps).
fn to_intervals(tf: &TransferFunction) -> TransferFunction {
    match tf {
        TransferFunction::Intervals(_) => tf.clone(),
        TransferFunction::Points(pts) => {
            let mut iv = Vec::new();
            let mut lo = 0.0;
            for p in pts.iter().skip(1) {
                if p.d > lo {
                    iv.push(Interval {
                        upto: p.d,
                        rgba: tf.eval((lo + p.d) / 2.0),
                    });
                    lo = p.d;
                }
            }
            TransferFunction::Intervals(iv)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_and_conversions_stay_valid() {
        for (name, tf) in presets() {
            tf.validate().unwrap_or_else(|e| panic!("{name}: {e}"));
            to_points(&tf)
                .validate()
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            to_intervals(&tf)
                .validate()
                .unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }
}
