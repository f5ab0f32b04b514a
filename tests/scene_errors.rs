//! Bad scene files give errors that name the key (SPEC §1). No GPU needed.

use vkvol::scene::Scene;

fn error_of(json: &str) -> String {
    match Scene::from_json(json, ".".into()) {
        Ok(_) => panic!("scene was accepted: {json}"),
        Err(e) => e.to_string(),
    }
}

const SYN: &str = r#""volume": {"synthetic": {"kind": "sphere", "n": 8}}"#;

#[test]
fn each_bad_value_names_its_key() {
    let cases: &[(&str, &str)] = &[
        (r#""render": {"step": 0}"#, "render.step"),
        (r#""render": {"step": -0.01}"#, "render.step"),
        (r#""render": {"step": 1e400}"#, "(file)"),
        (r#""render": {"max_steps": 0}"#, "render.max_steps"),
        (
            r#""render": {"early_termination": 1.5}"#,
            "render.early_termination",
        ),
        (r#""render": {"threshold": 1.0}"#, "render.threshold"),
        (r#""render": {"intensity": -1}"#, "render.intensity"),
        (r#""render": {"color": [1, 2, 1, 1]}"#, "render.color[1]"),
        (r#""render": {"mode": "xray"}"#, "unknown variant"),
        (
            r#""render": {"opacity_correction": {"reference_step": 0}}"#,
            "render.opacity_correction.reference_step",
        ),
        (
            r#""render": {"preintegrated": true, "mode": "mip"}"#,
            "render.preintegrated",
        ),
        (
            r#""render": {"preintegrated": true, "classification": "gray"}"#,
            "render.preintegrated",
        ),
        (r#""camera": {"width": 0}"#, "camera.width"),
        (r#""camera": {"height": 100000}"#, "camera.height"),
        (r#""camera": {"fov_y_deg": 180}"#, "camera.fov_y_deg"),
        (r#""camera": {"fov_y_deg": 0}"#, "camera.fov_y_deg"),
        (
            r#""camera": {"eye": [0, 0, 0], "target": [0, 0, 0]}"#,
            "camera.target",
        ),
        (r#""camera": {"up": [0, 0, 1]}"#, "camera.up"),
        (r#""model": {"scale": 0}"#, "model.scale"),
        (r#""background": [0, 0, 1.2]"#, "background[2]"),
        (
            r#""clip": {"enabled": true, "plane": [0, 0, 0, 1]}"#,
            "clip.plane",
        ),
        (r#""iso": {"gradient_h": 0}"#, "iso.gradient_h"),
        (r#""iso": {"refine_steps": 99}"#, "iso.refine_steps"),
        (r#""iso": {"min_alpha": 2}"#, "iso.min_alpha"),
        (
            r#""iso": {"material": {"shininess": -1}}"#,
            "iso.material.shininess",
        ),
        (r#""light": {"diffuse": [1, -1, 1]}"#, "light.diffuse[1]"),
        (
            r#""transfer_function": {"points": [{"d": 0, "rgba": [0,0,0,0]}, {"d": 0.6, "rgba": [0,0,0,0]}, {"d": 0.4, "rgba": [0,0,0,0]}, {"d": 1, "rgba": [0,0,0,0]}]}"#,
            "transfer_function.points[2].d",
        ),
        (
            r#""transfer_function": {"points": [{"d": 0.1, "rgba": [0,0,0,0]}, {"d": 1, "rgba": [0,0,0,0]}]}"#,
            "transfer_function.points[0].d",
        ),
        (
            r#""transfer_function": {"intervals": [{"upto": 0.5, "rgba": [0,0,0,0]}]}"#,
            "transfer_function.intervals[0].upto",
        ),
        (
            r#""transfer_function": {"intervals": [{"upto": 0.5, "rgba": [0,0,0,0]}, {"upto": 0.4, "rgba": [0,0,0,0]}]}"#,
            "intervals[1].upto",
        ),
        (r#""renderr": {}"#, "unknown field `renderr`"),
        (r#""render": {"stepp": 0.1}"#, "unknown field `stepp`"),
    ];
    for (body, key) in cases {
        let e = error_of(&format!("{{{SYN}, {body}}}"));
        assert!(e.contains(key), "{body}: expected `{key}` in: {e}");
    }
}

#[test]
fn volume_block_errors() {
    let e =
        error_of(r#"{"volume": {"window": [0.6, 0.2], "synthetic": {"kind": "sphere", "n": 8}}}"#);
    assert!(e.contains("volume.window"), "{e}");
    let e = error_of(r#"{"volume": {"synthetic": {"kind": "sphere", "n": [8, 0, 8]}}}"#);
    assert!(e.contains("volume.synthetic.n[1]"), "{e}");
    let e =
        error_of(r#"{"volume": {"synthetic": {"kind": "sphere", "n": 8, "spacing": [1, -1, 1]}}}"#);
    assert!(e.contains("volume.synthetic.spacing[1]"), "{e}");
    let e = error_of(r#"{"volume": {"synthetic": {"kind": "torus", "n": 8}}}"#);
    assert!(e.contains("unknown variant"), "{e}");
    let e = error_of(r#"{"volume": {"path": "a.pvm", "synthetic": {"kind": "sphere", "n": 8}}}"#);
    assert!(e.contains("not both"), "{e}");
    let e = error_of(r#"{}"#);
    assert!(e.contains("volume"), "{e}");
    let e = error_of(
        r#"{"volume": {"synthetic": {"kind": "sphere", "n": 8}}, "render": {"step": NaN}}"#,
    );
    assert!(e.contains("(file)"), "{e}");
}

#[test]
fn a_scene_round_trips_through_json() {
    let mut scene = Scene::builtin_default();
    scene.clip.enabled = true;
    scene.render.jitter = vkvol::scene::Jitter::Ign;
    let back = Scene::from_json(&scene.to_json(), scene.base_dir.clone()).expect("reads back");
    assert_eq!(back, scene);
}

#[test]
fn spec_example_defaults_parse() {
    // Every key of SPEC §1's example, with its default value.
    let text = r#"{
      "volume":   { "synthetic": {"kind": "marschner_lobb", "n": 16}, "window": [0.0, 1.0] },
      "model":    { "translation": [0, 0, 0], "rotation_deg": [0, 0, 0], "scale": 1.0 },
      "camera":   { "eye": [0, 0, 3.5], "target": [0, 0, 0], "up": [0, 1, 0],
                    "fov_y_deg": 45.0, "width": 512, "height": 512 },
      "background": [0, 0, 0],
      "render": {
        "mode": "dvr",              "step": 0.01,            "max_steps": 100000,
        "early_termination": 0.99,  "threshold": 0.0,        "intensity": 1.0,
        "color": [1, 1, 1, 1],      "classification": "tf",  "jitter": false,
        "opacity_correction": null, "preintegrated": false, "empty_space_skipping": true
      },
      "transfer_function": { "points": [ { "d": 0.0, "rgba": [0, 0, 0, 0] },
                                         { "d": 1.0, "rgba": [1, 1, 1, 1] } ] },
      "clip":  { "enabled": false, "plane": [0, 0, 1, 0] },
      "iso":   { "gradient_h": 0.01, "refine_steps": 0, "show_normals": false, "min_alpha": 1.0,
                 "gradient_filter": "hardware",
                 "material": { "ambient": [1, 1, 1], "diffuse": [1, 1, 1],
                               "specular": [1, 1, 1], "shininess": 256.0 } },
      "light": { "position": [2, 2, 2], "ambient": [0.1, 0.1, 0.1],
                 "diffuse": [1, 1, 1], "specular": [1, 1, 1] }
    }"#;
    let full = Scene::from_json(text, ".".into()).expect("spec example parses");
    let minimal = Scene::from_json(
        r#"{"volume": {"synthetic": {"kind": "marschner_lobb", "n": 16}}}"#,
        ".".into(),
    )
    .unwrap();
    assert_eq!(full, minimal, "the SPEC example's values are the defaults");
}
