//! Paged brick sources (SPEC §8, issue 26): region reads equal the unpaged loader's voxels for
//! raw, NRRD, NIfTI and synthetic fields, clamped at the borders; bad files give clear errors.
//! CPU only.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};

use vkvol::volume::bricks::{BrickSource, MemorySource, Region};
use vkvol::volume::formats::{self, LoadOptions};
use vkvol::volume::sources::{FieldSource, FileSource};
use vkvol::volume::synthetic::{self, FieldKind};
use vkvol::volume::{Volume, Voxels};

const BUDGET: u64 = 64 << 20;

fn temp_dir(tag: &str) -> PathBuf {
    static N: AtomicU32 = AtomicU32::new(0);
    let n = N.fetch_add(1, Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("vkvol-sources-{}-{tag}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Boxes that cross every border of a `dims` level, and some inside.
fn regions(dims: [u32; 3]) -> Vec<Region> {
    let d = dims.map(i64::from);
    vec![
        Region {
            level: 0,
            origin: [-3, -2, -1],
            size: [7, 5, 4],
        },
        Region {
            level: 0,
            origin: [d[0] - 4, d[1] - 3, d[2] - 2],
            size: [9, 6, 5],
        },
        Region {
            level: 0,
            origin: [1, 2, 1],
            size: [dims[0], 3, 2],
        },
        Region {
            level: 0,
            origin: [0, 0, 0],
            size: dims,
        },
        Region {
            level: 0,
            origin: [-1, -1, -1],
            size: dims.map(|n| n + 2),
        },
        Region {
            level: 0,
            origin: [2, 0, d[2] / 2],
            size: [3, dims[1], 1],
        },
    ]
}

/// Every region of `paged` equals the same region of the unpaged `volume`.
fn assert_same_regions(paged: &dyn BrickSource, volume: Volume, what: &str) {
    assert_eq!(paged.levels()[0], volume.dims, "{what}");
    let dims = volume.dims;
    let memory = MemorySource::new(what, Arc::new(volume));
    assert_eq!(paged.precision(), memory.precision(), "{what}");
    for r in regions(dims) {
        let (mut a, mut b) = (Voxels::U8(vec![]), Voxels::U8(vec![]));
        paged.read_region(&r, &mut a).unwrap();
        memory.read_region(&r, &mut b).unwrap();
        assert_eq!(a.len(), r.count(), "{what} {r:?}");
        assert!(
            a == b,
            "{what}: region {r:?} differs from the loaded volume"
        );
    }
}

#[test]
fn synthetic_levels_are_the_field_at_their_own_centres() {
    let n = [40, 33, 20];
    let source = FieldSource::new(FieldKind::MarschnerLobb, n, [1.0; 3]).unwrap();
    let level0 = synthetic::generate(FieldKind::MarschnerLobb, n, [1.0; 3]).unwrap();
    assert_same_regions(&source, level0, "level 0");
    // Level 1 is the field generated at level 1's size, not the mean of level 0.
    assert_eq!(source.levels(), &[[40, 33, 20], [20, 17, 10]]);
    let level1 = synthetic::generate(FieldKind::MarschnerLobb, [20, 17, 10], [1.0; 3]).unwrap();
    let region = Region {
        level: 1,
        origin: [-1, -1, -1],
        size: [22, 19, 12],
    };
    let mut a = Voxels::U8(vec![]);
    source.read_region(&region, &mut a).unwrap();
    let mut b = Voxels::U8(vec![]);
    MemorySource::new("l1", Arc::new(level1))
        .read_region(&Region { level: 0, ..region }, &mut b)
        .unwrap();
    assert!(a == b, "level 1 is not the field at level 1's centres");
    let past = Region { level: 2, ..region };
    assert!(source.read_region(&past, &mut a).is_err());
}

#[test]
fn a_huge_synthetic_field_opens_at_once() {
    let start = std::time::Instant::now();
    let source = FieldSource::new(FieldKind::MarschnerLobb, [4096; 3], [1.0; 3]).unwrap();
    assert_eq!(source.levels().len(), 8);
    let mut out = Voxels::U8(vec![]);
    let region = Region {
        level: 0,
        origin: [2048, 2048, 2048],
        size: [8, 8, 8],
    };
    source.read_region(&region, &mut out).unwrap();
    assert_eq!(out.len(), 512);
    // Nothing was generated whole: opening and one brick take far under a second.
    assert!(start.elapsed().as_secs_f64() < 5.0, "{:?}", start.elapsed());
}

/// A small volume with structure everywhere (no two neighbours equal).
fn test_volume(dims: [u32; 3], wide: bool) -> Volume {
    let count = dims.iter().product::<u32>() as usize;
    let field = synthetic::generate(FieldKind::MarschnerLobb, dims, [1.0, 0.5, 2.0]).unwrap();
    if wide {
        return field;
    }
    let Voxels::U16(v) = &field.voxels else {
        unreachable!()
    };
    let bytes = v.iter().take(count).map(|x| (x >> 8) as u8).collect();
    Volume::new(
        "t",
        dims,
        [1.0, 0.5, 2.0],
        Voxels::U8(bytes),
        field.info.clone(),
    )
    .unwrap()
}

#[test]
fn raw_nrrd_and_nifti_read_as_they_load() {
    let dir = temp_dir("formats");
    let dims = [23, 17, 9];
    for (file, wide) in [
        ("a.nrrd", false),
        ("b.nrrd", true),
        ("c.nhdr", true),
        ("d.nii", false),
        ("e.nii", true),
        ("f.raw", true),
        ("g_23x17x9_uint8.raw", false),
    ] {
        let path = dir.join(file);
        let volume = test_volume(dims, wide);
        formats::save(&volume, &path).unwrap();
        if file.starts_with('g') {
            // No .dat: the name tells.
            std::fs::remove_file(path.with_extension("dat")).unwrap();
        }
        let loaded = formats::load(&path, &LoadOptions::default()).unwrap();
        let paged = FileSource::open(&path, &LoadOptions::default(), BUDGET).unwrap();
        assert_eq!(paged.spacing(), loaded.spacing, "{file}");
        assert_same_regions(&paged, loaded, file);
    }
    // The QVis header opened itself, and a raw file read with options.
    let dat = dir.join("f.dat");
    let loaded = formats::load(&dat, &LoadOptions::default()).unwrap();
    let paged = FileSource::open(&dat, &LoadOptions::default(), BUDGET).unwrap();
    assert_same_regions(&paged, loaded, "f.dat");
    let bare = dir.join("bare.bin");
    std::fs::write(
        &bare,
        [
            vec![0u8; 7],
            (0..23 * 17 * 9).map(|i| (i % 253) as u8).collect(),
        ]
        .concat(),
    )
    .unwrap();
    let options = LoadOptions {
        dims: Some(dims),
        header_skip: 7,
        ..LoadOptions::default()
    };
    let loaded = formats::load(&bare, &options).unwrap();
    let paged = FileSource::open(&bare, &options, BUDGET).unwrap();
    assert_same_regions(&paged, loaded, "bare.bin with options");
}

/// A NRRD of `values` as `ty` (float or short), attached, in `endian` order.
fn typed_nrrd(path: &std::path::Path, dims: [u32; 3], ty: &str, endian: &str, values: &[f64]) {
    let mut out = format!(
        "NRRD0004\ntype: {ty}\ndimension: 3\nsizes: {} {} {}\nendian: {endian}\nencoding: raw\n\n",
        dims[0], dims[1], dims[2]
    )
    .into_bytes();
    for &v in values {
        let bytes: Vec<u8> = match (ty, endian) {
            ("float", "little") => (v as f32).to_le_bytes().to_vec(),
            ("float", _) => (v as f32).to_be_bytes().to_vec(),
            ("short", "little") => (v as i16).to_le_bytes().to_vec(),
            _ => (v as i16).to_be_bytes().to_vec(),
        };
        out.extend(bytes);
    }
    std::fs::write(path, out).unwrap();
}

#[test]
fn signed_and_float_data_map_by_the_scanned_range_as_loaded() {
    let dir = temp_dir("mapped");
    let dims = [19, 11, 7];
    let values: Vec<f64> = (0..19 * 11 * 7)
        .map(|i| ((i as f64) * 0.37).sin() * 900.0 - 120.0)
        .collect();
    for (ty, endian) in [("float", "little"), ("float", "big"), ("short", "big")] {
        let path = dir.join(format!("{ty}-{endian}.nrrd"));
        typed_nrrd(&path, dims, ty, endian, &values);
        let loaded = formats::load(&path, &LoadOptions::default()).unwrap();
        // A budget far under the file: the scan reads it in many small chunks.
        let paged = FileSource::open(&path, &LoadOptions::default(), 1 << 10).unwrap();
        assert_eq!(
            paged.info().value_range,
            loaded.info.value_range,
            "{ty} {endian}"
        );
        assert_same_regions(&paged, loaded, &format!("{ty} {endian}"));
    }
}

#[test]
fn a_file_shorter_than_its_header_is_refused_before_any_read() {
    let dir = temp_dir("short");
    let path = dir.join("short.nrrd");
    formats::save(&test_volume([16, 16, 16], true), &path).unwrap();
    let len = std::fs::metadata(&path).unwrap().len();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&path)
        .unwrap()
        .set_len(len - 100)
        .unwrap();
    let e = FileSource::open(&path, &LoadOptions::default(), BUDGET)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("short.nrrd") && e.contains("truncated"), "{e}");
    // A raw file whose name promises more than it holds.
    let raw = dir.join("big_64x64x64_uint16.raw");
    std::fs::write(&raw, vec![0u8; 1000]).unwrap();
    let e = FileSource::open(&raw, &LoadOptions::default(), BUDGET)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("big_64x64x64") && e.contains("truncated"), "{e}");
}

