//! Per-pixel sample counts are written only by a frame that asks for them (`FLAG_COUNT`): the
//! viewer's frames and the timed ones store none. Leaving the store out must change no pixel,
//! a frame without counts must refuse to report any, and the counts of a frame that asks are
//! those `render` reports.

mod common;

use common::{assert_validation_silent, renderer, small_scene};
use vkvol::error::Error;
use vkvol::frame::compare;
use vkvol::render::{OutputFormat, Pass};

#[test]
fn frames_without_counts_are_the_frames_with_them() {
    let tf = r#""transfer_function": {"points": [
        {"d": 0.0, "rgba": [0.5, 0.5, 0.5, 0]}, {"d": 0.4, "rgba": [0.5, 0.5, 0.5, 0]},
        {"d": 0.7, "rgba": [1.0, 0.6, 0.1, 0.3]}, {"d": 1.0, "rgba": [1, 1, 1, 0.9]}]}"#;
    let shading = r#""shading": {"ambient": 0.2, "diffuse": 0.7, "specular": 0.3, "shininess": 10.0, "gradient_h": 0.04}"#;
    let scenes = [
        ("dvr", format!(r#", {tf}, "render": {{"step": 0.02}}"#)),
        (
            "mip",
            r#", "render": {"step": 0.02, "mode": "mip"}"#.to_string(),
        ),
        (
            "iso",
            r#", "render": {"step": 0.02, "mode": "iso", "threshold": 0.5}"#.to_string(),
        ),
        (
            "shaded",
            format!(r#", {tf}, "render": {{"step": 0.02, {shading}}}"#),
        ),
    ];
    let Some(mut r) = renderer() else { return };
    for (name, extra) in &scenes {
        let scene = small_scene(extra, 48, 40);
        let volume = vkvol::load_scene_volume(&scene).expect("volume");
        r.upload_volume(&volume).expect("upload");
        let counted = r
            .render_pass(&scene, Pass::for_scene(&scene), OutputFormat::Rgba8)
            .expect("render");
        assert!(counted.samples > 0, "{name}: no samples counted");
        // The poison (u32::MAX a pixel, magenta with alpha 0.5) left anywhere fails here: every
        // pixel was written and took at most max_steps samples.
        let pixels = counted.frame.pixels.len() as u64;
        assert!(
            counted.samples <= pixels * u64::from(scene.render.max_steps),
            "{name}: counts left unwritten"
        );
        let poisoned =
            |p: &[f32; 4]| p[..3] == [1.0, 0.0, 1.0] && (p[3] * 255.0 - 127.5).abs() <= 0.5;
        assert!(
            !counted.frame.pixels.iter().any(poisoned),
            "{name}: pixels left unwritten"
        );

        let prepared = r.prepare_for_target(&scene, false).expect("prepare");
        r.render_prepared(&prepared).expect("render without counts");
        let plain = r.read_target().expect("read back");
        let d = compare(&counted.frame, &plain, 0.0).expect("same size");
        assert!(
            d.max_abs == 0.0 && d.max_alpha == 0.0,
            "{name}: the frame without counts differs: {d}"
        );
        assert!(!r.counts_samples(), "{name}: the frame says it counted");
        match r.read_samples() {
            Err(Error::Scene { .. }) => {}
            other => panic!("{name}: counts of a frame that stored none: {other:?}"),
        }

        let prepared = r.prepare_for_target(&scene, true).expect("prepare");
        r.render_prepared(&prepared).expect("render with counts");
        assert_eq!(
            r.read_samples().expect("counts"),
            counted.samples,
            "{name}: samples"
        );

        let timing = r
            .time_pass(&scene, Pass::for_scene(&scene), 1, 2)
            .expect("time");
        assert_eq!(timing.samples, counted.samples, "{name}: timed samples");
        assert_validation_silent(r.device());
    }
}
