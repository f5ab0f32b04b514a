//! The benchmark protocol behind `vkvol bench`: which scenes, what is timed and how, and the
//! figures derived from it, as text and CSV. The CLI only parses its arguments and prints.
//!
//! The default set is Marschner-Lobb at 256^3, a sparse synthetic (a small opaque core in a
//! 256^3 sphere field) and every dataset preset in the scenes folder whose volume file is
//! present. For each scene and image side (square images), [`measure`] times the scene's pass
//! without empty-space skipping, then the sampling ceiling (a pass that only takes the DVR
//! rays' trilinear samples), then the pass with skipping: each the median of `repeats` GPU
//! timestamped dispatches after [`WARMUP`] untimed ones; for DVR, then the adaptive scheme
//! itself (SPEC 3b, at the scene's bound or 1/255), then what users get at that bound: the
//! scheme where it can pay, else the stride its probes accept (`render::stride`), else the
//! lattice. A [`Row`] holds the timings;
//! the speedup and the fractions of the ceiling come from them. Volumes load once through the
//! shared cache. Renders through [`crate::render`]; touches no Vulkan itself.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::render::skipping::AdaptivePolicy;
use crate::render::stride::Steps;
use crate::render::{Pass, Renderer, Timing, percentile};
use crate::scene::{OneOrThree, Scene, SyntheticDesc};
use crate::transfer::{Point, TransferFunction};
use crate::volume::cache::Cache;
use crate::voxel::FieldKind;

/// Host memory the bench keeps for volumes shared between its runs.
pub const CACHE_BYTES: u64 = 2 << 30;

/// Untimed dispatches before each measurement.
pub const WARMUP: usize = 3;

fn synthetic(kind: FieldKind, n: u32) -> Scene {
    let mut scene = Scene::builtin_default();
    scene.volume.synthetic = Some(SyntheticDesc {
        kind,
        n: OneOrThree::One(n),
        spacing: OneOrThree::One(1.0),
    });
    scene
}

/// The default benchmark set.
#[derive(Clone, Debug)]
pub struct DefaultSet {
    /// The scenes by name, in the order they are timed.
    pub scenes: Vec<(String, Scene)>,
    /// One line per dataset preset left out because its volume file is missing.
    pub skipped: Vec<String>,
}

