//! Shared harness for GPU tests: one validated device and renderer per test binary, GPU against
//! CPU reference comparison, and failure artefacts (actual, expected and difference images).
#![allow(dead_code)]

use std::ops::{Deref, DerefMut};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

use vkvol::frame::{Diff, Frame, compare, difference_image};
use vkvol::render::{OutputFormat, Renderer};
use vkvol::scene::Scene;
use vkvol::vk::{Device, DeviceDesc};
use vkvol::volume::{Volume, Voxels};

pub mod viewer;

/// The shared renderer, built by the first test that asks and torn down by the last one out.
static RENDERER: Mutex<Option<Renderer>> = Mutex::new(None);
/// Tests holding or waiting for the shared renderer.
static USERS: AtomicUsize = AtomicUsize::new(0);

/// A test's hold on the shared renderer. When the last test holding or waiting for it lets go,
/// it drops the renderer and the device and fails the test if the validation layer reported
/// anything not yet taken, including what it reports while the device is destroyed (objects
/// never destroyed). The next test builds a fresh one.
pub struct Gpu {
    slot: MutexGuard<'static, Option<Renderer>>,
}

impl Deref for Gpu {
    type Target = Renderer;
    fn deref(&self) -> &Renderer {
        self.slot.as_ref().expect("built while held")
    }
}

impl DerefMut for Gpu {
    fn deref_mut(&mut self) -> &mut Renderer {
        self.slot.as_mut().expect("built while held")
    }
}

impl Drop for Gpu {
    fn drop(&mut self) {
        // A failing test leaves the renderer to the next one: it has failed already.
        if USERS.fetch_sub(1, Ordering::SeqCst) != 1 || std::thread::panicking() {
            return;
        }
        let Some(renderer) = self.slot.take() else {
            return;
        };
        let device = renderer.device().clone();
        drop(renderer);
        let messages = device.finish();
        assert!(
            messages.is_empty(),
            "validation layer reported {} message(s) by the time the shared device was destroyed:\n{}",
            messages.len(),
            messages.join("\n")
        );
    }
}

/// Whether `VKVOL_SKIP_GPU=1` says to skip the GPU tests (printing that this one is skipped).
pub fn gpu_skipped() -> bool {
    let skip = std::env::var("VKVOL_SKIP_GPU").is_ok_and(|v| v == "1");
    if skip {
        eprintln!("skipping GPU test: VKVOL_SKIP_GPU=1");
    }
    skip
}

/// The shared renderer on a device with validation on. Without a Vulkan device the tests fail,
/// unless `VKVOL_SKIP_GPU=1` says to skip them (and they print that they did).
pub fn renderer() -> Option<Gpu> {
    if gpu_skipped() {
        return None;
    }
    USERS.fetch_add(1, Ordering::SeqCst);
    let mut slot = RENDERER.lock().unwrap_or_else(|e| e.into_inner());
    if slot.is_none() {
        let device = Device::new(&DeviceDesc {
            validation: true,
            name: None,
            ..Default::default()
        })
        .unwrap_or_else(|e| {
            USERS.fetch_sub(1, Ordering::SeqCst);
            panic!("no Vulkan device with validation ({e}); set VKVOL_SKIP_GPU=1 to skip GPU tests")
        });
        eprintln!("GPU tests on {} ({})", device.info.name, device.info.driver);
        *slot = Some(Renderer::new(&device).unwrap_or_else(|e| {
            USERS.fetch_sub(1, Ordering::SeqCst);
            panic!("renderer: {e}")
        }));
    }
    Some(Gpu { slot })
}

/// Fails the test if the validation layer said anything since the last call.
pub fn assert_validation_silent(device: &Arc<Device>) {
    let messages = device.validation_log().take();
    assert!(
        messages.is_empty(),
        "validation layer reported {} message(s):\n{}",
        messages.len(),
        messages.join("\n")
    );
}

/// Renders `scene` over `volume` on the GPU in RGBA32F, with validation checked.
pub fn gpu_render(
    renderer: &mut Renderer,
    scene: &Scene,
    volume: &Volume,
) -> vkvol::render::Rendered {
    renderer.upload_volume(volume).expect("upload");
    let out = renderer
        .render(scene, OutputFormat::Rgba32f)
        .expect("render");
    assert_validation_silent(renderer.device());
    out
}

/// Where failure artefacts go.
pub fn artefact_dir() -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("test-images");
    std::fs::create_dir_all(&dir).expect("artefact dir");
    dir
}

/// How close a GPU image must be to the reference.
#[derive(Clone, Copy, Debug)]
pub struct Tolerance {
    /// Bound on the RGB RMSE.
    pub rmse: f64,
    /// Level above which a pixel is an outlier.
    pub outlier: f64,
    /// Bound on the fraction of outliers.
    pub outlier_fraction: f64,
    /// Bound on any single channel difference.
    pub max_abs: f64,
}

/// lavapipe (like most GPUs) filters with 8 fractional bits in the trilinear weights: each
/// sample's density is off by up to ~1/512 of the local voxel difference. Summed over a ray's
/// samples and through a TF's slope, a pixel typically moves by under 1/255; at the edges of
/// thresholds and early termination a sample can flip, which moves single pixels further. The
/// bounds: RMSE 0.006 (1.5 PNG levels), under 1% of pixels beyond 4/255, none beyond 0.25.
/// Measured on lavapipe: R8 volumes (8-bit weights) reach RMSE 0.0038 with a threshold;
/// R16 volumes are filtered in float there and differ by under 1e-4.
pub const TEXTURE_FILTER: Tolerance = Tolerance {
    rmse: 0.006,
    outlier: 4.0 / 255.0,
    outlier_fraction: 0.01,
    max_abs: 0.25,
};

