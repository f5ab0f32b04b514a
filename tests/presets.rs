//! The presets in `scenes/`: every file parses and validates; each one whose volume file is here
//! renders on the GPU (64x64, validation on) to something other than its background, and to the
//! same image without empty-space skipping. Also the
//! scene's `volume.load` block and `vkvol info`'s SHA-256 on a generated file.

mod common;

use std::path::{Path, PathBuf};

use vkvol::scene::Scene;
use vkvol::volume::cache::Cache;
use vkvol::volume::formats;
use vkvol::volume::{SourceInfo, SourceType, Volume, Voxels};

/// Every `scenes/*.json`, sorted.
fn preset_files() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    files.sort();
    files
}

#[test]
fn every_preset_parses_and_validates() {
    let files = preset_files();
    assert!(files.len() >= 17, "expected the presets, found {files:?}");
    for path in &files {
        let scene = Scene::load(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        scene.validate().unwrap();
        // The scene writes back to itself.
        let again = Scene::from_json(&scene.to_json(), scene.base_dir.clone()).unwrap();
        assert_eq!(again, scene, "{}", path.display());
    }
}

#[test]
fn presets_with_their_volume_render_more_than_background() {
    let mut present = Vec::new();
    for path in preset_files() {
        let mut scene = Scene::load(&path).unwrap();
        // Analytic volumes are always here; files may not be.
        let volume = scene.volume_path().unwrap_or_default();
        if scene.volume.synthetic.is_some() || volume.exists() {
            scene.camera.width = 64;
            scene.camera.height = 64;
            present.push((path, scene));
        } else {
            println!(
                "skipping render of {}: volume {} not here (untested preset)",
                path.display(),
                volume.display()
            );
        }
    }
    let Some(mut renderer) = common::renderer() else {
        return;
    };
    // Several presets could share a file; the cache loads each once.
    let cache = Cache::new(256 << 20);
    for (path, scene) in &present {
        let volume = cache.load_scene(scene).unwrap();
        let out = common::gpu_render(&mut renderer, scene, &volume);
        let bg = scene.background.map(|c| c as f32);
        let differs = out
            .frame
            .pixels
            .iter()
            .filter(|p| (0..3).any(|c| (p[c] - bg[c]).abs() > 4.0 / 255.0))
            .count();
        let fraction = differs as f64 / out.frame.pixels.len() as f64;
        eprintln!(
            "{}: {:.1}% of pixels differ from the background",
            path.display(),
            100.0 * fraction
        );
        // Skipping leaves out only samples that add nothing, whatever each preset's path.
        let mut plain = scene.clone();
        plain.render.empty_space_skipping = false;
        let unskipped = common::gpu_render(&mut renderer, &plain, &volume);
        let changed = common::changed_pixels(&out.frame, &unskipped.frame);
        assert_eq!(
            changed,
            0,
            "{}: {changed} pixels change without skipping",
            path.display()
        );
        if fraction < 0.02 {
            let failed = common::artefact_dir().join(format!(
                "preset-{}.png",
                path.file_stem().unwrap().to_string_lossy()
            ));
            let _ = out.frame.save_png(&failed, true);
            panic!(
                "{}: only {:.2}% of the image differs from the background; image: {}",
                path.display(),
                100.0 * fraction,
                failed.display()
            );
        }
    }
}

#[test]
fn volume_load_block_maps_to_load_options_and_names_bad_keys() {
    let scene = Scene::from_json(
        r#"{"volume": {"path": "v.raw", "load": {"dims": [4, 5, 6], "type": "short",
            "endian": "big", "header_skip": 16, "downsample": 2}}}"#,
        ".".into(),
    )
    .unwrap();
    let o = scene.load_options().unwrap();
    assert_eq!(o.dims, Some([4, 5, 6]));
    assert_eq!(o.source_type, Some(SourceType::I16));
    assert_eq!(o.endian, Some(formats::Endian::Big));
    assert_eq!((o.header_skip, o.downsample), (16, 2));
    // Old scenes: no block, default options.
    let plain = Scene::from_json(r#"{"volume": {"path": "v.raw"}}"#, ".".into()).unwrap();
    assert_eq!(
        plain.load_options().unwrap(),
        formats::LoadOptions::default()
    );
    assert!(!plain.to_json().contains("load"));
    for (load, key) in [
        (r#"{"type": "complex"}"#, "volume.load.type"),
        (r#"{"endian": "middle"}"#, "volume.load.endian"),
        (r#"{"dims": [1, 0, 1]}"#, "volume.load.dims[1]"),
        (r#"{"downsample": 0}"#, "volume.load.downsample"),
        (r#"{"atlas_channel": 4}"#, "volume.load.atlas_channel"),
        (r#"{"spacing": [1, -1, 1]}"#, "volume.load.spacing[1]"),
        (r#"{"atlas_grid": [0, 16]}"#, "volume.load.atlas_grid[0]"),
        (r#"{"dim": [1, 1, 1]}"#, "dim"),
    ] {
        let text = format!(r#"{{"volume": {{"path": "v.raw", "load": {load}}}}}"#);
        let e = Scene::from_json(&text, ".".into()).unwrap_err().to_string();
        assert!(e.contains(key), "{load}: {e}");
    }
    let e = Scene::from_json(
        r#"{"volume": {"synthetic": {"kind": "sphere", "n": 8}, "load": {"downsample": 2}}}"#,
        ".".into(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("volume.load"), "{e}");
}

#[test]
fn raw_scene_with_load_block_loads_as_asked() {
    let dir = std::env::temp_dir().join(format!("vkvol-presets-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // 16 header bytes, then 3x2x2 big-endian u16.
    let mut bytes = vec![0xAAu8; 16];
    for i in 0..12u16 {
        bytes.extend((i * 1000).to_be_bytes());
    }
    std::fs::write(dir.join("odd.bin"), &bytes).unwrap();
    let scene = Scene::from_json(
        r#"{"volume": {"path": "odd.bin", "load": {"dims": [3, 2, 2], "type": "uint16",
            "endian": "big", "header_skip": 16}}}"#,
        dir.clone(),
    )
    .unwrap();
    let v = vkvol::load_scene_volume(&scene).unwrap();
    assert_eq!(v.dims, [3, 2, 2]);
    assert_eq!(
        v.voxels,
        Voxels::U16((0..12).map(|i| i * 1000).collect::<Vec<u16>>())
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn vkvol_info_prints_the_sha256_of_the_voxels() {
    use sha2::{Digest, Sha256};
    let dir = std::env::temp_dir().join(format!("vkvol-info-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let voxels: Vec<u16> = (0..5 * 4 * 3)
        .map(|i: u32| (i * 2741 % 65536) as u16)
        .collect();
    let volume = Volume::new(
        "generated",
        [5, 4, 3],
        [1.0, 1.0, 2.0],
        Voxels::U16(voxels.clone()),
        SourceInfo {
            format: "test".into(),
            source_type: SourceType::U16,
            value_range: (0.0, 65535.0),
            credits: vec![],
        },
    )
    .unwrap();
    let expected: String = Sha256::digest(
        voxels
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect::<Vec<u8>>(),
    )
    .iter()
    .map(|b| format!("{b:02x}"))
    .collect();
    // Big-endian on disk: the hash is of the decoded voxels, not the file.
    let path = dir.join("gen.nrrd");
    formats::save_with(&volume, &path, formats::Endian::Big).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_vkvol"))
        .args(["info", "--no-gpu"])
        .arg(&path)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = stdout
        .lines()
        .find(|l| l.starts_with("sha256:"))
        .unwrap_or_else(|| panic!("no sha256 line in:\n{stdout}"));
    assert_eq!(
        line.split_whitespace().nth(1),
        Some(expected.as_str()),
        "{stdout}"
    );
    assert!(stdout.contains("dims:      5x4x3"), "{stdout}");
    assert!(stdout.contains("spacing:   1 1 2"), "{stdout}");
    // And `convert` keeps the voxels: the converted file hashes the same.
    let raw = dir.join("gen.raw");
    let conv = std::process::Command::new(env!("CARGO_BIN_EXE_vkvol"))
        .args(["convert"])
        .arg(&path)
        .arg(&raw)
        .output()
        .unwrap();
    assert!(
        conv.status.success(),
        "{}",
        String::from_utf8_lossy(&conv.stderr)
    );
    assert!(String::from_utf8_lossy(&conv.stdout).contains(&expected));
    let back = formats::load(&raw, &formats::LoadOptions::default()).unwrap();
    assert_eq!(back.voxels, volume.voxels);
    let _ = std::fs::remove_dir_all(&dir);
}
