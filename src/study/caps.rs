//! What caps each method's fitted convergence order, for the study's summary.
//!
//! A fitted order is the leading error term that survives on the scene, not the method's
//! order in the abstract. Four things decide it on vkvol's scenes:
//!
//! - **Boundary segments.** Where the transfer function is visible at the ends of a ray's
//!   visible interval (the box faces, the clip plane), a method that does not integrate the
//!   partial segments there keeps a first-order term. The Riemann sum (one sample per step,
//!   from the entry on) is such a method: its end terms are `h/2` times the integrand at the
//!   two ends. Where the integrand vanishes at both ends, those terms are 0 and the left
//!   Riemann sum *is* the trapezoid rule, which is second order: the Riemann sum then shows 2,
//!   which is the trapezoid rule's order, not a bug. Pre-integration integrates its partial
//!   segments over their own length (SPEC §4), so boundaries do not cap it.
//! - **The field's trilinear kinks.** Trilinear data is only continuous across voxel-centre
//!   planes: a density model that ignores the grid (linear or quadratic over a segment) has a
//!   second-order error on every segment that straddles one, which holds second-order
//!   pre-integration at 2 on voxel data (3 on an analytic field).
//! - **The table.** Table pre-integration reads a bilinear interpolation of the segment
//!   integral: its error does not fall with the step, a floor of its own.
//! - **The floor.** No order is fitted below [`super::report::FIT_FLOOR_FACTOR`] times the
//!   truth's error, the device floor and the table floor: the steps under it are dropped.

use glam::DVec3;

use super::method::Method;
use super::report::OrderFit;
use crate::reference::Field;
use crate::scene::{Classification, Scene};
use crate::volume::Volume;

/// Whether the integrand is nonzero at the ends of some rays' visible intervals.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Boundaries {
    /// Visible density where the field meets the box faces (outside the clipped part).
    pub faces: bool,
    /// Visible density on the clip plane inside the box (the plane is on).
    pub clip: bool,
}

impl Boundaries {
    /// Either of the two.
    pub fn any(self) -> bool {
        self.faces || self.clip
    }
}

/// Points per side of the grid each face (and the clip plane's square) is probed on.
const PROBES: usize = 48;

/// Probes the box faces and the clip plane for density the scene's classification makes
/// visible (`d > threshold` with a nonzero opacity).
pub fn boundaries(scene: &Scene, volume: &Volume) -> Boundaries {
    let field = Field::new(volume, scene.volume.window);
    let lut = scene.transfer_function.bake();
    let r = &scene.render;
    let visible = |u: DVec3| {
        let d = field.density(u);
        d > r.threshold
            && match r.classification {
                Classification::Gray => d > 0.0,
                Classification::Tf => lut.sample(d)[3] > 0.0,
            }
    };
    let plane = scene
        .clip
        .enabled
        .then(|| {
            let [a, b, c, d] = scene.clip.plane;
            (DVec3::new(a, b, c), d)
        })
        .filter(|(n, _)| n.length() > 0.0);
    let hidden = |u: DVec3| plane.is_some_and(|(n, d)| n.dot(u) + d > 0.0);
    let grid = |i: usize| -1.0 + 2.0 * (i as f64 + 0.5) / PROBES as f64;
    let mut faces = false;
    'faces: for axis in 0..3 {
        for side in [-1.0, 1.0] {
            for i in 0..PROBES {
                for j in 0..PROBES {
                    let mut p = [0.0; 3];
                    p[axis] = side;
                    p[(axis + 1) % 3] = grid(i);
                    p[(axis + 2) % 3] = grid(j);
                    let u = DVec3::from(p);
                    if !hidden(u) && visible(u) {
                        faces = true;
                        break 'faces;
                    }
                }
            }
        }
    }
    let clip = plane.is_some_and(|(n, d)| {
        // The plane's points inside the box: a grid over the two axes it leans on least,
        // solved for the third.
        let k = (0..3)
            .max_by(|&a, &b| n[a].abs().total_cmp(&n[b].abs()))
            .unwrap_or(2);
        (0..PROBES).any(|i| {
            (0..PROBES).any(|j| {
                let mut p = [0.0; 3];
                p[(k + 1) % 3] = grid(i);
                p[(k + 2) % 3] = grid(j);
                p[k] =
                    -(d + n[(k + 1) % 3] * p[(k + 1) % 3] + n[(k + 2) % 3] * p[(k + 2) % 3]) / n[k];
                p[k].abs() <= 1.0 && visible(DVec3::from(p))
            })
        })
    });
    Boundaries { faces, clip }
}

/// The summary's sentence on `b`, before the orders table.
pub fn note(b: Boundaries) -> String {
    format!(
        "The transfer function is {} at the box faces and {} at the clip plane; `what caps \
         it` names the error term each fitted order is (`src/study/caps.rs` explains them).",
        if b.faces { "visible" } else { "transparent" },
        if b.clip {
            "visible"
        } else {
            "not visible (or there is no plane)"
        },
    )
}

