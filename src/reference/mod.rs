//! The CPU reference renderer: SPEC §3–6 in f64, one pixel at a time, rows in parallel.
//!
//! It is the oracle for every GPU pass and the ground truth for studies, so it favours clarity
//! over speed: exact trilinear weights, and empty-space skipping only where a method under test
//! (adaptive DVR, [`adaptive`]) itself skips. Pre-integrated rendering reads the same
//! [`PreintTable`] the GPU uploads (in f64, with exact bilinear weights): the table is part of
//! the method under test, the fine-step opacity-corrected reference is the ground truth.
//!
//! Every pass takes its sample positions from one lattice rule (`Reference::lattice_t`, SPEC §3,
//! with its inverse `lattice_k_at_or_after`) and hides samples by one clip rule
//! (`Reference::clipped`, over `clip_plane`, which the exact integral also uses to cut its
//! pieces at the plane). No Vulkan.

mod adaptive;
mod exact;
mod iso;
mod levels;
mod preint;
mod sampling;
mod shade;

pub use exact::{Exact, ExactDesc, render_exact, render_exact_with};
pub use iso::Hit;
pub use levels::render_levels;
pub use preint::{SegmentModel, render_preintegrated};
pub use sampling::Field;

use glam::DVec3;
use rayon::prelude::*;

use crate::frame::Frame;
use crate::policy::integral;
use crate::policy::pass::Pass;
use crate::policy::skipping::{
    AdaptivePolicy, BUDGET_PER_ERROR, BrickGrid, MaskKey, adaptive_pays,
};
use crate::policy::stride;
use crate::scene::camera::{View, intersect_unit_box};
use crate::scene::jitter::FrameOffset;
use crate::scene::{Classification, Mode, Scene, steps};
use crate::transfer::Lut;
use crate::transfer::preint::PreintTable;
use crate::volume::Volume;
use std::sync::atomic::{AtomicU64, Ordering};

/// Everything a reference render reads.
pub struct Reference<'a> {
    scene: &'a Scene,
    field: Field<'a>,
    lut: Lut,
    /// The segment table, when the scene asks for pre-integration.
    preint: Option<PreintTable>,
    /// The occupancy grid and brick info, when the scene asks for adaptive steps.
    bricks: Option<adaptive::Bricks>,
    /// Per voxel, the central-difference gradient of the values, when shading asks for
    /// precomputed gradients.
    voxel_gradients: Option<Vec<DVec3>>,
    dims: [u32; 3],
    view: View,
    /// The levels and the level choice, when the scene samples levels other than level 0
    /// everywhere (SPEC §8; [`levels`]).
    lod: Option<levels::LevelChoice<'a>>,
    /// Where this frame reads its jitter noise ([`FrameOffset::NONE`]: the scene's image).
    frame_offset: FrameOffset,
    /// Samples the DVR rays rendered so far took ([`Reference::samples`]).
    samples: AtomicU64,
}

/// One ray through the unit cube: `u(t) = eye_unit + t dir_unit`, `t` in world units.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    /// Camera position in U.
    pub eye_unit: DVec3,
    /// The world unit direction carried into U (not unit length in U).
    pub dir_unit: DVec3,
    /// The world unit direction.
    pub dir_world: DVec3,
    /// Box entry.
    pub t_enter: f64,
    /// Box exit.
    pub t_exit: f64,
    /// Sample offset `j` in [0, 1).
    pub jitter: f64,
}

impl<'a> Reference<'a> {
    /// Prepares a reference render of `scene` over `volume`.
    pub fn new(scene: &'a Scene, volume: &'a Volume) -> Self {
        Reference::with_adaptive_policy(scene, volume, AdaptivePolicy::WherePays)
    }

    /// Prepares a reference render of `scene` over `volume` whose adaptive steps follow
    /// `policy`, as the renderer's (`Renderer::set_adaptive_policy`).
    pub fn with_adaptive_policy(
        scene: &'a Scene,
        volume: &'a Volume,
        policy: AdaptivePolicy,
    ) -> Self {
        let lut = scene.transfer_function.bake();
        let r = &scene.render;
        let preint = r
            .preintegrated
            .then(|| PreintTable::build(&lut, r.step, r.absorption_reference_step()));
        // Adaptive steps where the policy runs them, as the renderer decides; else the lattice.
        let bricks = (r.adaptive_error > 0.0 && r.mode == Mode::Dvr)
            .then(|| {
                let grid = BrickGrid::from_volume(volume);
                let key = MaskKey::new(scene, Pass::Dvr, &lut, volume.dims, volume.extent());
                let info = grid.brick_info(&key);
                let budget = r.adaptive_error * BUDGET_PER_ERROR;
                policy
                    .runs(adaptive_pays(&info, budget, key.samples_per_brick()))
                    .then_some(adaptive::Bricks { grid, info })
            })
            .flatten();
        let voxel_gradients = r
            .shading
            .as_ref()
            .filter(|sh| sh.gradients == crate::scene::GradientSource::Precomputed)
            .map(|_| shade::voxel_gradients(volume));
        Reference {
            scene,
            field: Field::new(volume, scene.volume.window),
            lut,
            preint,
            bricks,
            voxel_gradients,
            dims: volume.dims,
            view: View::new(scene, volume.extent()),
            lod: None,
            frame_offset: FrameOffset::NONE,
            samples: AtomicU64::new(0),
        }
    }

