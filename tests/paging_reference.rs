//! The f64 reference at any level choice (SPEC §8, issue 26): fixed level 0 is today's image
//! bit for bit, fixed level `l` is the level-`l` volume rendered alone, `"auto"` picks levels by
//! distance as the formula says (entry and exit samples, iso and shaded DVR gradients on the
//! sample's level). CPU only.

use std::path::PathBuf;
use std::sync::Arc;

use vkvol::policy::lod::Lod;
use vkvol::reference::{self, Reference, render_levels};
use vkvol::scene::Scene;
use vkvol::volume::bricks::MemorySource;
use vkvol::volume::pyramid::{Pyramid, PyramidOptions};
use vkvol::volume::synthetic::{self, FieldKind};
use vkvol::volume::{SourceInfo, SourceType, Volume, Voxels};

const SIZE: u32 = 48;

/// The modes under test, as scene JSON fragments.
const MODES: [(&str, &str); 4] = [
    (
        "dvr",
        r#""mode": "dvr", "opacity_correction": {"reference_step": 0.01}"#,
    ),
    ("mip", r#""mode": "mip", "classification": "gray""#),
    ("iso", r#""mode": "iso", "threshold": 0.5"#),
    (
        "shaded",
        r#""mode": "dvr", "shading": {"ambient": 0.2, "diffuse": 0.7, "specular": 0.3, "shininess": 12.0}"#,
    ),
];

fn scene(render: &str, eye: [f64; 3]) -> Scene {
    scene_fov(render, eye, 45.0)
}

fn scene_fov(render: &str, eye: [f64; 3], fov: f64) -> Scene {
    let text = format!(
        r#"{{"volume": {{"synthetic": {{"kind": "marschner_lobb", "n": 128}}}},
            "camera": {{"eye": {eye:?}, "width": {SIZE}, "height": {SIZE}, "fov_y_deg": {fov}}},
            "transfer_function": {{"points": [{{"d": 0.0, "rgba": [0, 0, 0, 0]}},
                {{"d": 0.45, "rgba": [0.2, 0.4, 1, 0]}}, {{"d": 1.0, "rgba": [1, 0.8, 0.3, 0.6]}}]}},
            "iso": {{"min_alpha": 0.0}},
            "render": {{"step": 0.02, {render}}}}}"#
    );
    Scene::from_json(&text, PathBuf::from(".")).unwrap()
}

/// The levels of a 128³ Marschner-Lobb volume (128, 64, 32), built by the pyramid.
fn levels() -> Vec<Volume> {
    let v = synthetic::generate(FieldKind::MarschnerLobb, [128; 3], [1.0; 3]).unwrap();
    let dir = std::env::temp_dir().join(format!("vkvol-paging-reference-{}", std::process::id()));
    let o = PyramidOptions {
        cache_dir: dir,
        host_budget: 64 << 20,
    };
    let p = Pyramid::open(
        Arc::new(MemorySource::new("ml", Arc::new(v))),
        "ml128",
        &o,
        &mut |_, _, _| {},
    )
    .unwrap();
    (0..3).map(|l| p.level_volume(l).unwrap()).collect()
}

#[test]
fn fixed_levels_are_the_level_volumes_rendered_alone() {
    let levels = levels();
    let refs: Vec<&Volume> = levels.iter().collect();
    for (name, render) in MODES {
        let s = scene(render, [1.6, 1.9, 2.6]);
        let today = reference::render(&s, &levels[0]);
        let fixed0 = render_levels(&s, &refs, Lod::Fixed(0)).unwrap();
        assert!(
            today == fixed0,
            "{name}: fixed level 0 is not today's reference"
        );
        for l in 1..3u32 {
            let alone = reference::render(&s, &levels[l as usize]);
            let fixed = render_levels(&s, &refs, Lod::Fixed(l)).unwrap();
            assert!(
                alone == fixed,
                "{name}: fixed level {l} is not level {l} alone"
            );
            assert!(
                fixed != fixed0,
                "{name}: level {l} looks like level 0 (the test proves nothing)"
            );
        }
        // Past the last level: the last.
        assert!(
            render_levels(&s, &refs, Lod::Fixed(9)).unwrap()
                == render_levels(&s, &refs, Lod::Fixed(2)).unwrap()
        );
    }
}

/// A constant level of `dims` holding `q`.
fn constant(dims: [u32; 3], q: u16) -> Volume {
    let n = dims.iter().product::<u32>() as usize;
    let info = SourceInfo {
        format: "c".into(),
        source_type: SourceType::U16,
        value_range: (0.0, 65535.0),
        credits: vec![],
    };
    Volume::new("c", dims, [1.0; 3], Voxels::U16(vec![q; n]), info).unwrap()
}