/// The default benchmark set, named: the two synthetic scenes, then the dataset presets of
/// `scenes_dir` (not the `iso_*` and `study_*` scenes made from the same files) in file-name
/// order. Presets whose volume file is missing are left out and listed in
/// [`DefaultSet::skipped`].
///
/// # Errors
/// [`Error::Io`] when the folder cannot be read, the scene's errors for a preset that does
/// not load.
pub fn default_scenes(scenes_dir: &Path) -> Result<DefaultSet> {
    let mut out = vec![(
        "marschner_lobb_256".to_string(),
        synthetic(FieldKind::MarschnerLobb, 256),
    )];
    // Sparse: only d > 0.85 of the sphere field is visible, a core of radius 0.15 in U.
    let mut sparse = synthetic(FieldKind::Sphere, 256);
    sparse.model.rotation_deg = [0.0; 3];
    sparse.transfer_function = TransferFunction::Points(vec![
        Point {
            d: 0.0,
            rgba: [0.0; 4],
        },
        Point {
            d: 0.85,
            rgba: [0.0; 4],
        },
        Point {
            d: 1.0,
            rgba: [1.0, 0.8, 0.5, 0.6],
        },
    ]);
    out.push(("sparse_core_256".to_string(), sparse));
    let mut presets: Vec<PathBuf> = std::fs::read_dir(scenes_dir)
        .map_err(|e| Error::io(scenes_dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    presets.sort();
    let mut skipped = Vec::new();
    for path in presets {
        let scene = Scene::load(&path)?;
        let name = path.file_stem().map(|s| s.to_string_lossy().into_owned());
        // The dataset presets, not the isosurface and study scenes made from the same files.
        let dataset = |n: &str| !n.starts_with("iso_") && !n.starts_with("study_");
        match (scene.volume_path(), name) {
            (Some(volume), Some(name)) if volume.exists() && dataset(&name) => {
                out.push((name, scene));
            }
            (Some(volume), Some(name)) if dataset(&name) => {
                skipped.push(format!("skipping {name}: {} not here", volume.display()));
            }
            _ => {}
        }
    }
    Ok(DefaultSet {
        scenes: out,
        skipped,
    })
}

/// One measurement: a scene at one image side.
#[derive(Clone, Debug)]
pub struct Row {
    /// The scene's name.
    pub name: String,
    /// Image side in pixels.
    pub size: u32,
    /// The scene's pass.
    pub pass: Pass,
    /// The pass without empty-space skipping.
    pub off: Timing,
    /// The pass with it.
    pub on: Timing,
    /// The sampling ceiling at the same size.
    pub ceiling: Timing,
    /// DVR: the adaptive scheme itself (`AdaptivePolicy::Always`, skipping on) at the scene's
    /// `adaptive_error`, or 1/255 where the scene has none.
    pub adaptive: Option<Timing>,
    /// DVR: what users get at that bound (`AdaptivePolicy::WherePays`, skipping on), and how.
    pub users: Option<(Timing, Steps)>,
}

impl Row {
    /// Time without skipping over time with it.
    pub fn speedup(&self) -> f64 {
        self.off.median_ms() / self.on.median_ms()
    }

    /// Samples per second without skipping, as a fraction of the ceiling's: how close the
    /// marcher itself comes to what the device can sample.
    pub fn of_ceiling(&self) -> f64 {
        self.off.samples_per_second() / self.ceiling.samples_per_second()
    }

    /// The naive marcher's samples over the time with skipping, as a fraction of the ceiling:
    /// above 1 where skipping beats the naive bound.
    pub fn effective_of_ceiling(&self) -> f64 {
        (self.off.samples as f64 / (self.on.median_ms() / 1e3)) / self.ceiling.samples_per_second()
    }

    /// The row as the table prints it (columns as [`header`]).
    pub fn line(&self) -> String {
        let timed = |t: Option<&Timing>| match t {
            Some(t) => (format!("{:.3}", t.median_ms()), t.samples.to_string()),
            None => ("-".into(), "-".into()),
        };
        let (adapt_ms, adapt_samples) = timed(self.adaptive.as_ref());
        let (users_ms, users_samples) = timed(self.users.as_ref().map(|(t, _)| t));
        let used = self
            .users
            .as_ref()
            .map_or("-".into(), |(_, get)| get.to_string());
        format!(
            "{:<20} {:>5} {:>4} {:>10.3} {:>10.3} {:>7.2} {:>11} {:>11} {:>9.1} {:>9.1} {:>7.2} {:>8.2} {:>7.2} {:>10} {:>11} {:>10} {:>11} {:>7}",
            self.name,
            self.size,
            self.pass.name(),
            self.off.median_ms(),
            self.on.median_ms(),
            self.speedup(),
            self.off.samples,
            self.on.samples,
            self.off.samples_per_second() / 1e6,
            self.ceiling.samples_per_second() / 1e6,
            self.of_ceiling(),
            self.effective_of_ceiling(),
            1e3 / self.on.median_ms(),
            adapt_ms,
            adapt_samples,
            users_ms,
            users_samples,
            used
        )
    }
}

/// The table's column names, aligned as [`Row::line`].
pub fn header() -> String {
    format!(
        "{:<20} {:>5} {:>4} {:>10} {:>10} {:>7} {:>11} {:>11} {:>9} {:>9} {:>7} {:>8} {:>7} {:>10} {:>11} {:>10} {:>11} {:>7}",
        "scene",
        "size",
        "pass",
        "ms_noskip",
        "ms_skip",
        "speedup",
        "samples",
        "samp_skip",
        "Ms/s",
        "ceil_Ms/s",
        "of_ceil",
        "eff_ceil",
        "fps",
        "ms_adapt",
        "samp_adapt",
        "ms_users",
        "samp_users",
        "users"
    )
}

/// Times every scene at every side as the protocol says (see the module doc), calling `each`
/// with each row as it is measured.
///
/// # Errors
/// The volume's load errors and the renderer's errors.
pub fn measure(
    renderer: &mut Renderer,
    scenes: &[(String, Scene)],
    sizes: &[u32],
    repeats: usize,
    mut each: impl FnMut(&Row),
) -> Result<Vec<Row>> {
    let cache = Cache::new(CACHE_BYTES);
    let mut rows = Vec::new();
    for (name, scene) in scenes {
        let volume = cache.load_scene(scene)?;
        renderer.upload_volume(&volume)?;
        let pass = Pass::for_scene(scene);
        for &size in sizes {
            let mut scene = scene.clone();
            scene.camera.width = size;
            scene.camera.height = size;
            // The lattice columns; the adaptive ones take the scene's bound below.
            let bound = scene.render.adaptive_error;
            scene.render.adaptive_error = 0.0;
            scene.render.empty_space_skipping = false;
            let off = renderer.time_pass(&scene, pass, WARMUP, repeats)?;
            let ceiling = renderer.time_pass(&scene, Pass::Ceiling, WARMUP, repeats)?;
            scene.render.empty_space_skipping = true;
            let on = renderer.time_pass(&scene, pass, WARMUP, repeats)?;
            let (adaptive, users) = if pass == Pass::Dvr {
                let mut s = scene.clone();
                s.render.adaptive_error = if bound > 0.0 { bound } else { 1.0 / 255.0 };
                renderer.set_adaptive_policy(AdaptivePolicy::Always);
                let scheme = renderer.time_pass(&s, pass, WARMUP, repeats);
                renderer.set_adaptive_policy(AdaptivePolicy::WherePays);
                let get = renderer.adaptive_steps(&s)?;
                let users = renderer.time_pass(&s, pass, WARMUP, repeats)?;
                (Some(scheme?), Some((users, get)))
            } else {
                (None, None)
            };
            let row = Row {
                name: name.clone(),
                size,
                pass,
                off,
                on,
                ceiling,
                adaptive,
                users,
            };
            each(&row);
            rows.push(row);
        }
    }
    Ok(rows)
}

/// The rows as CSV, with a header line.
pub fn csv(rows: &[Row]) -> String {
    let mut out = String::from(
        "scene,width,height,pass,ms_noskip,ms_noskip_p10,ms_noskip_p90,ms_skip,ms_skip_p10,\
         ms_skip_p90,speedup,samples_noskip,samples_skip,samples_per_s_skip,ceiling_ms,\
         ceiling_samples,ceiling_samples_per_s,fraction_of_ceiling,effective_fraction_of_ceiling,\
         ms_adaptive,samples_adaptive,ms_users,samples_users,users_get\n",
    );
    for r in rows {
        out.push_str(&format!(
            "{},{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{},{},{:.0},{:.4},{},{:.0},{:.4},{:.4},{},{},{},{},{}\n",
            r.name,
            r.size,
            r.size,
            r.pass.name(),
            r.off.median_ms(),
            percentile(&r.off.ms, 0.1),
            percentile(&r.off.ms, 0.9),
            r.on.median_ms(),
            percentile(&r.on.ms, 0.1),
            percentile(&r.on.ms, 0.9),
            r.speedup(),
            r.off.samples,
            r.on.samples,
            r.on.samples_per_second(),
            r.ceiling.median_ms(),
            r.ceiling.samples,
            r.ceiling.samples_per_second(),
            r.of_ceiling(),
            r.effective_of_ceiling(),
            r.adaptive
                .as_ref()
                .map_or(String::new(), |t| format!("{:.4}", t.median_ms())),
            r.adaptive
                .as_ref()
                .map_or(String::new(), |t| t.samples.to_string()),
            r.users
                .as_ref()
                .map_or(String::new(), |(t, _)| format!("{:.4}", t.median_ms())),
            r.users
                .as_ref()
                .map_or(String::new(), |(t, _)| t.samples.to_string()),
            r.users
                .as_ref()
                .map_or(String::new(), |(_, get)| get.to_string()),
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn timing(ms: f64, samples: u64) -> Timing {
        Timing {
            ms: vec![ms; 3],
            samples,
        }
    }

    fn row(pass: Pass, adaptive: Option<Timing>) -> Row {
        let users = adaptive
            .is_some()
            .then(|| (timing(11.0, 550), Steps::Stride(1.5)));
        Row {
            name: "scene".into(),
            size: 512,
            pass,
            off: timing(20.0, 1000),
            on: timing(10.0, 600),
            ceiling: timing(8.0, 1000),
            adaptive,
            users,
        }
    }

    #[test]
    fn table_and_csv_rows_have_their_headers_columns() {
        let rows = [
            row(Pass::Dvr, Some(timing(12.0, 500))),
            row(Pass::Mip, None),
        ];
        let columns = header().split_whitespace().count();
        for r in &rows {
            assert_eq!(r.line().split_whitespace().count(), columns, "{}", r.line());
        }
        let text = csv(&rows);
        let lines: Vec<&str> = text.lines().collect();
        let fields = lines[0].split(',').count();
        for l in &lines[1..] {
            assert_eq!(l.split(',').count(), fields, "{l}");
        }
        // The DVR row names the adaptive scheme's time and samples, then what users get and
        // how; the MIP row has none.
        assert!(
            lines[1].ends_with(",12.0000,500,11.0000,550,x1.5"),
            "{}",
            lines[1]
        );
        assert!(lines[2].ends_with(",,,,,"), "{}", lines[2]);
        assert!(rows[0].line().ends_with(" x1.5"));
        assert!(rows[1].line().ends_with(" -"));
    }
}
