//! Range checks for every scene value. Each failure names the dotted key and the allowed range,
//! and prints the offending number at a readable precision ([`crate::error::readable`]).

use super::{Classification, MAX_IMAGE_SIDE, MAX_SYNTHETIC_SIDE, Mode, Scene};
use crate::error::{Error, Result, readable};

/// The lower bound of the ranges written `(0, x]` and of "must be > 0": the smallest positive
/// normal f64. A subnormal "positive" value (`1e-320`) is no step, scale or spacing anyone
/// means, and its reciprocal overflows to infinity.
const SMALLEST: f64 = f64::MIN_POSITIVE;

fn finite(key: &str, v: f64) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(Error::scene(key, format!("{v} is not a finite number")))
    }
}

/// `v` in `[lo, hi]`; `what` is the range as the message shows it.
fn in_range(key: &str, v: f64, lo: f64, hi: f64, what: &str) -> Result<()> {
    finite(key, v)?;
    if v < lo || v > hi {
        let why = if lo == SMALLEST && v > 0.0 && v < lo {
            format!(": below {}, the smallest normal number", readable(SMALLEST))
        } else {
            String::new()
        };
        return Err(Error::scene(
            key,
            format!("{} is outside {what}{why}", readable(v)),
        ));
    }
    Ok(())
}

fn positive(key: &str, v: f64) -> Result<()> {
    finite(key, v)?;
    if v <= 0.0 {
        return Err(Error::scene(key, format!("{} must be > 0", readable(v))));
    }
    if v < SMALLEST {
        return Err(Error::scene(
            key,
            format!(
                "{} must be > 0 and at least {}, the smallest normal number",
                readable(v),
                readable(SMALLEST)
            ),
        ));
    }
    Ok(())
}

fn finite_all(key: &str, v: &[f64]) -> Result<()> {
    for (i, x) in v.iter().enumerate() {
        finite(&format!("{key}[{i}]"), *x)?;
    }
    Ok(())
}

fn unit_all(key: &str, v: &[f64]) -> Result<()> {
    for (i, x) in v.iter().enumerate() {
        in_range(&format!("{key}[{i}]"), *x, 0.0, 1.0, "[0, 1]")?;
    }
    Ok(())
}

fn nonnegative_all(key: &str, v: &[f64]) -> Result<()> {
    for (i, x) in v.iter().enumerate() {
        in_range(&format!("{key}[{i}]"), *x, 0.0, f64::MAX, "[0, inf)")?;
    }
    Ok(())
}