/// What caps the fitted order of `o` on a scene with `boundaries` over trilinear data, one
/// sentence, with how many of its steps the floor removed from the fit.
pub fn order_cap(o: &OrderFit, boundaries: Boundaries) -> String {
    let dropped = o.below_floor;
    let ends = match (boundaries.faces, boundaries.clip) {
        (true, true) => "the box faces and the clip plane",
        (true, false) => "the box faces",
        (false, true) => "the clip plane",
        (false, false) => "",
    };
    let mut why = match o.method {
        Method::Plain | Method::PlainJitter => {
            "none: it converges to another image (no opacity correction)".to_string()
        }
        Method::Corrected | Method::CorrectedJitter if boundaries.any() => format!(
            "boundary segments: the TF is visible at {ends}, where the Riemann sum's end \
             terms (h/2 times the integrand there) are first order: 1"
        ),
        Method::Corrected | Method::CorrectedJitter => "the integrand vanishes at both ends \
             of every visible interval, so the Riemann sum equals the trapezoid rule (their \
             difference is h/2 times the end values): 2, the trapezoid rule's order, not a bug"
            .to_string(),
        Method::Preintegrated | Method::PreintegratedJitter => {
            let table = o.floors.and_then(|f| f.table).unwrap_or(0.0);
            let mut s = "the linear density model (the field's curvature over a segment): 2; \
                 partial segments are integrated over their own length, so boundaries do not \
                 cap it"
                .to_string();
            if table > 0.0 {
                s.push_str(&format!("; the table's floor {table:.1e} below"));
            }
            s
        }
        Method::Preintegrated2 => "the field's trilinear kinks (C0 across voxel-centre \
             planes): 2 on voxel data, 3 on a smooth field"
            .to_string(),
        Method::Integral1 | Method::Integral4 => {
            "none: it chooses its own step (the study's step is where its search starts)"
                .to_string()
        }
        Method::Accumulate(_) => "the Riemann sum's, as `corrected-jitter`; its frames \
             average the jitter's noise away, not the step's bias"
            .to_string(),
        Method::IsoR0 | Method::IsoR4 | Method::IsoExact => "-".to_string(),
    };
    if o.fit.is_none() {
        why = format!("no fit (fewer than 3 steps between the floor and saturation); else {why}");
    }
    if dropped > 0 {
        why.push_str(&format!(
            "; the floor {:.1e} dropped its {dropped} smallest step{}",
            o.floor,
            if dropped == 1 { "" } else { "s" }
        ));
    }
    why
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::report::Fit;

    fn fit(method: Method) -> OrderFit {
        OrderFit {
            method,
            expected: method.expected_order(),
            floor: 1e-6,
            floors: None,
            below_floor: 0,
            fit: Some(Fit {
                order: 2.0,
                steps: (0.01, 0.04),
                points: 3,
            }),
        }
    }

    #[test]
    fn the_riemann_sum_is_explained_both_ways() {
        let open = Boundaries {
            faces: true,
            clip: false,
        };
        let closed = Boundaries {
            faces: false,
            clip: false,
        };
        let o = fit(Method::Corrected);
        assert!(order_cap(&o, open).contains("box faces"));
        assert!(order_cap(&o, closed).contains("trapezoid"));
        let floored = OrderFit {
            below_floor: 2,
            ..o
        };
        assert!(order_cap(&floored, closed).contains("dropped its 2 smallest steps"));
        assert!(order_cap(&fit(Method::Preintegrated2), open).contains("trilinear"));
    }

    fn scene(kind: &str, clip: &str) -> Scene {
        let text = format!(
            r#"{{"volume": {{"synthetic": {{"kind": "{kind}", "n": 24}}}},
                "camera": {{"eye": [2.4, 1.8, 2.8], "width": 8, "height": 8}} {clip},
                "transfer_function": {{"points": [
                    {{"d": 0.0, "rgba": [0, 0, 0, 0]}}, {{"d": 0.05, "rgba": [0, 0, 0, 0]}},
                    {{"d": 1.0, "rgba": [1, 1, 1, 0.3]}}]}}}}"#
        );
        Scene::from_json(&text, ".".into()).expect("test scene parses")
    }

    #[test]
    fn boundaries_are_found_on_the_faces_and_the_plane() {
        let probe = |kind: &str, clip: &str| {
            let s = scene(kind, clip);
            let volume = crate::load_scene_volume(&s).expect("synthetic volume");
            boundaries(&s, &volume)
        };
        // The sphere field is 0 at the faces, Marschner-Lobb is not.
        assert!(!probe("sphere", "").any());
        assert!(probe("marschner_lobb", "").faces);
        // A plane through the sphere's centre cuts visible density; one outside it does not.
        let cut = r#", "clip": {"enabled": true, "plane": [0.2, 0.1, 1.0, 0.0]}"#;
        assert_eq!(
            probe("sphere", cut),
            Boundaries {
                faces: false,
                clip: true
            }
        );
        let miss = r#", "clip": {"enabled": true, "plane": [0.0, 0.0, 1.0, 0.99]}"#;
        assert!(!probe("sphere", miss).clip);
    }
}
