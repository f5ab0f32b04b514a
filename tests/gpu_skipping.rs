//! Empty-space skipping changes nothing but the sample count (issue 7), on lavapipe with
//! validation on.

mod common;

use common::{assert_validation_silent, renderer};
use vkvol::render::{OutputFormat, Rendered, Renderer};
use vkvol::scene::Scene;
use vkvol::volume::{Volume, Voxels};

fn render(r: &mut Renderer, scene: &Scene, skip: bool) -> Rendered {
    let mut scene = scene.clone();
    scene.render.empty_space_skipping = skip;
    let out = r.render(&scene, OutputFormat::Rgba32f).expect("render");
    assert_validation_silent(r.device());
    out
}

/// Renders with and without skipping and requires bit-identical images: skipped samples sit on
/// the same lattice and would have added exactly nothing. Returns (samples off, samples on).
fn same_with_and_without(name: &str, scene: &Scene, volume: &Volume) -> Option<(u64, u64)> {
    let mut r = renderer()?;
    r.upload_volume(volume).expect("upload");
    let off = render(&mut r, scene, false);
    let on = render(&mut r, scene, true);
    let differing = common::changed_pixels(&off.frame, &on.frame);
    assert_eq!(
        differing, 0,
        "{name}: {differing} pixels change with skipping"
    );
    assert!(
        on.samples <= off.samples,
        "{name}: skipping took more samples"
    );
    // Two images the GPU never wrote would also agree.
    assert!(
        on.frame.pixels.iter().any(|p| p[3] > 0.0),
        "{name}: the GPU drew nothing"
    );
    eprintln!("{name}: samples {} -> {}", off.samples, on.samples);
    Some((off.samples, on.samples))
}

fn scene(json: &str) -> Scene {
    Scene::from_json(json, ".".into()).expect("test scene")
}

const SPHERE: &str = r#""volume": {"synthetic": {"kind": "sphere", "n": 40}},
    "camera": {"eye": [1.2, 1.5, 2.8], "width": 64, "height": 64}"#;

/// Opaque only for d above 0.5: the sphere's outer half (d < 0.5) is empty space.
const CORE_TF: &str = r#""transfer_function": {"points": [{"d": 0, "rgba": [0, 0, 0, 0]},
    {"d": 0.5, "rgba": [0, 0, 0, 0]}, {"d": 0.7, "rgba": [1, 0.5, 0.2, 0.2]},
    {"d": 1, "rgba": [1, 1, 1, 0.8]}]}"#;

