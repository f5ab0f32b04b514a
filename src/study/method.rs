//! Rendering methods a study compares: named sets of scene settings.
//!
//! A method is not new code in the renderer: it is a scene with some settings changed
//! (opacity correction, pre-integration, jitter; for isosurfaces the refinement and the gradient
//! filter), so every method can also be written as a scene file.

use std::borrow::Cow;
use std::fmt;
use std::str::FromStr;

use crate::error::{Error, Result};
use crate::scene::{GradientFilter, Mode, OpacityCorrection, Scene};

/// The reference step a method uses when the scene has no opacity correction of its own.
pub const DEFAULT_REFERENCE_STEP: f64 = 0.01;

/// The most frames an `accumulate-N` method averages.
pub const MAX_ACCUMULATE: u32 = 1024;

/// One method of a study.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Method {
    /// Post-classification, TF opacity per sample (the lab's method).
    Plain,
    /// Post-classification with opacity correction.
    Corrected,
    /// Pre-integrated classification (opacity meant per reference step).
    Preintegrated,
    /// Second-order pre-integration: a quadratic density model over each segment, integrated
    /// by quadrature (CPU reference only, see `reference::SegmentModel::Quadratic`).
    Preintegrated2,
    /// `Plain` with jittered ray starts.
    PlainJitter,
    /// `Corrected` with jittered ray starts.
    CorrectedJitter,
    /// `Preintegrated` with jittered ray starts.
    PreintegratedJitter,
    /// `Corrected` with `render.integral_error` 1/255 (SPEC 3c): the renderer chooses the
    /// step; the study's step is where its search starts.
    Integral1,
    /// The same at 4/255.
    Integral4,
    /// The mean of N frames of `CorrectedJitter` with blue noise, frame `i` reading its noise
    /// at [`FrameOffset::frame`](crate::scene::jitter::FrameOffset::frame)`(i)` (progressive
    /// refinement, `vkvol render --accumulate N`); its time is N frames'.
    Accumulate(u32),
    /// Isosurface, no refinement, the sampler's gradient.
    IsoR0,
    /// Isosurface, 4 bisection halvings, the sampler's gradient.
    IsoR4,
    /// Isosurface, 4 halvings, the exact (f32-weight) gradient.
    IsoExact,
}

impl Method {
    /// Every method with a fixed name, in chart order (`accumulate-N` takes any N in
    /// `1..=`[`MAX_ACCUMULATE`]).
    pub const ALL: [Method; 12] = [
        Method::Plain,
        Method::Corrected,
        Method::Preintegrated,
        Method::Preintegrated2,
        Method::PlainJitter,
        Method::CorrectedJitter,
        Method::PreintegratedJitter,
        Method::Integral1,
        Method::Integral4,
        Method::IsoR0,
        Method::IsoR4,
        Method::IsoExact,
    ];