#[test]
fn a_file_truncated_while_open_fails_the_read_clearly() {
    let dir = temp_dir("open");
    let path = dir.join("v.nii");
    formats::save(&test_volume([32, 32, 32], true), &path).unwrap();
    let source = FileSource::open(&path, &LoadOptions::default(), BUDGET).unwrap();
    let mut out = Voxels::U8(vec![]);
    let last = Region {
        level: 0,
        origin: [0, 0, 24],
        size: [32, 32, 8],
    };
    source.read_region(&last, &mut out).unwrap();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&path)
        .unwrap()
        .set_len(2000)
        .unwrap();
    let e = source
        .read_region(&last, &mut out)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("v.nii") && e.contains("truncated while open"),
        "{e}"
    );
}

#[test]
fn compressed_and_slice_formats_say_they_cannot_be_paged() {
    let dir = temp_dir("gz");
    let path = dir.join("v.nii.gz");
    formats::save(&test_volume([8, 8, 8], false), &path).unwrap();
    let e = FileSource::open(&path, &LoadOptions::default(), BUDGET)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("v.nii.gz") && e.contains("gunzip"), "{e}");
    let mha = dir.join("v.mha");
    formats::save(&test_volume([8, 8, 8], false), &mha).unwrap();
    let e = FileSource::open(&mha, &LoadOptions::default(), BUDGET)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("cannot be read in bricks"), "{e}");
}