    /// The same reference reading its jitter noise as accumulated frame `offset` does.
    pub fn with_frame_offset(mut self, offset: FrameOffset) -> Self {
        self.frame_offset = offset;
        self
    }

    /// The same reference on the analytic field `kind` instead of the voxels (accuracy
    /// studies; the volume must have been sampled from `kind` for the result to mean anything).
    pub fn with_analytic_field(mut self, kind: crate::volume::synthetic::FieldKind) -> Self {
        self.field = Field::analytic(self.field.volume(), self.scene.volume.window, kind);
        self
    }

    /// Samples the DVR rays rendered so far took: on the per-brick walk (SPEC §3b) every
    /// sample it reads, on the lattice every visible sample above the threshold.
    pub fn samples(&self) -> u64 {
        self.samples.load(Ordering::Relaxed)
    }

    /// Adds one ray's samples to [`Reference::samples`].
    fn count(&self, n: u64) {
        self.samples.fetch_add(n, Ordering::Relaxed);
    }

    /// Renders the whole image.
    pub fn render(&self) -> Frame {
        self.render_pixels(|px, py| self.pixel(px, py))
    }

    /// Renders every pixel whose ray hits the box with `shade` (the background elsewhere).
    fn render_with(&self, shade: impl Fn(&Ray) -> [f64; 4] + Sync) -> Frame {
        self.render_pixels(|px, py| match self.ray(px, py) {
            Some(ray) => shade(&ray),
            None => self.background(),
        })
    }

    fn render_pixels(&self, pixel: impl Fn(u32, u32) -> [f64; 4] + Sync) -> Frame {
        let (w, h) = (self.view.width, self.view.height);
        let pixels: Vec<[f32; 4]> = (0..h)
            .into_par_iter()
            .flat_map_iter(|py| (0..w).map(move |px| (px, py)))
            .map(|(px, py)| pixel(px, py).map(|v| v as f32))
            .collect();
        Frame {
            width: w,
            height: h,
            pixels,
        }
    }

    /// The ray through pixel `(px, py)`, or `None` when it misses the box.
    pub fn ray(&self, px: u32, py: u32) -> Option<Ray> {
        let dir_world = self.view.dir_world(px, py);
        let eye_unit = self.view.eye_unit();
        let dir_unit = self.view.unit_from_world.transform_vector3(dir_world);
        let (t_enter, t_exit) = intersect_unit_box(eye_unit, dir_unit)?;
        Some(Ray {
            eye_unit,
            dir_unit,
            dir_world,
            t_enter,
            t_exit,
            jitter: self.scene.render.jitter.offset(px, py, self.frame_offset),
        })
    }

    /// The background as an output pixel (alpha 0).
    fn background(&self) -> [f64; 4] {
        let [r, g, b] = self.scene.background;
        [r, g, b, 0.0]
    }

    /// One pixel's RGBA.
    pub fn pixel(&self, px: u32, py: u32) -> [f64; 4] {
        let Some(ray) = self.ray(px, py) else {
            return self.background();
        };
        match self.scene.render.mode {
            Mode::Dvr => self.dvr(&ray),
            Mode::Mip => self.mip(&ray),
            Mode::Iso => self.iso(&ray),
        }
    }

    /// SPEC §3: lattice sample `k` of `ray` is at `t0 + (k + j) step`. The one lattice rule:
    /// every pass that marches the lattice (DVR, MIP, isosurface, pre-integration, empty-space
    /// skipping) takes its sample positions from here.
    pub(super) fn lattice_t(&self, ray: &Ray, k: u64) -> f64 {
        ray.t_enter + (k as f64 + ray.jitter) * self.scene.render.step
    }

    /// The inverse of [`Reference::lattice_t`]: the smallest `k` (as f64, maybe negative or
    /// past the end) whose sample lies at or after `t`, `ceil((t - t0) / step - j)`.
    pub(super) fn lattice_k_at_or_after(&self, ray: &Ray, t: f64) -> f64 {
        ((t - ray.t_enter) / self.scene.render.step - ray.jitter).ceil()
    }

