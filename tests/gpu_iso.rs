//! The isosurface pass (SPEC §6) on lavapipe with validation: against the CPU reference, against
//! the analytic sphere (hit depth and normals), a gradient-offset and step sweep that must never
//! produce a NaN, and the step at which a thin shell starts to be missed.
//!
//! GPU hit depths come from [`Renderer::render_iso_hits`] (the pass's own `t_hit`, RGBA32F) and
//! GPU normals from the normals view (`N = 2 rgb - 1`, RGBA32F): what is asserted as GPU is what
//! the GPU produced.

mod common;

use common::{Tolerance, assert_close, assert_validation_silent, gpu_render, renderer};
use glam::DVec3;
use vkvol::frame::Frame;
use vkvol::reference::{self, Reference};
use vkvol::render::{OutputFormat, Renderer, VolumeLayout};
use vkvol::scene::camera::View;
use vkvol::scene::{GradientFilter, Scene};
use vkvol::volume::{Volume, Voxels};

/// Iso images hinge on where a ray first crosses the isovalue. Where the sampler's 8-bit
/// weights move a sample across it (silhouettes, grazing rays, TF alpha edges) a pixel flips
/// between surface and background or between layers: any size, so no bound on single pixels.
/// Elsewhere only the normal moves, and a specular lobe of shininess 256 amplifies a 0.1 degree
/// change into a few levels. Bounds: under 2% of pixels beyond 4/255, RMSE under 0.04.
/// Measured on lavapipe (R16 volumes, float filtering there): no outliers, RMSE under 1e-5.
const ISO: Tolerance = Tolerance {
    rmse: 0.04,
    outlier: 4.0 / 255.0,
    outlier_fraction: 0.02,
    max_abs: 1.0,
};

/// R8 volumes: the march's samples go through 8-bit weights (each density off by up to 1/512
/// of the local voxel difference), so more rays flip across the isovalue on Marschner-Lobb's
/// many grazing surfaces. Measured: 2.25% outliers, RMSE 0.032; bounds 4% and 0.05.
const ISO_R8: Tolerance = Tolerance {
    rmse: 0.05,
    outlier_fraction: 0.04,
    ..ISO
};

/// Opaque orange above 0.62, a translucent blue band (alpha 0.4) at 0.45..0.55 that the
/// default `min_alpha = 1` skips, transparent below.
const TF: &str = r#""transfer_function": {"points": [
    {"d": 0.0, "rgba": [0, 0, 0, 0]}, {"d": 0.42, "rgba": [0, 0, 0, 0]},
    {"d": 0.45, "rgba": [0.2, 0.4, 1.0, 0.4]}, {"d": 0.55, "rgba": [0.2, 0.4, 1.0, 0.4]},
    {"d": 0.6, "rgba": [1.0, 0.5, 0.1, 1.0]}, {"d": 1.0, "rgba": [1.0, 0.9, 0.6, 1.0]}]}"#;

fn parse(text: &str) -> Scene {
    Scene::from_json(text, ".".into()).expect("test scene parses")
}

/// Marschner-Lobb (n = 41), iso mode, with `extra` JSON members appended.
fn ml_scene(render: &str, extra: &str, size: u32) -> Scene {
    parse(&format!(
        r#"{{"volume": {{"synthetic": {{"kind": "marschner_lobb", "n": 41}}}},
            "camera": {{"eye": [1.6, 1.9, 2.6], "width": {size}, "height": {size}}},
            "render": {{"mode": "iso", {render}}} {extra}}}"#
    ))
}

/// The sphere field (radius `1 - threshold` in U), iso mode, the light up and to the right.
fn sphere_scene(n: u32, render: &str, extra: &str, size: u32) -> Scene {
    parse(&format!(
        r#"{{"volume": {{"synthetic": {{"kind": "sphere", "n": {n}}}}},
            "camera": {{"eye": [0.6, 0.8, 2.2], "fov_y_deg": 40, "width": {size}, "height": {size}}},
            "light": {{"position": [2, 3, 3]}},
            "render": {{"mode": "iso", "threshold": 0.5, "classification": "gray",
                        "color": [0.9, 0.6, 0.3, 1] {render}}} {extra}}}"#
    ))
}

