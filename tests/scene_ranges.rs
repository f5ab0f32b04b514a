//! Every range the scene check enforces (`src/scene/validate.rs`, the `volume.load` block and
//! the transfer function), at both edges: the value just inside is accepted, the value just
//! outside is refused with an error that names the key and prints the number readably. No GPU.
//!
//! "Just" means the neighbouring f64 (`next_up` / `next_down`) or integer. The ranges written
//! `(0, x]` or "> 0" start at the smallest positive normal number, 2.2e-308: a subnormal such
//! as `1e-320` is outside (and must not print as a 330-digit decimal).

use vkvol::scene::Scene;

const SYN: &str = r#""volume": {"synthetic": {"kind": "sphere", "n": 8}}"#;
const RAW: &str = r#""volume": {"path": "v.raw", "load": {"#;

/// One key's range: `template` with `$` standing for the value (a scene body without braces;
/// the synthetic volume is added unless the template names its own), the values that must
/// pass and those that must fail with an error naming `key`.
struct Range {
    key: &'static str,
    template: String,
    inside: Vec<String>,
    outside: Vec<String>,
}

/// An f64 as JSON: the shortest decimal that reads back as the same f64.
fn f(v: f64) -> String {
    format!("{v:?}")
}

fn up(v: f64) -> f64 {
    v.next_up()
}

fn down(v: f64) -> f64 {
    v.next_down()
}

const TINY: f64 = f64::MIN_POSITIVE;
const SUBNORMAL: f64 = 1e-320;

/// `[lo, hi]` for f64 keys.
fn closed(key: &'static str, template: &str, lo: f64, hi: f64) -> Range {
    Range {
        key,
        template: template.into(),
        inside: vec![f(lo), f(hi)],
        outside: vec![f(down(lo)), f(up(hi))],
    }
}

/// `(0, hi]` for f64 keys: from the smallest normal number.
fn open_zero(key: &'static str, template: &str, hi: f64) -> Range {
    Range {
        key,
        template: template.into(),
        inside: vec![f(TINY), f(hi)],
        outside: vec![f(0.0), f(SUBNORMAL), f(-TINY), f(up(hi))],
    }
}

/// `> 0` without an upper bound.
fn positive(key: &'static str, template: &str) -> Range {
    Range {
        key,
        template: template.into(),
        inside: vec![f(TINY), "1e300".into()],
        outside: vec![f(0.0), f(SUBNORMAL), f(-TINY)],
    }
}

/// `>= 0` without an upper bound.
fn nonnegative(key: &'static str, template: &str) -> Range {
    Range {
        key,
        template: template.into(),
        inside: vec![f(0.0), "1e300".into()],
        outside: vec![f(-TINY), "-1".into()],
    }
}

/// `[lo, hi]` for integer keys (`hi = None`: no upper bound the check enforces).
fn ints(key: &'static str, template: &str, lo: u64, hi: Option<u64>) -> Range {
    let mut outside = vec![];
    if lo > 0 {
        outside.push((lo - 1).to_string());
    }
    let mut inside = vec![lo.to_string()];
    if let Some(hi) = hi {
        inside.push(hi.to_string());
        outside.push((hi + 1).to_string());
    }
    Range {
        key,
        template: template.into(),
        inside,
        outside,
    }
}