#[test]
fn size_checks_need_no_voxel() {
    use vkvol::volume::budget::{Budgets, would_page};
    let budgets = Budgets {
        gpu_bytes: 512 << 20,
        host_bytes: 1 << 30,
    };
    // marschner_lobb at n = 2048 (16 GiB): decided at once, nothing generated.
    let start = std::time::Instant::now();
    let text = r#"{"volume": {"synthetic": {"kind": "marschner_lobb", "n": 2048}}}"#;
    let scene = vkvol::scene::Scene::from_json(text, PathBuf::from(".")).unwrap();
    let desc = vkvol::open::paged_desc(&scene).unwrap();
    let paging = would_page(&desc, 2048, &budgets).unwrap();
    assert!(start.elapsed().as_secs_f64() < 1.0, "{:?}", start.elapsed());
    assert!(paging.paged());
    assert!(
        paging
            .reasons
            .iter()
            .any(|r| r.contains("16.0 GiB are over the GPU budget")),
        "{:?}",
        paging.reasons
    );
    assert_eq!(desc.levels.len(), 7);
    // A file whose header promises 64 GiB of float voxels: its layout alone decides.
    let dir = temp_dir("header");
    let path = dir.join("huge.nrrd");
    std::fs::write(
        &path,
        "NRRD0004\ntype: float\ndimension: 3\nsizes: 4096 4096 1024\nencoding: raw\n\n",
    )
    .unwrap();
    let key = vkvol::volume::cache::VolumeKey::file(&path, LoadOptions::default()).unwrap();
    let desc = vkvol::volume::pyramid::PyramidDesc::of_key(&key).unwrap();
    assert_eq!(
        desc.levels[0].bytes,
        4096 * 4096 * 1024 * 2,
        "mapped to 16 bits"
    );
    let paging = would_page(&desc, 16384, &budgets).unwrap();
    assert!(
        paging.reasons.iter().any(|r| r.contains("host budget")),
        "{:?}",
        paging.reasons
    );
    // Opening it for reads then says it is truncated, before any read.
    let e = FileSource::open(&path, &LoadOptions::default(), BUDGET)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("truncated"), "{e}");
}

#[test]
fn wide_levels_read_row_by_row_as_they_load() {
    // 9000 voxels a row: a narrow box's plane spans far more bytes than it needs, so rows are
    // read one by one; a wide box still reads its planes whole.
    let dir = temp_dir("wide");
    let path = dir.join("wide_9000x12x3_uint8.raw");
    let data: Vec<u8> = (0..9000 * 12 * 3).map(|i| ((i * 31) % 251) as u8).collect();
    std::fs::write(&path, &data).unwrap();
    let loaded = formats::load(&path, &LoadOptions::default()).unwrap();
    let paged = FileSource::open(&path, &LoadOptions::default(), BUDGET).unwrap();
    let memory = MemorySource::new("wide", Arc::new(loaded));
    for r in [
        Region {
            level: 0,
            origin: [4000, -2, -1],
            size: [3, 16, 5],
        },
        Region {
            level: 0,
            origin: [8990, 3, 1],
            size: [20, 4, 1],
        },
        Region {
            level: 0,
            origin: [-5, -1, 0],
            size: [9010, 14, 3],
        },
    ] {
        let (mut a, mut b) = (Voxels::U8(vec![]), Voxels::U8(vec![]));
        paged.read_region(&r, &mut a).unwrap();
        memory.read_region(&r, &mut b).unwrap();
        assert!(a == b, "region {r:?} differs from the loaded volume");
    }
}