#[test]
fn every_pass_gives_the_same_image() {
    let cases = [
        ("dvr_tf", format!("{{{SPHERE}, {CORE_TF}}}")),
        (
            "dvr_tf_jitter_clip_corrected",
            format!(
                r#"{{{SPHERE}, {CORE_TF}, "render": {{"jitter": true, "step": 0.013,
                "opacity_correction": {{"reference_step": 0.01}}}},
                "clip": {{"enabled": true, "plane": [1, 0.3, 0, -0.1]}}}}"#
            ),
        ),
        (
            "dvr_preint",
            format!(r#"{{{SPHERE}, {CORE_TF}, "render": {{"preintegrated": true}}}}"#),
        ),
        (
            "dvr_preint_jitter_clip",
            format!(
                r#"{{{SPHERE}, {CORE_TF}, "render": {{"jitter": true, "step": 0.013,
                "preintegrated": true, "opacity_correction": {{"reference_step": 0.01}}}},
                "clip": {{"enabled": true, "plane": [1, 0.3, 0, -0.1]}}}}"#
            ),
        ),
        (
            // Visible only below the threshold: a segment with one end above it integrates
            // the TF between its ends, so the bricks reaching from 0.1 to 0.5 are not empty
            // for pre-integration (they are for the point samples of DVR).
            "dvr_preint_below_threshold",
            format!(
                r#"{{{SPHERE}, "transfer_function": {{"points": [{{"d": 0, "rgba": [0, 0, 0, 0]}},
                {{"d": 0.1, "rgba": [0, 0, 0, 0]}}, {{"d": 0.2, "rgba": [1, 0.5, 0.2, 0.6]}},
                {{"d": 0.3, "rgba": [0, 0, 0, 0]}}, {{"d": 1, "rgba": [0, 0, 0, 0]}}]}},
                "render": {{"preintegrated": true,
                "threshold": 0.5}}}}"#
            ),
        ),
        ("dvr_gray_threshold", format!(r#"{{{SPHERE}, "render": {{"classification": "gray", "threshold": 0.6}}}}"#)),
        ("mip_threshold", format!(r#"{{{SPHERE}, "render": {{"mode": "mip", "threshold": 0.55}}}}"#)),
        ("iso_refined", format!(r#"{{{SPHERE}, "render": {{"mode": "iso", "threshold": 0.6, "classification": "gray"}}, "iso": {{"refine_steps": 4}}}}"#)),
        ("iso_tf", format!(r#"{{{SPHERE}, {CORE_TF}, "render": {{"mode": "iso", "threshold": 0.55}}, "iso": {{"min_alpha": 0.1, "refine_steps": 2}}}}"#)),
        (
            "dvr_rotated_anisotropic",
            r#"{"volume": {"synthetic": {"kind": "sphere", "n": [40, 28, 20], "spacing": [1, 1, 2]}},
               "model": {"rotation_deg": [20, 35, -10], "translation": [0.1, 0, 0]},
               "camera": {"eye": [0.5, 1.0, 3.5], "width": 64, "height": 48},
               "transfer_function": {"points": [{"d": 0, "rgba": [0, 0, 0, 0]}, {"d": 0.45, "rgba": [0, 0, 0, 0]}, {"d": 1, "rgba": [1, 1, 1, 1]}]}}"#
                .to_string(),
        ),
    ];
    for (name, json) in cases {
        let s = scene(&json);
        let volume = vkvol::load_scene_volume(&s).unwrap();
        let Some((off, on)) = same_with_and_without(name, &s, &volume) else {
            return;
        };
        // Half the sphere's radius is transparent: a good share of samples must go.
        if !name.starts_with("dvr_rotated") && !name.ends_with("below_threshold") {
            assert!(
                on * 10 < off * 9,
                "{name}: skipping saved under 10% ({off} -> {on})"
            );
        }
    }
}

#[test]
fn marschner_lobb_with_the_default_scene() {
    let s = Scene::builtin_default();
    let mut s = s;
    s.camera.width = 64;
    s.camera.height = 64;
    let volume = vkvol::load_scene_volume(&s).unwrap();
    same_with_and_without("default_scene", &s, &volume);
}

/// A volume of zeros with one plane of full voxels at x = B (the brick side): the first voxel
/// of the second brick. Trilinear samples at texel x in (B - 1, B) lie in the first brick but
/// read voxel B.
fn plane_at_brick_border() -> Volume {
    let side = vkvol::render::skipping::BRICK_SIDE;
    varying_along_x("plane", 3 * side, |x| if x == side { 255 } else { 0 })
}

/// An `n`³ 8-bit volume whose voxels depend on x only: `value(x)`.
fn varying_along_x(name: &str, n: u32, value: impl Fn(u32) -> u8) -> Volume {
    let row: Vec<u8> = (0..n).map(value).collect();
    common::u8_volume(name, [n; 3], row.repeat((n * n) as usize))
}

#[test]
fn a_sample_straddling_a_brick_border_is_kept() {
    // Looking along z, every ray is at fixed x: the columns whose texel x is in (B - 1, B) see
    // the plane only through samples in brick 0, whose own voxels (0..B) are all zero. Without
    // the one-voxel apron that brick would be empty and those columns would lose the plane.
    let volume = plane_at_brick_border();
    let s = scene(
        r#"{"volume": {"synthetic": {"kind": "sphere", "n": 4}},
            "camera": {"eye": [0, 0, 40], "fov_y_deg": 0.2625, "width": 96, "height": 8},
            "transfer_function": {"points": [{"d": 0, "rgba": [0, 0, 0, 0]}, {"d": 0.01, "rgba": [0, 0, 0, 0]}, {"d": 0.02, "rgba": [1, 1, 1, 0.3]}, {"d": 1, "rgba": [1, 1, 1, 0.3]}]}}"#,
    );
    let Some((off, on)) = same_with_and_without("brick_border", &s, &volume) else {
        return;
    };
    assert!(
        on < off,
        "the empty bricks around the plane should be skipped"
    );
    // And the columns in question do show the plane.
    let mut r = renderer().unwrap();
    let frame = render(&mut r, &s, true).frame;
    let lit: Vec<u32> = (0..96).filter(|&x| frame.at(x, 4)[0] > 0.01).collect();
    assert!(!lit.is_empty(), "the plane is invisible");
}

#[test]
fn the_mask_follows_the_transfer_function() {
    let hidden = scene(&format!("{{{SPHERE}, {CORE_TF}}}"));
    let volume = vkvol::load_scene_volume(&hidden).unwrap();
    let Some(mut r) = renderer() else { return };
    r.upload_volume(&volume).unwrap();
    let before = render(&mut r, &hidden, true);
    // Now the outer shell (d in 0.1..0.4) becomes visible: bricks skipped a moment ago must
    // be sampled again, and the image must match a render without skipping.
    let mut shown = hidden.clone();
    shown.transfer_function = vkvol::transfer::TransferFunction::Points(vec![
        vkvol::transfer::Point {
            d: 0.0,
            rgba: [0.0; 4],
        },
        vkvol::transfer::Point {
            d: 0.1,
            rgba: [0.0, 0.4, 1.0, 0.3],
        },
        vkvol::transfer::Point {
            d: 0.4,
            rgba: [0.0, 0.4, 1.0, 0.3],
        },
        vkvol::transfer::Point {
            d: 0.5,
            rgba: [0.0; 4],
        },
        vkvol::transfer::Point {
            d: 1.0,
            rgba: [0.0; 4],
        },
    ]);
    let after = render(&mut r, &shown, true);
    let reference = render(&mut r, &shown, false);
    assert_eq!(
        after.frame.pixels, reference.frame.pixels,
        "stale mask after a TF change"
    );
    assert_ne!(after.frame.pixels, before.frame.pixels);
    assert!(
        after.samples > before.samples,
        "the newly visible shell was not sampled"
    );
    drop(r);
}

/// A slab from voxel x = B + 2 on (n = 4 B): the bricks at x = 0 are empty, their one-voxel
/// apron included. A quarter of the bricks is under the third where DVR walks every run, so it
/// skips only the empty bricks at each ray's ends (`occupied_span`). Rays along +x enter through the empty
/// brick, rays along -x leave through it; a faint TF lets them cross the whole slab.
fn slab_after_first_brick() -> Volume {
    let side = vkvol::render::skipping::BRICK_SIDE;
    varying_along_x("slab", 4 * side, |x| if x >= side + 2 { 200 } else { 0 })
}

#[test]
fn few_empty_bricks_are_skipped_at_the_rays_ends_only() {
    let volume = slab_after_first_brick();
    for (name, eye) in [("entry", "[-3, 0.4, 0.3]"), ("exit", "[3, 0.3, -0.4]")] {
        let s = scene(&format!(
            r#"{{"volume": {{"synthetic": {{"kind": "sphere", "n": 4}}}},
                "camera": {{"eye": {eye}, "width": 48, "height": 48}},
                "render": {{"step": 0.01}},
                "transfer_function": {{"points": [{{"d": 0, "rgba": [0, 0, 0, 0]}},
                    {{"d": 0.5, "rgba": [0, 0, 0, 0]}}, {{"d": 0.7, "rgba": [1, 0.6, 0.2, 0.01]}},
                    {{"d": 1, "rgba": [1, 1, 1, 0.01]}}]}}}}"#
        ));
        let Some((off, on)) = same_with_and_without(&format!("slab_{name}"), &s, &volume) else {
            return;
        };
        assert!(
            on < off,
            "slab_{name}: the empty end brick should be skipped"
        );
    }
}

/// An `n`³ 8-bit volume of 200 inside the box `[lo, hi)³` but for a cavity `[lo + t, hi - t)³`
/// (none where `t` is 0), 0 elsewhere.
fn box_shell(n: u32, lo: u32, hi: u32, t: u32) -> Volume {
    let inside = |v: u32, a: u32, b: u32| v >= a && v < b;
    let mut data = Vec::with_capacity((n * n * n) as usize);
    for z in 0..n {
        for y in 0..n {
            for x in 0..n {
                let in_box = [x, y, z].iter().all(|&v| inside(v, lo, hi));
                let in_cavity = t > 0 && [x, y, z].iter().all(|&v| inside(v, lo + t, hi - t));
                data.push(if in_box && !in_cavity { 200 } else { 0 });
            }
        }
    }
    common::u8_volume("box shell", [n; 3], data)
}

#[test]
fn mip_walks_its_runs_only_where_cavities_make_it_pay() {
    use vkvol::render::params::{FLAG_SKIP, FLAG_SKIP_ENTRY};
    let side = vkvol::render::skipping::BRICK_SIDE;
    let s = scene(
        r#"{"volume": {"synthetic": {"kind": "sphere", "n": 4}},
            "camera": {"eye": [1.4, 1.1, 2.7], "width": 48, "height": 48},
            "render": {"mode": "mip", "classification": "gray", "threshold": 0.1}}"#,
    );
    // A hollow box whose cavity holds whole bricks (8 of 216), and the same box solid; the
    // bricks around the box are empty.
    for (name, thickness, walk) in [("hollow", 2, true), ("solid", 0, false)] {
        let volume = box_shell(6 * side, side + 2, 5 * side - 2, thickness);
        let Some((off, on)) = same_with_and_without(&format!("mip_{name}"), &s, &volume) else {
            return;
        };
        assert!(
            on < off,
            "mip_{name}: skipping saved nothing ({off} -> {on})"
        );
        let Some(mut r) = renderer() else { return };
        r.upload_volume(&volume).expect("upload");
        let flags = render(&mut r, &s, true).flags;
        let expected = if walk { FLAG_SKIP } else { FLAG_SKIP_ENTRY };
        assert_eq!(
            flags & (FLAG_SKIP | FLAG_SKIP_ENTRY),
            expected,
            "mip_{name}: flags {flags:#x}"
        );
    }
}

/// Shaded DVR with precomputed gradients of 8-bit data composites from the gradient volume's
/// read and reads on through clear samples with the volume's own (`MARCH_VISIBLE`): where the
/// runs fall must not change which samples are composited, so skipping still changes nothing.
#[test]
fn shaded_precomputed_8_bit_is_the_same_with_and_without_skipping() {
    use vkvol::render::params::FLAG_GRADIENT_DENSITY;
    let s = scene(&format!(
        r#"{{{SPHERE}, {CORE_TF}, "render": {{"threshold": 0.45,
            "shading": {{"ambient": 0.2, "diffuse": 0.7, "specular": 0.3, "shininess": 10.0,
                         "gradients": "precomputed"}}}}}}"#
    ));
    let sphere = vkvol::load_scene_volume(&s).unwrap();
    let mut volume = sphere.clone();
    volume.voxels = Voxels::U8(
        (0..sphere.voxels.len())
            .map(|i| (sphere.voxels.normalized(i) * 255.0).round() as u8)
            .collect(),
    );
    let Some((off, on)) = same_with_and_without("shaded_precomputed_8bit", &s, &volume) else {
        return;
    };
    assert!(on < off, "skipping saved nothing ({off} -> {on})");
    let Some(mut r) = renderer() else { return };
    r.upload_volume(&volume).expect("upload");
    let flags = render(&mut r, &s, true).flags;
    assert!(
        flags & FLAG_GRADIENT_DENSITY != 0,
        "the scene takes densities from the gradient volume: flags {flags:#x}"
    );
}