fn ranges() -> Vec<Range> {
    let tf_point = |v: &str| {
        format!(
            r#""transfer_function": {{"points": [{{"d": 0, "rgba": [0, 0, 0, 0]}}, {v},
                {{"d": 1, "rgba": [1, 1, 1, 1]}}]}}"#
        )
    };
    vec![
        // volume
        ints(
            "volume.synthetic.n[0]",
            r#""volume": {"synthetic": {"kind": "sphere", "n": [$, 2, 2]}}"#,
            1,
            Some(65536),
        ),
        positive(
            "volume.synthetic.spacing[2]",
            r#""volume": {"synthetic": {"kind": "sphere", "n": 8, "spacing": [1, 1, $]}}"#,
        ),
        Range {
            key: "volume.window",
            template: r#""volume": {"synthetic": {"kind": "sphere", "n": 8}, "window": [0.5, $]}"#
                .into(),
            inside: vec![f(up(0.5))],
            outside: vec![f(0.5), f(down(0.5))],
        },
        ints(
            "volume.load.dims[1]",
            &format!("{RAW}\"dims\": [4, $, 4]}}}}"),
            1,
            None,
        ),
        positive(
            "volume.load.spacing[0]",
            &format!("{RAW}\"spacing\": [$, 1, 1]}}}}"),
        ),
        ints(
            "volume.load.atlas_grid[0]",
            &format!("{RAW}\"atlas_grid\": [$, 4]}}}}"),
            1,
            None,
        ),
        ints(
            "volume.load.atlas_slices",
            &format!("{RAW}\"atlas_slices\": $}}}}"),
            1,
            None,
        ),
        ints(
            "volume.load.atlas_channel",
            &format!("{RAW}\"atlas_channel\": $}}}}"),
            0,
            Some(3),
        ),
        ints(
            "volume.load.downsample",
            &format!("{RAW}\"downsample\": $}}}}"),
            1,
            Some(64),
        ),
        // model, camera, background
        positive("model.scale", r#""model": {"scale": $}"#),
        Range {
            key: "camera.fov_y_deg",
            template: r#""camera": {"fov_y_deg": $}"#.into(),
            inside: vec![f(TINY), f(down(180.0))],
            outside: vec![f(0.0), f(-TINY), f(180.0)],
        },
        ints("camera.width", r#""camera": {"width": $}"#, 1, Some(16384)),
        ints(
            "camera.height",
            r#""camera": {"height": $}"#,
            1,
            Some(16384),
        ),
        closed("background[1]", r#""background": [0, $, 0]"#, 0.0, 1.0),
        // render
        open_zero("render.step", r#""render": {"step": $}"#, 10.0),
        ints("render.max_steps", r#""render": {"max_steps": $}"#, 1, None),
        open_zero(
            "render.early_termination",
            r#""render": {"early_termination": $}"#,
            1.0,
        ),
        Range {
            key: "render.threshold",
            template: r#""render": {"threshold": $}"#.into(),
            inside: vec![f(0.0), f(down(1.0))],
            outside: vec![f(-TINY), f(1.0), f(up(1.0))],
        },
        closed(
            "render.intensity",
            r#""render": {"intensity": $}"#,
            0.0,
            1e6,
        ),
        closed(
            "render.color[3]",
            r#""render": {"color": [1, 1, 1, $]}"#,
            0.0,
            1.0,
        ),
        open_zero(
            "render.opacity_correction.reference_step",
            r#""render": {"opacity_correction": {"reference_step": $}}"#,
            10.0,
        ),
        // transfer function
        closed(
            "transfer_function.points[1].d",
            &tf_point(r#"{"d": $, "rgba": [0, 0, 0, 0]}"#),
            0.0,
            1.0,
        ),
        closed(
            "transfer_function.points[1].rgba[2]",
            &tf_point(r#"{"d": 0.5, "rgba": [0, 0, $, 0]}"#),
            0.0,
            1.0,
        ),
        Range {
            key: "transfer_function.intervals[0].upto",
            template: r#""transfer_function": {"intervals": [{"upto": $, "rgba": [0, 0, 0, 0]},
                {"upto": 1, "rgba": [1, 1, 1, 1]}]}"#
                .into(),
            inside: vec![f(TINY), f(down(1.0))],
            outside: vec![f(0.0), f(-TINY), f(up(1.0))],
        },
        // iso
        open_zero("iso.gradient_h", r#""iso": {"gradient_h": $}"#, 1.0),
        ints(
            "iso.refine_steps",
            r#""iso": {"refine_steps": $}"#,
            0,
            Some(32),
        ),
        closed("iso.min_alpha", r#""iso": {"min_alpha": $}"#, 0.0, 1.0),
        nonnegative(
            "iso.material.ambient[0]",
            r#""iso": {"material": {"ambient": [$, 1, 1]}}"#,
        ),
        nonnegative(
            "iso.material.diffuse[1]",
            r#""iso": {"material": {"diffuse": [1, $, 1]}}"#,
        ),
        nonnegative(
            "iso.material.specular[2]",
            r#""iso": {"material": {"specular": [1, 1, $]}}"#,
        ),
        closed(
            "iso.material.shininess",
            r#""iso": {"material": {"shininess": $}}"#,
            0.0,
            1e4,
        ),
        // light
        nonnegative("light.ambient[0]", r#""light": {"ambient": [$, 0, 0]}"#),
        nonnegative("light.diffuse[1]", r#""light": {"diffuse": [1, $, 1]}"#),
        nonnegative("light.specular[2]", r#""light": {"specular": [1, 1, $]}"#),
    ]
}

fn scene_text(template: &str, value: &str) -> String {
    let body = template.replace('$', value);
    if body.contains("\"volume\"") {
        format!("{{{body}}}")
    } else {
        format!("{{{SYN}, {body}}}")
    }
}

/// The longest run of consecutive digits in `s`.
fn longest_digit_run(s: &str) -> usize {
    s.split(|c: char| !c.is_ascii_digit())
        .map(str::len)
        .max()
        .unwrap_or(0)
}

#[test]
fn every_range_holds_at_both_edges() {
    let mut failures = Vec::new();
    let mut checked = 0;
    for r in ranges() {
        for v in &r.inside {
            let text = scene_text(&r.template, v);
            if let Err(e) = Scene::from_json(&text, ".".into()) {
                failures.push(format!("{} = {v} (just inside) was refused: {e}", r.key));
            }
            checked += 1;
        }
        for v in &r.outside {
            let text = scene_text(&r.template, v);
            match Scene::from_json(&text, ".".into()) {
                Ok(_) => failures.push(format!("{} = {v} (just outside) was accepted", r.key)),
                Err(e) => {
                    let msg = e.to_string();
                    eprintln!("{} = {v}: {msg}", r.key);
                    if !msg.contains(r.key) {
                        failures.push(format!(
                            "{} = {v}: the error does not name it: {msg}",
                            r.key
                        ));
                    }
                    // The shortest round-trip decimal of an f64 has at most 17 digits.
                    if longest_digit_run(&msg) > 17 || msg.len() > 300 {
                        failures.push(format!("{} = {v}: unreadable number: {msg}", r.key));
                    }
                }
            }
            checked += 1;
        }
    }
    eprintln!("{checked} edge values checked");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn a_subnormal_step_prints_as_written() {
    let text = scene_text(r#""render": {"step": $}"#, "1e-320");
    let msg = Scene::from_json(&text, ".".into())
        .expect_err("1e-320 is no step")
        .to_string();
    assert!(msg.contains("1e-320"), "{msg}");
    assert!(msg.contains("render.step"), "{msg}");
}