/// Compares a GPU frame with the reference; on failure writes both and the difference.
pub fn assert_close(name: &str, gpu: &Frame, cpu: &Frame, tol: Tolerance) -> Diff {
    let d = compare(gpu, cpu, tol.outlier).expect("same size");
    eprintln!("{name}: {d}");
    if std::env::var("VKVOL_TEST_IMAGES").is_ok_and(|v| v == "1") {
        let _ = gpu.save_png(&artefact_dir().join(format!("{name}.gpu.png")), true);
    }
    let ok = d.rmse <= tol.rmse
        && d.outlier_fraction() <= tol.outlier_fraction
        && d.max_abs <= tol.max_abs
        && gpu.non_finite_count() == 0;
    if !ok {
        let dir = artefact_dir();
        let paths = [
            (dir.join(format!("{name}.gpu.png")), gpu.clone()),
            (dir.join(format!("{name}.cpu.png")), cpu.clone()),
            (
                dir.join(format!("{name}.diff.png")),
                difference_image(gpu, cpu, 8.0),
            ),
        ];
        for (p, f) in &paths {
            let _ = f.save_png(p, true);
        }
        panic!(
            "{name}: GPU and reference differ beyond {tol:?}: {d}; non-finite channels: {}; images: {}",
            gpu.non_finite_count(),
            paths
                .iter()
                .map(|(p, _)| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    d
}

/// A small scene over a synthetic volume, for tests.
pub fn small_scene(json_extra: &str, width: u32, height: u32) -> Scene {
    let text = format!(
        r#"{{"volume": {{"synthetic": {{"kind": "marschner_lobb", "n": 41}}}},
            "camera": {{"eye": [1.6, 1.9, 2.6], "width": {width}, "height": {height}}}
            {json_extra}}}"#
    );
    Scene::from_json(&text, PathBuf::from(".")).expect("test scene parses")
}

/// `volume` requantized to 8 bits (R8 and RG8 textures take lavapipe's 8-bit-weight path).
pub fn eight_bit(volume: &Volume) -> Volume {
    let mut v = volume.clone();
    v.voxels = Voxels::U8(
        (0..volume.voxels.len())
            .map(|i| (volume.voxels.normalized(i) * 255.0).round() as u8)
            .collect(),
    );
    v
}

/// How many pixels of `a` and `b` (the same size) differ at all.
pub fn changed_pixels(a: &Frame, b: &Frame) -> usize {
    a.pixels
        .iter()
        .zip(&b.pixels)
        .filter(|(p, q)| p != q)
        .count()
}

/// The largest channel difference between two frames (the same size); NaN (the poison)
/// counts as infinite.
pub fn max_diff(a: &Frame, b: &Frame) -> f32 {
    assert_eq!((a.width, a.height), (b.width, b.height));
    a.pixels
        .iter()
        .zip(&b.pixels)
        .flat_map(|(p, q)| (0..4).map(move |c| (p[c] - q[c]).abs()))
        .map(|d| if d.is_nan() { f32::INFINITY } else { d })
        .fold(0.0, f32::max)
}

/// Drawn: finite everywhere and not empty (the GPU wrote something).
pub fn drew(f: &Frame) -> bool {
    f.pixels.iter().all(|p| p.iter().all(|c| c.is_finite())) && f.pixels.iter().any(|p| p[3] > 0.0)
}

/// A `dims` 8-bit volume of `data` (x fastest), unit spacing.
pub fn u8_volume(name: &str, dims: [u32; 3], data: Vec<u8>) -> Volume {
    use vkvol::volume::{SourceInfo, SourceType};
    Volume::new(
        name,
        dims,
        [1.0; 3],
        Voxels::U8(data),
        SourceInfo {
            format: "test".into(),
            source_type: SourceType::U8,
            value_range: (0.0, 255.0),
            credits: vec![],
        },
    )
    .expect("test volume")
}

/// A `n`³ volume whose every voxel holds the 16-bit value `q`: trilinear filtering of it gives
/// `q / 65535` everywhere, so a ray's samples all see one density (the closed-form cases).
pub fn constant_volume(n: u32, q: u16) -> Volume {
    use vkvol::volume::{SourceInfo, SourceType};
    Volume::new(
        "constant",
        [n; 3],
        [1.0; 3],
        Voxels::U16(vec![q; (n * n * n) as usize]),
        SourceInfo {
            format: "constant (test)".into(),
            source_type: SourceType::U16,
            value_range: (f64::from(q), f64::from(q)),
            credits: Vec::new(),
        },
    )
    .expect("constant volume")
}

/// The viewer tests' scene: the Marschner-Lobb field with a banded transfer function (six
/// points), small enough for lavapipe to march every frame.
pub const VIEWER_SCENE: &str = r#"{
  "volume": {"synthetic": {"kind": "marschner_lobb", "n": 41}},
  "model": {"rotation_deg": [-90, 0, 0]},
  "camera": {"eye": [2.2, 1.9, 2.2], "width": 160, "height": 120},
  "background": [0.05, 0.05, 0.08],
  "render": {"step": 0.02},
  "transfer_function": {"points": [
    {"d": 0.0, "rgba": [0, 0, 0, 0]}, {"d": 0.3, "rgba": [0, 0, 0, 0]},
    {"d": 0.4, "rgba": [0.2, 0.4, 1.0, 0.1]}, {"d": 0.55, "rgba": [0, 0, 0, 0]},
    {"d": 0.7, "rgba": [1.0, 0.6, 0.1, 0.4]}, {"d": 1.0, "rgba": [1, 1, 1, 0.9]}]}
}"#;