    /// The method's name on the command line and in files.
    pub fn name(self) -> Cow<'static, str> {
        Cow::Borrowed(match self {
            Method::Plain => "plain",
            Method::Corrected => "corrected",
            Method::Preintegrated => "preintegrated",
            Method::Preintegrated2 => "preintegrated2",
            Method::PlainJitter => "plain-jitter",
            Method::CorrectedJitter => "corrected-jitter",
            Method::PreintegratedJitter => "preintegrated-jitter",
            Method::Integral1 => "integral-1",
            Method::Integral4 => "integral-4",
            Method::IsoR0 => "iso-r0",
            Method::IsoR4 => "iso-r4",
            Method::IsoExact => "iso-exact",
            Method::Accumulate(n) => return Cow::Owned(format!("accumulate-{n}")),
        })
    }

    /// The frames the method averages (1 for every method but `accumulate-N`).
    pub fn frames(self) -> u32 {
        match self {
            Method::Accumulate(n) => n,
            _ => 1,
        }
    }

    /// The render mode the method belongs to.
    pub fn mode(self) -> Mode {
        match self {
            Method::IsoR0 | Method::IsoR4 | Method::IsoExact => Mode::Iso,
            _ => Mode::Dvr,
        }
    }

    /// Whether only the CPU reference renders this method (no GPU pass, no GPU time).
    pub fn cpu_only(self) -> bool {
        self == Method::Preintegrated2
    }

    /// The convergence order the literature predicts against the step (Etiene et al. 2014:
    /// Riemann sums first order, pre-integration with a linear density model second, with a
    /// quadratic one third, on a density smooth along the ray); `None` where no order applies
    /// (plain converges to another image; isosurfaces are measured otherwise).
    pub fn expected_order(self) -> Option<f64> {
        match self {
            Method::Corrected | Method::CorrectedJitter => Some(1.0),
            Method::Preintegrated | Method::PreintegratedJitter => Some(2.0),
            Method::Preintegrated2 => Some(3.0),
            _ => None,
        }
    }

    /// The `render.integral_error` the method sets, for the methods that set one.
    pub fn integral_error(self) -> Option<f64> {
        match self {
            Method::Integral1 => Some(1.0 / 255.0),
            Method::Integral4 => Some(4.0 / 255.0),
            _ => None,
        }
    }

    /// Parses a comma-separated list such as `plain,corrected,preintegrated`.
    ///
    /// # Errors
    /// [`Error::Scene`] (key `methods`) for an unknown name or an empty list.
    pub fn parse_list(text: &str) -> Result<Vec<Method>> {
        let methods = text
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(str::parse)
            .collect::<Result<Vec<Method>>>()?;
        if methods.is_empty() {
            return Err(Error::scene("methods", "the list of methods is empty"));
        }
        Ok(methods)
    }

    /// `scene` with this method's settings and `step` applied.
    ///
    /// The opacity-corrected and pre-integrated methods keep the scene's reference step, or
    /// use [`DEFAULT_REFERENCE_STEP`] when it has none.
    ///
    /// # Errors
    /// [`Error::Scene`] when the method's mode is not the scene's (a DVR method on an iso
    /// scene or the other way round), or when the result fails validation.
    pub fn apply(self, scene: &Scene, step: f64) -> Result<Scene> {
        if self.mode() != scene.render.mode {
            return Err(Error::scene(
                "render.mode",
                format!(
                    "method `{}` is for `{}` scenes, this scene is `{}`",
                    self.name(),
                    self.mode().name(),
                    scene.render.mode.name()
                ),
            ));
        }
        let mut s = scene.clone();
        s.render.step = step;
        // A study measures each method at the step it names: no adaptive steps (SPEC 3b), which
        // would take longer ones (the presets turn them on).
        s.render.adaptive_error = 0.0;
        s.render.integral_error = 0.0;
        let reference_step = scene
            .render
            .opacity_correction
            .as_ref()
            .map_or(DEFAULT_REFERENCE_STEP, |oc| oc.reference_step);
        let corrected = Some(OpacityCorrection { reference_step });
        let (correction, preint, jitter) = match self {
            Method::Plain => (None, false, false),
            Method::Corrected => (corrected, false, false),
            Method::Preintegrated | Method::Preintegrated2 => (corrected, true, false),
            Method::PlainJitter => (None, false, true),
            Method::CorrectedJitter => (corrected, false, true),
            Method::PreintegratedJitter => (corrected, true, true),
            Method::Accumulate(_) => {
                s.render.opacity_correction = corrected;
                s.render.preintegrated = false;
                s.render.jitter = crate::scene::Jitter::BlueNoise;
                s.validate()?;
                return Ok(s);
            }
            Method::Integral1 | Method::Integral4 => {
                s.render.integral_error = self.integral_error().unwrap_or(0.0);
                (corrected, false, false)
            }
            Method::IsoR0 | Method::IsoR4 | Method::IsoExact => {
                s.iso.refine_steps = if self == Method::IsoR0 { 0 } else { 4 };
                s.iso.gradient_filter = if self == Method::IsoExact {
                    GradientFilter::Exact
                } else {
                    GradientFilter::Hardware
                };
                s.validate()?;
                return Ok(s);
            }
        };
        s.render.opacity_correction = correction;
        s.render.preintegrated = preint;
        s.render.jitter = jitter.into();
        s.validate()?;
        Ok(s)
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name())
    }
}