fn length(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

pub(super) fn scene(s: &Scene) -> Result<()> {
    volume(s)?;
    finite_all("model.translation", &s.model.translation)?;
    finite_all("model.rotation_deg", &s.model.rotation_deg)?;
    positive("model.scale", s.model.scale)?;
    camera(s)?;
    unit_all("background", &s.background)?;
    render(s)?;
    s.transfer_function.validate()?;
    finite_all("clip.plane", &s.clip.plane)?;
    if s.clip.enabled && length([s.clip.plane[0], s.clip.plane[1], s.clip.plane[2]]) == 0.0 {
        return Err(Error::scene(
            "clip.plane",
            "the normal (a, b, c) must not be zero when the clip plane is enabled",
        ));
    }
    iso(s)?;
    finite_all("light.position", &s.light.position)?;
    nonnegative_all("light.ambient", &s.light.ambient)?;
    nonnegative_all("light.diffuse", &s.light.diffuse)?;
    nonnegative_all("light.specular", &s.light.specular)?;
    Ok(())
}

fn volume(s: &Scene) -> Result<()> {
    let v = &s.volume;
    match (&v.path, &v.synthetic) {
        (Some(_), Some(_)) => {
            return Err(Error::scene(
                "volume",
                "give either `path` or `synthetic`, not both",
            ));
        }
        (None, None) => {
            return Err(Error::scene(
                "volume",
                "give `path` (a volume file) or `synthetic` (an analytic field)",
            ));
        }
        _ => {}
    }
    if let Some(syn) = &v.synthetic {
        for (i, n) in syn.n.get().iter().enumerate() {
            if *n == 0 || *n > MAX_SYNTHETIC_SIDE {
                return Err(Error::scene(
                    format!("volume.synthetic.n[{i}]"),
                    format!("{n} is outside [1, {MAX_SYNTHETIC_SIDE}]"),
                ));
            }
        }
        for (i, sp) in syn.spacing.get().iter().enumerate() {
            positive(&format!("volume.synthetic.spacing[{i}]"), *sp)?;
        }
    }
    if let Some(load) = &v.load {
        if v.synthetic.is_some() {
            return Err(Error::scene(
                "volume.load",
                "load options apply to `path` volumes, not `synthetic` ones",
            ));
        }
        load.check()?;
    }
    finite_all("volume.window", &v.window)?;
    if v.window[0] >= v.window[1] {
        return Err(Error::scene(
            "volume.window",
            format!(
                "lo {} must be below hi {}",
                readable(v.window[0]),
                readable(v.window[1])
            ),
        ));
    }
    Ok(())
}

fn camera(s: &Scene) -> Result<()> {
    let c = &s.camera;
    finite_all("camera.eye", &c.eye)?;
    finite_all("camera.target", &c.target)?;
    finite_all("camera.up", &c.up)?;
    let forward = [0, 1, 2].map(|i| c.target[i] - c.eye[i]);
    if length(forward) == 0.0 {
        return Err(Error::scene("camera.target", "must differ from camera.eye"));
    }
    let cross = [
        forward[1] * c.up[2] - forward[2] * c.up[1],
        forward[2] * c.up[0] - forward[0] * c.up[2],
        forward[0] * c.up[1] - forward[1] * c.up[0],
    ];
    if length(cross) <= 1e-9 * length(forward) * length(c.up) {
        return Err(Error::scene(
            "camera.up",
            "must not be zero or parallel to the view direction",
        ));
    }
    finite("camera.fov_y_deg", c.fov_y_deg)?;
    if !(c.fov_y_deg > 0.0 && c.fov_y_deg < 180.0) {
        return Err(Error::scene(
            "camera.fov_y_deg",
            format!("{} is outside (0, 180)", readable(c.fov_y_deg)),
        ));
    }
    for (key, v) in [("camera.width", c.width), ("camera.height", c.height)] {
        if v == 0 || v > MAX_IMAGE_SIDE {
            return Err(Error::scene(
                key,
                format!("{v} is outside [1, {MAX_IMAGE_SIDE}]"),
            ));
        }
    }
    Ok(())
}

fn render(s: &Scene) -> Result<()> {
    let r = &s.render;
    in_range("render.step", r.step, SMALLEST, 10.0, "(0, 10]")?;
    if r.max_steps == 0 {
        return Err(Error::scene(
            "render.max_steps",
            "0 is outside [1, 4294967295]",
        ));
    }
    in_range(
        "render.early_termination",
        r.early_termination,
        SMALLEST,
        1.0,
        "(0, 1]",
    )?;
    in_range("render.threshold", r.threshold, 0.0, 1.0, "[0, 1)")?;
    if r.threshold >= 1.0 {
        return Err(Error::scene(
            "render.threshold",
            "1 is outside [0, 1): no density is above it",
        ));
    }
    in_range("render.intensity", r.intensity, 0.0, 1e6, "[0, 1e6]")?;
    unit_all("render.color", &r.color)?;
    if let Some(oc) = &r.opacity_correction {
        in_range(
            "render.opacity_correction.reference_step",
            oc.reference_step,
            SMALLEST,
            10.0,
            "(0, 10]",
        )?;
    }
    in_range(
        "render.adaptive_error",
        r.adaptive_error,
        0.0,
        1.0,
        "[0, 1] (output units: 1/255 is one PNG level)",
    )?;
    if let Some(sh) = &r.shading {
        for (key, v) in [
            ("render.shading.ambient", sh.ambient),
            ("render.shading.diffuse", sh.diffuse),
            ("render.shading.specular", sh.specular),
        ] {
            in_range(key, v, 0.0, 1e3, "[0, 1000]")?;
        }
        in_range(
            "render.shading.shininess",
            sh.shininess,
            0.0,
            1e4,
            "[0, 10000]",
        )?;
        if let Some(h) = sh.gradient_h {
            in_range(
                "render.shading.gradient_h",
                h,
                f64::MIN_POSITIVE,
                1.0,
                "(0, 1]",
            )?;
        }
        if let Some([lo, hi]) = sh.gradient_opacity {
            in_range(
                "render.shading.gradient_opacity[0]",
                lo,
                0.0,
                1e6,
                "[0, 1e6]",
            )?;
            in_range(
                "render.shading.gradient_opacity[1]",
                hi,
                0.0,
                1e6,
                "[0, 1e6]",
            )?;
            if lo >= hi {
                return Err(Error::scene(
                    "render.shading.gradient_opacity",
                    format!("lo {lo} must be below hi {hi}"),
                ));
            }
        }
        if r.preintegrated {
            return Err(Error::scene(
                "render.shading",
                "lighting cannot be pre-integrated (it depends on each sample's normal): turn \
                 off `render.preintegrated` or `render.shading`",
            ));
        }
    }
    in_range(
        "render.integral_error",
        r.integral_error,
        0.0,
        1.0,
        "[0, 1] (output units: 1/255 is one PNG level)",
    )?;
    if r.integral_error > 0.0 && r.adaptive_error > 0.0 {
        return Err(Error::scene(
            "render.integral_error",
            "`render.adaptive_error` and `render.integral_error` are not both set (SPEC 3c): \
             set one of them to 0",
        ));
    }
    if r.integral_error > 0.0 {
        let why = match r.mode {
            Mode::Iso => Some("applies to `dvr` and `mip` scenes, not `iso`"),
            Mode::Dvr if r.opacity_correction.is_none() => Some(
                "needs `render.opacity_correction` on DVR (SPEC 3c: the integral's extinction \
                 is the corrected opacity's)",
            ),
            Mode::Dvr if r.preintegrated => {
                Some("chooses Riemann-sum steps: turn off `render.preintegrated`")
            }
            _ => None,
        };
        if let Some(why) = why {
            return Err(Error::scene("render.integral_error", why));
        }
    }
    if let super::LodSetting::Level(l) = r.lod
        && l > 64
    {
        return Err(Error::scene(
            "render.lod",
            format!("{l} is outside [0, 64] (or \"auto\")"),
        ));
    }
    if !(-64..=64).contains(&r.lod_bias) {
        return Err(Error::scene(
            "render.lod_bias",
            format!("{} is outside [-64, 64]", r.lod_bias),
        ));
    }
    if r.adaptive_error > 0.0 && r.preintegrated {
        return Err(Error::scene(
            "render.adaptive_error",
            "adaptive steps need per-step tables that pre-integration does not build: set it \
             to 0 or turn off `render.preintegrated`",
        ));
    }
    if r.preintegrated && (r.mode != Mode::Dvr || r.classification != Classification::Tf) {
        return Err(Error::scene(
            "render.preintegrated",
            "pre-integration integrates the transfer function: it needs `render.mode` \"dvr\" \
             and `render.classification` \"tf\"",
        ));
    }
    Ok(())
}

fn iso(s: &Scene) -> Result<()> {
    let i = &s.iso;
    in_range("iso.gradient_h", i.gradient_h, SMALLEST, 1.0, "(0, 1]")?;
    if i.refine_steps > 32 {
        return Err(Error::scene(
            "iso.refine_steps",
            format!(
                "{} is outside [0, 32] (32 halvings reach f32 precision)",
                i.refine_steps
            ),
        ));
    }
    in_range("iso.min_alpha", i.min_alpha, 0.0, 1.0, "[0, 1]")?;
    nonnegative_all("iso.material.ambient", &i.material.ambient)?;
    nonnegative_all("iso.material.diffuse", &i.material.diffuse)?;
    nonnegative_all("iso.material.specular", &i.material.specular)?;
    in_range(
        "iso.material.shininess",
        i.material.shininess,
        0.0,
        1e4,
        "[0, 10000]",
    )?;
    Ok(())
}