    /// The clip plane `a x + b y + c z + d` (in U) as its normal `(a, b, c)` and `d`, when the
    /// scene's clip is on.
    pub(super) fn clip_plane(&self) -> Option<(DVec3, f64)> {
        let clip = &self.scene.clip;
        let [a, b, c, d] = clip.plane;
        clip.enabled.then(|| (DVec3::new(a, b, c), d))
    }

    /// SPEC's clip rule, the one clip test: a sample at `u` is hidden when the plane is on and
    /// `a x + b y + c z + d > 0` there.
    pub(super) fn clipped(&self, u: DVec3) -> bool {
        self.clip_plane()
            .is_some_and(|(normal, d)| normal.dot(u) + d > 0.0)
    }

    /// The lattice indices `[first, end)` of the ray's visible samples: `t_k < t_exit`,
    /// `k < max_steps`, not clipped (the clip plane's half-space keeps them consecutive).
    pub(super) fn visible_span(&self, ray: &Ray) -> (u64, u64) {
        let max = u64::from(self.scene.render.max_steps);
        let (mut first, mut end) = (None, 0);
        for k in 0..max {
            let t = self.lattice_t(ray, k);
            if t >= ray.t_exit {
                break;
            }
            if !self.clipped(ray.eye_unit + t * ray.dir_unit) {
                first.get_or_insert(k);
                end = k + 1;
            }
        }
        (first.unwrap_or(0), end)
    }

    /// Calls `visit(t, u, d)` for each visible sample (in range, not clipped, `d > threshold`)
    /// in order, until it returns `false`.
    fn march(&self, ray: &Ray, mut visit: impl FnMut(f64, DVec3, f64) -> bool) {
        let r = &self.scene.render;
        for k in 0..u64::from(r.max_steps) {
            let t = self.lattice_t(ray, k);
            if t >= ray.t_exit {
                break;
            }
            let u = ray.eye_unit + t * ray.dir_unit;
            if self.clipped(u) {
                continue;
            }
            let d = self.field_at(t).density(u);
            if d <= r.threshold {
                continue;
            }
            if !visit(t, u, d) {
                break;
            }
        }
    }

    /// Classification: `(d, d, d, d)` or `LUT(d)`.
    fn classify(&self, d: f64) -> [f64; 4] {
        match self.scene.render.classification {
            Classification::Gray => [d; 4],
            Classification::Tf => self.lut.sample(d),
        }
    }

    /// The output rule (SPEC §4) for accumulated premultiplied colour `c` and opacity `a`.
    fn output(&self, c: [f64; 3], a: f64) -> [f64; 4] {
        let r = &self.scene.render;
        let bg = self.scene.background;
        let ch = |i: usize| (c[i] * r.intensity * r.color[i] + (1.0 - a) * bg[i]).clamp(0.0, 1.0);
        [ch(0), ch(1), ch(2), a]
    }

    fn dvr(&self, ray: &Ray) -> [f64; 4] {
        if let Some(table) = &self.preint {
            return self.dvr_preint(ray, table);
        }
        if let Some(bricks) = &self.bricks {
            return self.dvr_adaptive(ray, bricks);
        }
        let r = &self.scene.render;
        // Opacity correction's exponent, `None` where it is 1: `x^1 = x` in IEEE 754, so the
        // image is the same bit for bit without `powf` (the default scene's steps). A branch
        // inside one expression would not do: the compiler folds it back into the call.
        let exponent = r
            .opacity_correction
            .as_ref()
            .map(|oc| r.step / oc.reference_step)
            .filter(|&e| e != 1.0);
        let mut color = [0.0; 3];
        let mut alpha = 0.0;
        let mut samples = 0;
        self.march(ray, |t, u, d| {
            samples += 1;
            let c = self.lit(self.classify(d), u, t, ray);
            if c[3] == 0.0 {
                // A clear sample adds exactly 0 to colour and opacity.
                return true;
            }
            let a = match (&r.opacity_correction, exponent) {
                (Some(_), Some(e)) => 1.0 - (1.0 - c[3]).powf(e),
                (Some(_), None) => 1.0 - (1.0 - c[3]),
                (None, _) => c[3],
            };
            for i in 0..3 {
                color[i] += (1.0 - alpha) * c[i] * a;
            }
            alpha += (1.0 - alpha) * a;
            alpha < r.early_termination
        });
        self.count(samples);
        self.output(color, alpha)
    }

    fn mip(&self, ray: &Ray) -> [f64; 4] {
        let mut max_d: Option<f64> = None;
        self.march(ray, |_, _, d| {
            max_d = Some(max_d.map_or(d, |m: f64| m.max(d)));
            true
        });
        match max_d {
            None => self.background(),
            Some(m) => {
                let c = self.classify(m);
                self.output([c[0] * c[3], c[1] * c[3], c[2] * c[3]], c[3])
            }
        }
    }
}