impl FromStr for Method {
    type Err = Error;

    fn from_str(s: &str) -> Result<Method> {
        if let Some(n) = s.strip_prefix("accumulate-") {
            return match n.parse::<u32>() {
                Ok(n) if (1..=MAX_ACCUMULATE).contains(&n) => Ok(Method::Accumulate(n)),
                _ => Err(Error::scene(
                    "methods",
                    format!("`{s}`: accumulate-N takes N in [1, {MAX_ACCUMULATE}]"),
                )),
            };
        }
        Method::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                let names: Vec<_> = Method::ALL.iter().map(|m| m.name()).collect();
                Error::scene(
                    "methods",
                    format!(
                        "unknown method `{s}`; known: {}, accumulate-N",
                        names.join(", ")
                    ),
                )
            })
    }
}

/// The ground-truth scene for a study whose smallest step is `min_step`: the scene at
/// `min_step / divisor`, no jitter, for DVR opacity-corrected post-classification (the limit
/// the physically meaningful methods converge to), for isosurfaces 8 halvings.
///
/// # Errors
/// [`Error::Scene`] when the result fails validation.
pub fn ground_truth_scene(scene: &Scene, min_step: f64, divisor: f64) -> Result<Scene> {
    let mut s = scene.clone();
    s.render.step = min_step / divisor;
    s.render.jitter = crate::scene::Jitter::Off;
    s.render.preintegrated = false;
    s.render.adaptive_error = 0.0;
    s.render.integral_error = 0.0;
    // The fine step must not run out of samples on the longest ray (a diagonal of the box).
    s.render.max_steps = s.render.max_steps.max((4.0 / s.render.step).ceil() as u32);
    match s.render.mode {
        Mode::Iso => s.iso.refine_steps = 8,
        _ => {
            let reference_step = scene
                .render
                .opacity_correction
                .as_ref()
                .map_or(DEFAULT_REFERENCE_STEP, |oc| oc.reference_step);
            s.render.opacity_correction = Some(OpacityCorrection { reference_step });
        }
    }
    s.validate()?;
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for m in Method::ALL {
            assert_eq!(m.name().parse::<Method>().unwrap(), m);
        }
        let list = Method::parse_list("plain, corrected,preintegrated-jitter").unwrap();
        assert_eq!(
            list,
            [
                Method::Plain,
                Method::Corrected,
                Method::PreintegratedJitter
            ]
        );
        let e = Method::parse_list("plain,bogus").unwrap_err().to_string();
        assert!(e.contains("bogus") && e.contains("corrected"), "{e}");
        assert!(Method::parse_list(" , ").is_err());
    }

    #[test]
    fn methods_set_what_they_say() {
        let scene = Scene::builtin_default();
        let s = Method::PreintegratedJitter.apply(&scene, 0.02).unwrap();
        assert!(s.render.preintegrated && s.render.jitter.is_on());
        assert_eq!(s.render.step, 0.02);
        assert!(s.render.opacity_correction.is_some());
        let s = Method::Plain.apply(&scene, 0.02).unwrap();
        assert!(!s.render.preintegrated && !s.render.jitter.is_on());
        assert!(s.render.opacity_correction.is_none());
        let e = Method::IsoR4.apply(&scene, 0.02).unwrap_err().to_string();
        assert!(e.contains("iso-r4"), "{e}");
    }

    /// A preset with adaptive steps on is studied at the steps the study names: every method
    /// and the ground truth leave adaptive steps off (and pre-integration, which cannot take
    /// them, validates).
    #[test]
    fn a_study_measures_the_lattice_even_where_the_scene_asks_for_adaptive_steps() {
        let mut scene = Scene::builtin_default();
        scene.render.adaptive_error = 0.004;
        for m in Method::ALL.into_iter().filter(|m| m.mode() == Mode::Dvr) {
            let s = m.apply(&scene, 0.02).unwrap();
            assert_eq!(s.render.adaptive_error, 0.0, "{}", m.name());
        }
        let truth = ground_truth_scene(&scene, 0.01, 4.0).unwrap();
        assert_eq!(truth.render.adaptive_error, 0.0);
    }
}
