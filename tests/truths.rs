//! Truths that share no code with the renderer: every expected value here is worked out in the
//! test from SPEC's definitions (the `points` interpolation of §1, the LUT texel rule of §4,
//! opacity correction, front-to-back compositing in closed form, the ray of §3, the sphere
//! field of §1), never from `Lut`, `bake`, the pre-integration table or the CPU reference. The
//! GPU-against-reference tests cannot see a bug the two sides share; these can. Each case is
//! checked on the GPU and on the CPU reference (the pre-integration integrals on the table).
//!
//! | test | pins | a shared bug it fails on |
//! | --- | --- | --- |
//! | `constant_density_*` | TF interpolation, LUT lookup, correction, compositing, output | LUT read at `d * 0.98`; entries baked at `i / N` |
//! | `a_lut_texel_centre_reads_its_own_entry` | entry `i` holds the TF at `(i + 0.5) / N` | entries baked at `i / N` (reads 0 instead of the peak) |
//! | `an_alpha_step_at_d_puts_the_iso_hit_at_radius_one_minus_d` | iso hit depth on the analytic sphere | both |
//! | `samples_land_on_*` | the sample lattice and the jitter offset of SPEC 3 | a changed noise constant |
//! | `early_termination_*` | "stop once A >= early_termination" at equality | a strict `>` |
//! | `preintegration_of_*` | the table against the closed-form integral | both |

mod common;

use common::{assert_validation_silent, constant_volume, gpu_render, renderer};
use vkvol::reference::Reference;
use vkvol::scene::Scene;
use vkvol::transfer::preint::PreintTable;
use vkvol::transfer::{Point, TransferFunction};

/// SPEC 4's LUT size, written out here rather than read from the crate.
const N: f64 = 256.0;

/// How far a GPU pixel may be from the closed form. The densities are exact (a constant R16
/// texture filters to its value), the LUT and the table are f32 textures read at or near a
/// texel centre, and at most 20 samples are composited in f32: measured errors are ~1e-6. The
/// bound, 1/8 of a PNG level, is still 8x under the smallest change a planted shared bug
/// makes to these pixels (entries baked at `i / N` move the colour by ~4e-3).
const GPU_TOL: f64 = 5e-4;

/// The CPU reference computes in f64: only rounding separates it from the closed form.
const CPU_TOL: f64 = 1e-9;