#[test]
fn auto_picks_levels_by_distance() {
    // Levels that tell themselves apart: level l is the constant (l + 1) / 4, so a gray MIP
    // shows the level of the ray's farthest sample.
    let levels: Vec<Volume> = [[128u32; 3], [64; 3], [32; 3]]
        .iter()
        .enumerate()
        .map(|(l, &d)| constant(d, (65535 * (l as u32 + 1) / 4) as u16))
        .collect();
    let refs: Vec<&Volume> = levels.iter().collect();
    let mut all = std::collections::BTreeSet::new();
    // Two views whose farthest samples span levels 0-1 and 1-2.
    for fov in [30.0, 60.0] {
        let s = scene_fov(
            r#""mode": "mip", "classification": "gray""#,
            [1.2, 0.3, 1.4],
            fov,
        );
        let r = Reference::with_levels(&s, &refs, Lod::Auto { bias: 0 }).unwrap();
        // SPEC §8 by hand: w(t) / v0 = t (2 tan(fov / 2) / 48) / (2 / 128).
        let k = 2.0 * (fov / 2.0f64).to_radians().tan() / f64::from(SIZE) / (2.0 / 128.0);
        let expect = |t: f64| ((t * k).log2().floor().max(0.0) as u32).min(2);
        for t in [0.1, 0.9, 1.3, 1.7, 2.3, 2.5, 3.0, 5.0] {
            assert_eq!(r.level_at(t), expect(t), "t = {t}");
        }
        let frame = r.render();
        let mut seen = std::collections::BTreeSet::new();
        for py in 0..SIZE {
            for px in 0..SIZE {
                let Some(ray) = r.ray(px, py) else { continue };
                let k = ((ray.t_exit - ray.t_enter) / 0.02).ceil() - 1.0;
                let t_last = ray.t_enter + k * 0.02;
                let level = expect(t_last);
                seen.insert(level);
                let got = frame.pixels[(py * SIZE + px) as usize][0];
                // Gray MIP: rgb = m * alpha = m².
                let want = (f64::from(65535 * (level + 1) / 4) / 65535.0).powi(2);
                assert!(
                    (f64::from(got) - want).abs() < 1e-6,
                    "fov {fov} pixel {px},{py}: {got} vs level {level}"
                );
            }
        }
        assert_eq!(seen.len(), 2, "fov {fov}: {seen:?}");
        all.extend(seen);
        // A bias moves every sample's level.
        let biased = Reference::with_levels(&s, &refs, Lod::Auto { bias: 1 }).unwrap();
        for t in [0.5, 1.3, 2.5, 4.0] {
            let want = ((t * k).log2().floor() + 1.0).clamp(0.0, 2.0) as u32;
            assert_eq!(biased.level_at(t), want, "bias 1, t = {t}");
        }
    }
    assert_eq!(all.len(), 3, "the views should span levels 0..2: {all:?}");
}

#[test]
fn auto_reads_gradients_and_samples_on_the_samples_level() {
    let levels = levels();
    let refs: Vec<&Volume> = levels.iter().collect();
    // From 5 away at 24.2 degrees, every sample has t in [4, 6.2] and w / v0 = 2 t / 3.5 in
    // [2, 4): level 1 throughout, neither clamped end.
    for (name, render) in MODES {
        let s = scene_fov(render, [0.0, 0.0, 5.0], 24.2);
        let r = Reference::with_levels(&s, &refs, Lod::Auto { bias: 0 }).unwrap();
        assert_eq!((r.level_at(3.6), r.level_at(6.8)), (1, 1));
        assert_eq!((r.level_at(3.4), r.level_at(7.2)), (0, 2));
        let auto = r.render();
        let fixed1 = render_levels(&s, &refs, Lod::Fixed(1)).unwrap();
        assert!(
            auto == fixed1,
            "{name}: auto is not level 1 where every sample is at level 1"
        );
        let down = render_levels(&s, &refs, Lod::Auto { bias: -1 }).unwrap();
        assert!(
            down == reference::render(&s, &levels[0]),
            "{name}: bias -1 is not level 0"
        );
    }
}

#[test]
fn methods_without_levels_are_refused_at_other_levels() {
    let levels = levels();
    let refs: Vec<&Volume> = levels.iter().collect();
    let s = scene(r#""mode": "dvr", "preintegrated": true"#, [1.6, 1.9, 2.6]);
    assert!(Reference::with_levels(&s, &refs, Lod::Fixed(0)).is_ok());
    let e = Reference::with_levels(&s, &refs, Lod::Auto { bias: 0 })
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("render.preintegrated"), "{e}");
}