/// Renders `scene` over `volume` on the CPU.
pub fn render(scene: &Scene, volume: &Volume) -> Frame {
    render_with_adaptive_policy(scene, volume, AdaptivePolicy::WherePays)
}

/// [`render`] with adaptive steps following `policy`: under users' policy, where the per-brick
/// scheme does not pay, at the stride [`adaptive_stride`] takes.
pub fn render_with_adaptive_policy(
    scene: &Scene,
    volume: &Volume,
    policy: AdaptivePolicy,
) -> Frame {
    if let Some(choice) = integral_choice(scene, volume) {
        return integral_frame(scene, volume, &choice);
    }
    let reference = Reference::with_adaptive_policy(scene, volume, policy);
    if policy == AdaptivePolicy::WherePays && reference.bricks.is_none() {
        let stride = probed_stride(scene, volume);
        if stride > 1.0 {
            return Reference::new(&stride::strided(scene, stride), volume).render();
        }
    }
    reference.render()
}

/// The step `scene`'s `render.integral_error` takes (`policy::integral`), judged on this
/// reference's own probes; `None` where it asks for none.
pub fn integral_choice(scene: &Scene, volume: &Volume) -> Option<integral::Choice> {
    if !steps::integral_applies(scene) {
        return None;
    }
    let r = &scene.render;
    let bricks = steps::regions_apply(scene);
    // The reference renders without failing.
    integral::choose(r.integral_error, r.step, bricks, probe_at(scene, volume)).ok()
}

/// `scene`'s image at the steps its `integral_error` chose (`choice`): the per-brick walk
/// runs wherever a threshold is set, as on the probes that judged it.
pub fn integral_frame(scene: &Scene, volume: &Volume, choice: &integral::Choice) -> Frame {
    let steps = integral::Steps {
        step: choice.step,
        threshold: choice.threshold,
    };
    let chosen = steps::with_steps(scene, steps);
    Reference::with_adaptive_policy(&chosen, volume, AdaptivePolicy::Always).render()
}

/// Draws `scene`'s probes at steps on this reference (the per-brick walk always on where a
/// probe sets a threshold), with their sample counts.
fn probe_at<'a>(
    scene: &'a Scene,
    volume: &'a Volume,
) -> impl FnMut(integral::Steps) -> crate::error::Result<integral::Probe> + 'a {
    let size = integral::probe_size(scene.camera.width, scene.camera.height);
    move |s| {
        let probe = steps::probe(scene, s, size);
        let reference = Reference::with_adaptive_policy(&probe, volume, AdaptivePolicy::Always);
        let frame = reference.render();
        Ok(integral::Probe {
            frame,
            samples: reference.samples(),
        })
    }
}

/// The estimated error against the integral of `scene`'s image, at its own step or the one
/// its `integral_error` chose (`policy::integral::estimate_at`, on this reference's probes).
pub fn estimate_error(scene: &Scene, volume: &Volume) -> integral::Estimate {
    if let Some(choice) = integral_choice(scene, volume) {
        return choice.estimate;
    }
    // The reference renders without failing.
    integral::estimate_at(scene.render.step, probe_at(scene, volume)).unwrap_or(
        integral::Estimate {
            rmse: f64::INFINITY,
            p99: f64::INFINITY,
            order: 0.0,
            method: integral::Method::Richardson,
        },
    )
}

/// The mean of `frames` renders of `scene`, frame `i` reading its noise at
/// [`FrameOffset::frame`]`(i)` (progressive refinement, as the GPU accumulates it: users'
/// adaptive steps chosen once, on the scene's own image).
pub fn render_accumulated(scene: &Scene, volume: &Volume, frames: u32) -> Frame {
    let stride = if Reference::new(scene, volume).bricks.is_some() {
        1.0
    } else {
        probed_stride(scene, volume)
    };
    let strided = (stride > 1.0).then(|| stride::strided(scene, stride));
    let scene = strided.as_ref().unwrap_or(scene);
    let mut sum = crate::frame::Accumulation::default();
    for i in 0..frames.max(1) {
        sum.add(
            &Reference::new(scene, volume)
                .with_frame_offset(FrameOffset::frame(i))
                .render(),
        );
    }
    sum.mean()
}

/// The stride users' adaptive steps take on `scene` (`policy::stride`), judged on this
/// reference's own probes: 1 for the lattice, and where the per-brick scheme runs.
pub fn adaptive_stride(scene: &Scene, volume: &Volume) -> f64 {
    if Reference::new(scene, volume).bricks.is_some() {
        return 1.0;
    }
    probed_stride(scene, volume)
}

fn probed_stride(scene: &Scene, volume: &Volume) -> f64 {
    let probe = |s: &Scene| Ok(Reference::new(s, volume).render());
    // The reference renders without failing.
    stride::choose(scene, probe).unwrap_or(1.0)
}