/// A piecewise-linear transfer function, `(d, rgba)` points, evaluated as SPEC 1 defines it.
struct Tf(&'static [(f64, [f64; 4])]);

impl Tf {
    /// The function at `d`: linear between the two points around it.
    fn eval(&self, d: f64) -> [f64; 4] {
        for w in self.0.windows(2) {
            let ((d0, a), (d1, b)) = (w[0], w[1]);
            if d <= d1 {
                let t = if d1 > d0 { (d - d0) / (d1 - d0) } else { 1.0 };
                return std::array::from_fn(|c| a[c] + t * (b[c] - a[c]));
            }
        }
        self.0[self.0.len() - 1].1
    }

    /// True when SPEC 4's lookup at `d` must give exactly `eval(d)`: the two texels around
    /// `d N - 0.5`, at `(i + 0.5) / N` and `(i + 1.5) / N`, lie on one linear piece, and the
    /// linear interpolation of two points of a line is the line.
    fn lut_is_exact_at(&self, d: f64) -> bool {
        let lo = ((d * N - 0.5).floor() + 0.5) / N;
        let hi = lo + 1.0 / N;
        self.0.windows(2).any(|w| w[0].0 <= lo && hi <= w[1].0)
    }

    fn json(&self) -> String {
        let points: Vec<String> = self
            .0
            .iter()
            .map(|(d, c)| format!(r#"{{"d": {d:?}, "rgba": {c:?}}}"#))
            .collect();
        format!(r#"{{"points": [{}]}}"#, points.join(", "))
    }

    fn to_transfer_function(&self) -> TransferFunction {
        TransferFunction::Points(self.0.iter().map(|&(d, rgba)| Point { d, rgba }).collect())
    }
}

/// Colour ramps from red to green and alpha from 0 to 0.2 over [0.35, 0.45]; at d = 0.4 (the
/// constant volumes' density) that is rgb (0.5, 0.5, 0.4), alpha 0.1, on steep slopes so a
/// lookup in the wrong place shows.
const RAMP: Tf = Tf(&[
    (0.0, [0.0; 4]),
    (0.35, [1.0, 0.0, 0.2, 0.0]),
    (0.45, [0.0, 1.0, 0.6, 0.2]),
    (1.0, [1.0, 1.0, 1.0, 0.5]),
]);

/// 0.4 = 26214 / 65535 exactly (65535 = 5 * 13107), and 0.4 = 102 / 255 is a pre-integration
/// table entry.
const Q_04: u16 = 26214;

/// The scene of the constant cases: the eye on +z, a 9x9 image whose centre pixel (4, 4) looks
/// straight down -z through the cube, entering U at t = 2.5 and leaving at t = 4.5; the output
/// rule with a non-trivial intensity, colour and background, early termination at its default
/// 0.99 (above every case's opacity but one's). The `volume` key only satisfies
/// the scene format: the tests upload their own constant volume.
fn constant_scene(tf: &Tf, window: [f64; 2], render: &str) -> Scene {
    let text = format!(
        r#"{{"volume": {{"synthetic": {{"kind": "sphere", "n": 8}}, "window": {window:?}}},
            "camera": {{"eye": [0, 0, 3.5], "target": [0, 0, 0], "up": [0, 1, 0],
                        "fov_y_deg": 45, "width": 9, "height": 9}},
            "background": [0.1, 0.2, 0.3],
            "render": {{"step": 0.11, "intensity": 1.5,
                        "color": [0.8, 1.0, 0.6, 1.0] {render}}},
            "transfer_function": {}}}"#,
        tf.json()
    );
    Scene::from_json(&text, ".".into()).expect("test scene parses")
}

const CENTRE: (u32, u32) = (4, 4);
const STEP: f64 = 0.11;

/// Samples on the centre ray: `t_k = 2.5 + k step < 4.5` (SPEC 3), none within 1e-3 of the
/// exit, so f32 arithmetic cannot add or drop one.
fn centre_samples(step: f64) -> u32 {
    let (t0, t1) = (2.5, 4.5);
    let n = (0..).take_while(|&k| t0 + f64::from(k) * step < t1).count() as u32;
    let last = t0 + f64::from(n - 1) * step;
    assert!(t1 - last > 1e-3 && t0 + f64::from(n) * step - t1 > 1e-3);
    n
}

/// SPEC 4 in closed form for `terms` equal samples of colour `rgb` and opacity `alpha`, each
/// corrected by `exponent` (`alpha' = 1 - (1 - alpha)^exponent`): front to back, sample `k`
/// adds `(1 - A_k) alpha'` with `1 - A_k = (1 - alpha')^k`, so `A = 1 - (1 - alpha')^n` and
/// `C = rgb A`; then the output rule with the scene's intensity, colour and background.
fn closed_form(rgb: [f64; 3], alpha: f64, exponent: f64, terms: u32) -> [f64; 4] {
    let a = 1.0 - (1.0 - alpha).powf(exponent);
    let big_a = 1.0 - (1.0 - a).powi(terms as i32);
    let (intensity, color, background) = (1.5, [0.8, 1.0, 0.6], [0.1, 0.2, 0.3]);
    let ch = |i: usize| {
        (rgb[i] * big_a * intensity * color[i] + (1.0 - big_a) * background[i]).clamp(0.0, 1.0)
    };
    [ch(0), ch(1), ch(2), big_a]
}

fn assert_pixel(name: &str, side: &str, got: [f64; 4], want: [f64; 4], tol: f64) {
    let err = (0..4).map(|c| (got[c] - want[c]).abs()).fold(0.0, f64::max);
    eprintln!("{name} ({side}): {got:.6?}, closed form {want:.6?}, max error {err:.2e}");
    assert!(
        err <= tol,
        "{name}: the {side} pixel {got:?} is not the closed form {want:?} (max error {err:.2e} > {tol:.0e})"
    );
}

/// The centre pixel on the CPU reference and on the GPU against `want`.
fn check_constant(name: &str, scene: &Scene, q: u16, want: [f64; 4]) {
    check_constant_within(name, scene, q, want, CPU_TOL);
}

/// The pre-integration table's own floor on its diagonal between nodes (measured: 8.2e-5 in
/// colour, 2e-6 in alpha, over the 19 segments of the centre ray); a planted LUT or segment bug
/// moves the pixel by 1e-3 or more.
const PREINT_TOL: f64 = 2e-4;

fn check_constant_within(name: &str, scene: &Scene, q: u16, want: [f64; 4], cpu_tol: f64) {
    let volume = constant_volume(8, q);
    let (px, py) = CENTRE;
    let cpu = Reference::new(scene, &volume).pixel(px, py);
    assert_pixel(name, "CPU reference", cpu, want, cpu_tol);
    let Some(mut r) = renderer() else { return };
    let gpu = gpu_render(&mut r, scene, &volume).frame.at(px, py);
    assert_pixel(name, "GPU", gpu.map(f64::from), want, GPU_TOL);
}

#[test]
fn constant_density_plain_compositing() {
    let d = 0.4;
    assert!(RAMP.lut_is_exact_at(d));
    let c = RAMP.eval(d);
    let n = centre_samples(STEP);
    assert_eq!(n, 19);
    let want = closed_form([c[0], c[1], c[2]], c[3], 1.0, n);
    check_constant("plain", &constant_scene(&RAMP, [0.0, 1.0], ""), Q_04, want);
}

#[test]
fn constant_density_opacity_correction() {
    // alpha' = 1 - (1 - alpha)^(0.11 / 0.2): a correction below one step.
    let c = RAMP.eval(0.4);
    let want = closed_form([c[0], c[1], c[2]], c[3], STEP / 0.2, centre_samples(STEP));
    let scene = constant_scene(
        &RAMP,
        [0.0, 1.0],
        r#", "opacity_correction": {"reference_step": 0.2}"#,
    );
    check_constant("opacity corrected", &scene, Q_04, want);
}

#[test]
fn constant_density_preintegrated() {
    // The density is constant along the ray, so the emission-absorption integral over the
    // whole chord (t0 = 2.5 to t1 = 4.5: the segments between samples and the exit segment
    // after the last) is one corrected sample of length t1 - t0. The table is read on its
    // diagonal between nodes, where its bilinear weights differ from the integral by O(1/512^2).
    let c = RAMP.eval(0.4);
    let want = closed_form([c[0], c[1], c[2]], c[3], 2.0 / 0.2, 1);
    let scene = constant_scene(
        &RAMP,
        [0.0, 1.0],
        r#", "preintegrated": true, "opacity_correction": {"reference_step": 0.2}"#,
    );
    check_constant_within("pre-integrated", &scene, Q_04, want, PREINT_TOL);
}

#[test]
fn early_termination_stops_when_opacity_reaches_it_exactly() {
    // Alpha 0.5 everywhere: A goes 0.5, 0.75, 0.875, ... exactly in f32 and f64. With
    // early_termination = 0.75, SPEC 4's "stop once A >= early_termination" composites two
    // samples; a strict comparison would composite a third.
    const HALF: Tf = Tf(&[(0.0, [0.6, 0.4, 0.2, 0.5]), (1.0, [0.6, 0.4, 0.2, 0.5])]);
    let want = closed_form([0.6, 0.4, 0.2], 0.5, 1.0, 2);
    let scene = constant_scene(&HALF, [0.0, 1.0], r#", "early_termination": 0.75"#);
    check_constant("early termination", &scene, Q_04, want);
}

/// A volume whose voxel `(x, y, z)` holds `round(65535 (z + 0.5) / n)`: density rises along z.
fn z_ramp(n: u32) -> (vkvol::volume::Volume, Vec<u16>) {
    use vkvol::volume::{SourceInfo, SourceType, Volume, Voxels};
    let column: Vec<u16> = (0..n)
        .map(|z| (65535.0 * (f64::from(z) + 0.5) / f64::from(n)).round() as u16)
        .collect();
    let data = (0..n * n * n)
        .map(|i| column[(i / (n * n)) as usize])
        .collect();
    let info = SourceInfo {
        format: "z ramp (test)".into(),
        source_type: SourceType::U16,
        value_range: (f64::from(column[0]), f64::from(column[n as usize - 1])),
        credits: Vec::new(),
    };
    let volume = Volume::new("z ramp", [n; 3], [1.0; 3], Voxels::U16(data), info).expect("ramp");
    (volume, column)
}

#[test]
fn samples_land_on_spec_3s_lattice_with_and_without_jitter() {
    // The centre ray runs down the z axis of a z ramp, so every sample's density says where it
    // is: t_k = t0 + (k + j) step with SPEC 3's interleaved gradient noise j at (4, 4). The
    // density is SPEC 2's rule along z (texel x = (z + 1) / 2 n - 0.5, clamped to the edge
    // texels, linear between the stored values), the TF one linear piece (so LUT = TF), and
    // the pixel is composited here sample by sample.
    const LINE: Tf = Tf(&[(0.0, [0.2, 0.9, 0.5, 0.02]), (1.0, [0.9, 0.1, 0.3, 0.12])]);
    let n = 64u32;
    let (volume, column) = z_ramp(n);
    let density = |z: f64| {
        let x = ((z + 1.0) / 2.0 * f64::from(n) - 0.5).clamp(0.0, f64::from(n - 1));
        let i = (x.floor() as usize).min(n as usize - 2);
        let w = x - i as f64;
        (f64::from(column[i]) + w * (f64::from(column[i + 1]) - f64::from(column[i]))) / 65535.0
    };
    let fract = |v: f64| v - v.floor();
    let (px, py) = CENTRE;
    let ign = fract(52.9829189 * fract(0.06711056 * f64::from(px) + 0.00583715 * f64::from(py)));
    for (jitter, j) in [(false, 0.0), (true, ign)] {
        let (mut rgb, mut a) = ([0.0; 3], 0.0);
        let mut k = 0;
        loop {
            let t = 2.5 + (f64::from(k) + j) * STEP;
            if t >= 4.5 {
                break;
            }
            assert!(4.5 - t > 1e-3, "a sample within 1e-3 of the exit");
            let c = LINE.eval(density(3.5 - t));
            for i in 0..3 {
                rgb[i] += (1.0 - a) * c[i] * c[3];
            }
            a += (1.0 - a) * c[3];
            k += 1;
        }
        let (intensity, color, background) = (1.5, [0.8, 1.0, 0.6], [0.1, 0.2, 0.3]);
        let ch =
            |i: usize| (rgb[i] * intensity * color[i] + (1.0 - a) * background[i]).clamp(0.0, 1.0);
        let want = [ch(0), ch(1), ch(2), a];
        let scene = constant_scene(&LINE, [0.0, 1.0], &format!(r#", "jitter": {jitter}"#));
        let name = format!("z ramp, jitter {j:.4}");
        let cpu = Reference::new(&scene, &volume).pixel(px, py);
        assert_pixel(&name, "CPU reference", cpu, want, CPU_TOL);
        if let Some(mut r) = renderer() {
            let gpu = gpu_render(&mut r, &scene, &volume).frame.at(px, py);
            assert_pixel(&name, "GPU", gpu.map(f64::from), want, GPU_TOL);
        }
    }
}

#[test]
fn a_lut_texel_centre_reads_its_own_entry() {
    // A peak exactly at texel centre i = 100, zero half a texel either side: entry 100 is the
    // peak and its neighbours (at 99.5 / N and 101.5 / N) are 0. A lookup at the centre must
    // return the peak; entries baked at i / N (0.390625 and 0.39453125, both 0) return nothing.
    const I: f64 = 100.0;
    const CENTRE_D: f64 = (I + 0.5) / N;
    const PEAK: Tf = Tf(&[
        (0.0, [0.0; 4]),
        (I / N, [0.0; 4]),
        (CENTRE_D, [0.2, 0.9, 0.4, 0.06]),
        ((I + 1.0) / N, [0.0; 4]),
        (1.0, [0.0; 4]),
    ]);
    // The window maps the stored 32768 / 65535 onto the texel centre.
    let q = 32768u16;
    let window = [0.0, f64::from(q) / 65535.0 / CENTRE_D];
    let c = PEAK.eval(CENTRE_D);
    assert_eq!(c, [0.2, 0.9, 0.4, 0.06]);
    let want = closed_form([c[0], c[1], c[2]], c[3], 1.0, centre_samples(STEP));
    check_constant("texel centre", &constant_scene(&PEAK, window, ""), q, want);
}

#[test]
fn an_alpha_step_at_d_puts_the_iso_hit_at_radius_one_minus_d() {
    // Alpha jumps to 1 at d = (76 + 0.5) / N, a texel centre: the LUT's alpha reaches 1 (the
    // iso pass's min_alpha) exactly from there on, so on the sphere field 1 - |u| the first
    // accepted point is on the sphere of radius 1 - d. Entries baked at i / N move it in by
    // 1 / N (0.0039), a LUT read at 0.98 d by 0.02 d (0.006).
    const STEP_D: f64 = 76.5 / N;
    const STEP_TF: Tf = Tf(&[
        (0.0, [1.0, 0.0, 0.0, 0.0]),
        (76.0 / N, [1.0, 0.0, 0.0, 0.0]),
        (STEP_D, [1.0, 0.0, 0.0, 1.0]),
        (1.0, [1.0, 0.0, 0.0, 1.0]),
    ]);
    let radius = 1.0 - STEP_D;
    let size = 33u32;
    let eye_z = 2.5;
    let text = format!(
        r#"{{"volume": {{"synthetic": {{"kind": "sphere", "n": 128}}}},
            "camera": {{"eye": [0, 0, {eye_z}], "fov_y_deg": 40, "width": {size}, "height": {size}}},
            "render": {{"mode": "iso", "threshold": 0.05, "step": 0.01}},
            "iso": {{"refine_steps": 20, "min_alpha": 1.0}},
            "transfer_function": {}}}"#,
        STEP_TF.json()
    );
    let scene = Scene::from_json(&text, ".".into()).expect("iso scene parses");
    let volume = vkvol::load_scene_volume(&scene).expect("sphere");
    // SPEC 3's ray for this camera (f = -z, r = +x, u' = +y) met with |e + t dir| = radius.
    let k = (20.0f64).to_radians().tan();
    let exact = |px: u32, py: u32| -> Option<f64> {
        let s = f64::from(size);
        let x = (2.0 * (f64::from(px) + 0.5) / s - 1.0) * k;
        let y = (1.0 - 2.0 * (f64::from(py) + 0.5) / s) * k;
        let len = (x * x + y * y + 1.0).sqrt();
        let dir = [x / len, y / len, -1.0 / len];
        // t^2 + 2 t (e . dir) + |e|^2 - r^2 = 0, e = (0, 0, eye_z).
        let b = eye_z * dir[2];
        let disc = b * b - (eye_z * eye_z - radius * radius);
        let t = -b - disc.max(0.0).sqrt();
        // Away from the silhouette only (incidence cosine above 0.5), where a step decides.
        let p = dir.map(|c| c * t);
        let cos = -((p[0] * dir[0] + p[1] * dir[1] + (p[2] + eye_z) * dir[2]) / radius);
        (disc > 0.0 && cos > 0.5).then_some(t)
    };
    // The trilinear field of a 128^3 sphere sits inside the exact one by ~1.5e-4 (linear
    // interpolation of the concave 1 - |u| across a texel; measured); 20 halvings of 0.01 are 1e-8.
    // 1e-3 is well under both bugs' 3.9e-3 and 6e-3.
    let tol = 1e-3;
    let reference = Reference::new(&scene, &volume);
    let gpu_hits = renderer().map(|mut r| {
        r.upload_volume(&volume).expect("upload");
        let hits = r.render_iso_hits(&scene).expect("iso hits");
        assert_validation_silent(r.device());
        hits
    });
    let (mut count, mut worst_cpu, mut worst_gpu) = (0, 0.0f64, 0.0f64);
    for py in 0..size {
        for px in 0..size {
            let Some(t) = exact(px, py) else { continue };
            count += 1;
            let cpu = reference
                .hit(px, py)
                .unwrap_or_else(|| panic!("CPU: pixel ({px}, {py}) misses the sphere"));
            worst_cpu = worst_cpu.max((cpu.t - t).abs());
            if let Some(hits) = &gpu_hits {
                let h = hits.at(px, py);
                assert_eq!(h[3], 1.0, "GPU: pixel ({px}, {py}) misses the sphere");
                worst_gpu = worst_gpu.max((f64::from(h[0]) - t).abs());
            }
        }
    }
    eprintln!(
        "iso depth at radius {radius}: {count} pixels, worst error CPU {worst_cpu:.2e}, GPU {worst_gpu:.2e}"
    );
    assert!(count > 300, "only {count} pixels measured");
    assert!(
        worst_cpu <= tol,
        "CPU reference: the hit is {worst_cpu:.2e} from the sphere of radius 1 - {STEP_D}"
    );
    assert!(
        worst_gpu <= tol,
        "GPU: the hit is {worst_gpu:.2e} from the sphere of radius 1 - {STEP_D}"
    );
}

/// Constant colour, alpha linear from 0.05 at d = 0.1 to 0.85 at d = 0.9 (constant outside).
const LINEAR_ALPHA: Tf = Tf(&[
    (0.0, [0.3, 0.6, 0.9, 0.05]),
    (0.1, [0.3, 0.6, 0.9, 0.05]),
    (0.9, [0.3, 0.6, 0.9, 0.85]),
    (1.0, [0.3, 0.6, 0.9, 0.85]),
]);

/// The table for LINEAR_ALPHA over steps of 0.02 with opacity meant per 0.01.
fn linear_alpha_table() -> PreintTable {
    PreintTable::build(&LINEAR_ALPHA.to_transfer_function().bake(), 0.02, 0.01)
}

#[test]
fn preintegration_of_a_constant_segment_is_the_corrected_point_sample() {
    // Constant density d over a segment of two reference steps: the emission-absorption
    // integral is alpha = 1 - (1 - alpha(d))^2 and colour rgb alpha. Table nodes j / (size - 1).
    let table = linear_alpha_table();
    let last = (table.size - 1) as f64;
    for fraction in [0.16, 0.4, 0.78] {
        let d = (fraction * last).round() / last;
        assert!(LINEAR_ALPHA.lut_is_exact_at(d));
        let c = LINEAR_ALPHA.eval(d);
        let a = 1.0 - (1.0 - c[3]).powi(2);
        let want = [c[0] * a, c[1] * a, c[2] * a, a];
        let got = table.sample(d, d);
        let err = (0..4).map(|k| (got[k] - want[k]).abs()).fold(0.0, f64::max);
        assert!(
            err < 1e-9,
            "segment at constant d = {d}: table {got:?}, integral {want:?}"
        );
    }
}

#[test]
fn preintegration_of_a_linear_segment_is_the_closed_form_integral() {
    // Density linear from df to db and alpha linear in d, so the transmittance per reference
    // step P = 1 - alpha is linear along the segment: P(w) = Pf + w (Pb - Pf). With E = step /
    // reference_step, opacity = 1 - exp(E * integral_0^1 ln P(w) dw), and the integral is
    // (Pb ln Pb - Pf ln Pf) / (Pb - Pf) - 1. The colour is constant, so C = rgb opacity.
    let table = linear_alpha_table();
    let exponent = 2.0;
    for (i, j) in [(51, 204), (204, 51), (30, 90)] {
        let (df, db) = (f64::from(i) / 255.0, f64::from(j) / 255.0);
        let (pf, pb) = (
            1.0 - LINEAR_ALPHA.eval(df)[3],
            1.0 - LINEAR_ALPHA.eval(db)[3],
        );
        let integral = (pb * pb.ln() - pf * pf.ln()) / (pb - pf) - 1.0;
        let a = 1.0 - (exponent * integral).exp();
        let rgb = [0.3, 0.6, 0.9];
        let want = [rgb[0] * a, rgb[1] * a, rgb[2] * a, a];
        let got = table.sample(df, db);
        let err = (0..4).map(|k| (got[k] - want[k]).abs()).fold(0.0, f64::max);
        // The table's midpoint rule (two sub-segments per LUT texel crossed, over 150 here)
        // on a smooth integrand: error ~1e-6.
        assert!(
            err < 2e-5,
            "segment {df} -> {db}: table {got:?}, closed form {want:?}, error {err:.2e}"
        );
    }
}