fn volume_of(scene: &Scene) -> Volume {
    vkvol::load_scene_volume(scene).expect("volume")
}

/// GPU against the CPU reference with [`ISO`].
fn check(name: &str, scene: &Scene, volume: &Volume) -> Option<Frame> {
    check_with(name, scene, volume, ISO)
}

fn check_with(name: &str, scene: &Scene, volume: &Volume, tol: Tolerance) -> Option<Frame> {
    let cpu = reference::render(scene, volume);
    let mut r = renderer()?;
    let gpu = gpu_render(&mut r, scene, volume);
    assert_close(name, &gpu.frame, &cpu, tol);
    assert!(gpu.samples > 0, "{name}: the pass reported no samples");
    let hits = gpu.frame.pixels.iter().filter(|p| p[3] == 1.0).count();
    assert!(hits > 50, "{name}: only {hits} pixels hit the surface");
    Some(gpu.frame)
}

fn render(r: &mut Renderer, scene: &Scene) -> Frame {
    r.render(scene, OutputFormat::Rgba32f)
        .expect("render")
        .frame
}

#[test]
fn iso_gray_colour_refine_0_and_4() {
    for refine in [0, 4] {
        let extra = format!(r#", "iso": {{"refine_steps": {refine}}}"#);
        let scene = ml_scene(
            r#""threshold": 0.5, "classification": "gray", "color": [0.9, 0.6, 0.3, 1]"#,
            &extra,
            64,
        );
        check(&format!("iso_gray_r{refine}"), &scene, &volume_of(&scene));
    }
}

#[test]
fn iso_tf_skips_translucent_candidates() {
    for refine in [0, 4] {
        let extra = format!(r#", {TF}, "iso": {{"refine_steps": {refine}}}"#);
        let scene = ml_scene(r#""threshold": 0.3"#, &extra, 64);
        let volume = volume_of(&scene);
        check(&format!("iso_tf_r{refine}"), &scene, &volume);
        // min_alpha matters here: letting the blue band through gives another image.
        let mut open = scene.clone();
        open.iso.min_alpha = 0.3;
        let (a, b) = (
            reference::render(&scene, &volume),
            reference::render(&open, &volume),
        );
        let d = vkvol::frame::compare(&a, &b, 0.05).expect("same size");
        assert!(
            d.outlier_fraction() > 0.05,
            "min_alpha changed too little: {d}"
        );
    }
}

#[test]
fn iso_clip_plane_and_normals_view() {
    let extra = r#", "clip": {"enabled": true, "plane": [0.3, 0.2, 1.0, -0.1]},
        "iso": {"refine_steps": 4}"#;
    let scene = ml_scene(r#""threshold": 0.5, "classification": "gray""#, extra, 64);
    let volume = volume_of(&scene);
    check("iso_clip", &scene, &volume);
    let mut normals = scene.clone();
    normals.iso.show_normals = true;
    check("iso_clip_normals", &normals, &volume);
    // The refined hits of the reference never lie on the clipped side.
    let cpu = Reference::new(&scene, &volume);
    for py in 0..64 {
        for px in 0..64 {
            if let Some(h) = cpu.hit(px, py) {
                let [a, b, c, d] = scene.clip.plane;
                assert!(
                    a * h.u.x + b * h.u.y + c * h.u.z + d <= 0.0,
                    "hit on the clipped side"
                );
            }
        }
    }
}

#[test]
fn iso_rotated_anisotropic_model() {
    let text = r#"{"volume": {"synthetic": {"kind": "sphere", "n": [40, 28, 20], "spacing": [1, 1, 2]}},
        "model": {"translation": [0.2, -0.1, 0.3], "rotation_deg": [20, 35, -10], "scale": 1.3},
        "camera": {"eye": [0.5, 1.0, 3.8], "width": 64, "height": 64},
        "render": {"mode": "iso", "threshold": 0.4, "classification": "gray"},
        "iso": {"refine_steps": 4, "gradient_h": 0.03}}"#;
    let scene = parse(text);
    let volume = volume_of(&scene);
    check("iso_model", &scene, &volume);
    let mut normals = scene.clone();
    normals.iso.show_normals = true;
    check("iso_model_normals", &normals, &volume);
    // The GPU's world normals against the ellipsoid's exact ones: M^-T, not M.
    let Some(mut r) = renderer() else { return };
    let stats = normal_errors(&mut r, &scene, &volume, 1.0 - scene.render.threshold);
    eprintln!("iso_model normals vs analytic: {stats:?}");
    assert!(stats.count > 300 && stats.bad == 0, "{stats:?}");
    assert!(stats.mean_deg < 2.0, "{stats:?}");
}

#[test]
fn iso_exact_gradient_path_on_8bit() {
    let scene = ml_scene(
        r#""threshold": 0.5, "classification": "gray""#,
        r#", "iso": {"gradient_filter": "exact", "gradient_h": 0.002, "show_normals": true}"#,
        64,
    );
    let volume = common::eight_bit(&volume_of(&scene));
    check_with("iso_exact_8bit_normals", &scene, &volume, ISO_R8);
}

#[test]
fn iso_camera_inside_and_empty() {
    // Inside the sphere's solid part: the first sample at t = 0 is a hit; V must not be NaN.
    let mut scene = sphere_scene(32, "", "", 48);
    scene.camera.eye = [0.05, 0.1, 0.1];
    scene.camera.target = [1.0, 0.3, -1.0];
    let volume = volume_of(&scene);
    check("iso_inside", &scene, &volume);
    // An isovalue above every density: exactly the background, alpha 0.
    let mut empty = sphere_scene(32, "", r#", "background": [0.25, 0.5, 0.75]"#, 48);
    empty.render.threshold = 1.0;
    let Some(mut r) = renderer() else { return };
    let out = gpu_render(&mut r, &empty, &volume);
    assert!(
        out.frame
            .pixels
            .iter()
            .all(|p| *p == [0.25, 0.5, 0.75, 0.0])
    );
}

/// Normal errors against the sphere's exact radial normal at the GPU's own hit points.
#[derive(Clone, Copy, Debug, Default)]
struct NormalStats {
    mean_deg: f64,
    max_deg: f64,
    count: usize,
    /// Non-finite channels in any output, plus hit normals that are not unit length (a NaN
    /// that a clamp turned into 0 or 1 shows here).
    bad: usize,
}

/// Renders hits, the normals view and Phong, and measures the normal angle error over the hits
/// against `normalize(M^-T u)` (the sphere field's `-g` direction). `radius` guards: hits whose
/// `|u|` is off by more than 0.05 count as bad.
fn normal_errors(r: &mut Renderer, scene: &Scene, volume: &Volume, radius: f64) -> NormalStats {
    r.upload_volume(volume).expect("upload");
    let view = View::new(scene, volume.extent());
    let hits = r.render_iso_hits(scene).expect("hits");
    let mut ns = scene.clone();
    ns.iso.show_normals = true;
    let normals = render(r, &ns);
    let mut phong = scene.clone();
    phong.iso.show_normals = false;
    let lit = render(r, &phong);
    assert_validation_silent(r.device());
    let mut s = NormalStats {
        bad: hits.non_finite_count() + normals.non_finite_count() + lit.non_finite_count(),
        ..Default::default()
    };
    let mut sum = 0.0;
    for py in 0..hits.height {
        for px in 0..hits.width {
            let h = hits.at(px, py);
            if h[3] != 1.0 {
                continue;
            }
            let c = normals.at(px, py);
            let n_gpu = DVec3::new(c[0].into(), c[1].into(), c[2].into()) * 2.0 - 1.0;
            let p_world = view.eye_world + f64::from(h[0]) * view.dir_world(px, py);
            let u = view.unit_from_world.transform_point3(p_world);
            if (n_gpu.length() - 1.0).abs() > 1e-3 || (u.length() - radius).abs() > 0.05 {
                s.bad += 1;
                continue;
            }
            let exact = (view.normal_from_unit() * u).normalize();
            let deg = n_gpu
                .normalize()
                .dot(exact)
                .clamp(-1.0, 1.0)
                .acos()
                .to_degrees();
            sum += deg;
            s.max_deg = s.max_deg.max(deg);
            s.count += 1;
        }
    }
    s.mean_deg = sum / s.count.max(1) as f64;
    s
}

/// Mean and max `|t_gpu - t_exact|` over pixels that meet the sphere of `radius` at an
/// incidence cosine above 0.3 (silhouette pixels left out: there a step decides hit or miss).
fn depth_errors(r: &mut Renderer, scene: &Scene, volume: &Volume, radius: f64) -> (f64, f64) {
    r.upload_volume(volume).expect("upload");
    let view = View::new(scene, volume.extent());
    let hits = r.render_iso_hits(scene).expect("hits");
    assert_validation_silent(r.device());
    let (mut sum, mut max, mut count) = (0.0, 0.0f64, 0);
    for py in 0..hits.height {
        for px in 0..hits.width {
            let dir_world = view.dir_world(px, py);
            let e = view.eye_unit();
            let d = view.unit_from_world.transform_vector3(dir_world);
            // |e + t d| = radius: t is world distance because d carries the unit world step.
            let (a, b, c) = (d.dot(d), 2.0 * e.dot(d), e.dot(e) - radius * radius);
            let disc = b * b - 4.0 * a * c;
            if disc <= 0.0 {
                continue;
            }
            let t_exact = (-b - disc.sqrt()) / (2.0 * a);
            let n = (view.normal_from_unit() * (e + t_exact * d)).normalize();
            if n.dot(-dir_world) < 0.3 {
                continue;
            }
            let h = hits.at(px, py);
            assert_eq!(h[3], 1.0, "pixel ({px}, {py}) misses the sphere");
            let err = (f64::from(h[0]) - t_exact).abs();
            sum += err;
            max = max.max(err);
            count += 1;
        }
    }
    assert!(count > 500, "only {count} pixels measured");
    (sum / f64::from(count), max)
}

#[test]
fn sphere_hit_depth_refinement() {
    let Some(mut r) = renderer() else { return };
    let step = 0.02;
    let mut errs = Vec::new();
    for refine in [0, 4] {
        let scene = sphere_scene(
            64,
            &format!(r#", "step": {step}"#),
            &format!(r#", "iso": {{"refine_steps": {refine}}}"#),
            64,
        );
        let volume = volume_of(&scene);
        let (mean, max) = depth_errors(&mut r, &scene, &volume, 0.5);
        eprintln!("sphere depth error, refine {refine}: mean {mean:.6} max {max:.6}");
        errs.push((mean, max));
    }
    let ((m0, x0), (m4, x4)) = (errs[0], errs[1]);
    // Without refinement the hit is the first sample past the surface: error in [0, step).
    assert!(x0 < step + 2e-3 && m0 > 0.25 * step, "refine 0: {m0} {x0}");
    // Four halvings: bracket step / 16, plus the trilinear field's own offset from the sphere.
    assert!(x4 < step / 16.0 + 2e-3, "refine 4 max {x4}");
    assert!(
        m0 / m4 >= 4.0,
        "refinement reduced the mean error only {:.2}x",
        m0 / m4
    );
    eprintln!(
        "refinement reduces the mean depth error {:.1}x, the max {:.1}x",
        m0 / m4,
        x0 / x4
    );
}

#[test]
fn sphere_normals_exact_path_one_texel() {
    let Some(mut r) = renderer() else { return };
    let h = 2.0 / 64.0;
    let scene = sphere_scene(
        64,
        "",
        &format!(
            r#", "iso": {{"refine_steps": 4, "gradient_h": {h}, "gradient_filter": "exact"}}"#
        ),
        64,
    );
    let stats = normal_errors(&mut r, &scene, &volume_of(&scene), 0.5);
    eprintln!("sphere normals, exact path, h = one texel: {stats:?}");
    assert!(stats.count > 800 && stats.bad == 0, "{stats:?}");
    assert!(stats.mean_deg < 1.0 && stats.max_deg < 3.0, "{stats:?}");
}

const SWEEP_H: [f64; 8] = [1e-4, 3e-4, 1e-3, 3e-3, 0.01, 2.0 / 64.0, 0.1, 0.2];

#[test]
fn stability_sweep_and_table() {
    let Some(mut r) = renderer() else { return };
    // The table in a layout the device filters (corner texels take f32 weights; see the end).
    let default = r.volume_layout();
    r.set_volume_layout(Some(VolumeLayout::SlicePairs));
    let sphere = sphere_scene(64, "", r#", "iso": {"refine_steps": 4}"#, 48);
    let sphere16 = volume_of(&sphere);
    let sphere8 = common::eight_bit(&sphere16);
    let ml = ml_scene(r#""threshold": 0.5, "classification": "gray""#, "", 48);
    let ml16 = volume_of(&ml);
    let filters = [GradientFilter::Hardware, GradientFilter::Exact];
    println!("| h | filter | bits | mean deg | max deg | NaN/bad |");
    println!("| --- | --- | --- | --- | --- | --- |");
    let mut table = Vec::new();
    for (bits, vol) in [(16, &sphere16), (8, &sphere8)] {
        for &filter in &filters {
            for h in SWEEP_H {
                let mut s = sphere.clone();
                s.iso.gradient_h = h;
                s.iso.gradient_filter = filter;
                let st = normal_errors(&mut r, &s, vol, 0.5);
                println!(
                    "| {h:.4} | {filter:?} | {bits} | {:.3} | {:.2} | {} |",
                    st.mean_deg, st.max_deg, st.bad
                );
                assert_eq!(st.bad, 0, "h {h} {filter:?} {bits}-bit: {st:?}");
                table.push((h, filter, bits, st));
            }
        }
    }
    // Every step and offset on both fields: never a NaN or Inf, never a non-unit normal.
    for (scene, vol, name) in [(&sphere, &sphere16, "sphere"), (&ml, &ml16, "ml")] {
        r.upload_volume(vol).expect("upload");
        for step in [0.001, 0.01, 0.1] {
            for h in SWEEP_H {
                for &filter in &filters {
                    let mut s = scene.clone();
                    (s.render.step, s.iso.gradient_h, s.iso.gradient_filter) = (step, h, filter);
                    s.iso.show_normals = true;
                    let normals = render(&mut r, &s);
                    s.iso.show_normals = false;
                    let lit = render(&mut r, &s);
                    let hits = r.render_iso_hits(&s).expect("hits");
                    let bad = normals.non_finite_count()
                        + lit.non_finite_count()
                        + hits.non_finite_count()
                        + normals
                            .pixels
                            .iter()
                            .filter(|p| p[3] == 1.0)
                            .filter(|p| {
                                let n = DVec3::new(p[0].into(), p[1].into(), p[2].into());
                                ((n * 2.0 - 1.0).length() - 1.0).abs() > 1e-3
                            })
                            .count();
                    assert_eq!(
                        bad, 0,
                        "{name} step {step} h {h} {filter:?}: {bad} bad pixels"
                    );
                }
            }
        }
        assert_validation_silent(r.device());
    }
    // At offsets under the sampler's weight resolution (1/256 texel) the 8-bit hardware path
    // is blocky; the exact path is not.
    let find = |h: f64, f: GradientFilter, bits: i32| {
        table
            .iter()
            .find(|(th, tf, tb, _)| *th == h && *tf == f && *tb == bits)
            .map(|e| e.3)
            .expect("row")
    };
    for h in [1e-4, 3e-4, 1e-3] {
        let (hw, ex) = (
            find(h, GradientFilter::Hardware, 8),
            find(h, GradientFilter::Exact, 8),
        );
        assert!(
            ex.mean_deg < 0.5 * hw.mean_deg,
            "h {h}: exact {ex:?} vs hardware {hw:?}"
        );
    }
    // Corner texels interpolate with f32 weights: there the sampler's path is as fine as the
    // exact one at the smallest offset.
    r.set_volume_layout(Some(VolumeLayout::Corners));
    let mut s = sphere.clone();
    s.iso.gradient_h = 1e-4;
    let [hw, ex] = filters.map(|filter| {
        s.iso.gradient_filter = filter;
        normal_errors(&mut r, &s, &sphere8, 0.5)
    });
    assert!(
        hw.mean_deg < 1.1 * ex.mean_deg,
        "corner texels, h 1e-4: exact {ex:?} vs the sampler's path {hw:?}"
    );
    r.set_volume_layout(default);
}

#[test]
fn thin_shell_missed_by_large_steps() {
    // A shell |r - 0.6| < 0.02 above the isovalue 0.75 (a tent of half-width 0.08 through it):
    // 0.04 thick along the radius, so steps beyond about 0.04 can step over it.
    let base = sphere_scene(64, r#", "step": 0.002"#, "", 64);
    let mut volume = volume_of(&base);
    let n = volume.voxels.len();
    volume.voxels = Voxels::U16(
        (0..n)
            .map(|i| {
                let radius = 1.0 - volume.voxels.normalized(i);
                let tent = (1.0 - (radius - 0.6).abs() / 0.08).clamp(0.0, 1.0);
                (tent * 65535.0).round() as u16
            })
            .collect(),
    );
    let mut fine = base.clone();
    fine.render.threshold = 0.75;
    let Some(mut r) = renderer() else { return };
    r.upload_volume(&volume).expect("upload");
    let truth = r.render_iso_hits(&fine).expect("hits");
    let front = truth.pixels.iter().filter(|p| p[3] == 1.0).count();
    assert!(front > 1000, "the fine march hits {front} pixels");
    let mut onset = None;
    for step in [
        0.005, 0.01, 0.02, 0.03, 0.035, 0.04, 0.045, 0.05, 0.06, 0.08, 0.1,
    ] {
        let mut s = fine.clone();
        s.render.step = step;
        let hits = r.render_iso_hits(&s).expect("hits");
        // A front-shell hit: within 0.05 of the fine march's first hit.
        let kept = truth
            .pixels
            .iter()
            .zip(&hits.pixels)
            .filter(|(t, h)| t[3] == 1.0 && h[3] == 1.0 && (t[0] - h[0]).abs() < 0.05)
            .count();
        let missed = 1.0 - kept as f64 / front as f64;
        eprintln!(
            "thin shell: step {step}: {:.2}% of front hits missed",
            100.0 * missed
        );
        if missed > 0.0 && onset.is_none() {
            onset = Some(step);
        }
        if step <= 0.02 {
            assert_eq!(missed, 0.0, "step {step} already misses the shell");
        }
        if step >= 0.1 {
            assert!(missed > 0.2, "step {step} misses only {missed}");
        }
    }
    assert_validation_silent(r.device());
    eprintln!("thin shell (0.04 thick): first misses at step {onset:?}");
    // Measured on lavapipe: the first misses at step 0.04, the shell's thickness.
    let onset = onset.expect("large steps miss the shell");
    assert!(
        (0.035..=0.05).contains(&onset),
        "misses start at step {onset}"
    );
}
