//! Integration tests of `vkvol::volume::formats`: the real files of the lab (facts from
//! `shared/volumes/SOURCES.md`), round trips through every writer, and malformed input.

use std::path::{Path, PathBuf};

use vkvol::volume::formats::{self, Endian, LoadOptions, dds};
use vkvol::volume::{SourceInfo, SourceType, Volume, Voxels};

/// The shared volumes folder, or `None` (with a message) when it is absent.
fn volumes_dir() -> Option<PathBuf> {
    let dir = std::env::var_os("VKVOL_VOLUMES")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/volumes"));
    if dir.is_dir() {
        Some(dir)
    } else {
        println!(
            "skipping: volumes folder {} not found (set VKVOL_VOLUMES)",
            dir.display()
        );
        None
    }
}

/// A fresh, unique temporary directory for one test.
fn temp_dir(tag: &str) -> PathBuf {
    use std::sync::atomic::{AtomicU32, Ordering};
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("vkvol-formats-{}-{tag}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// One expected file: name, dims, spacing, source type, value range, a credit substring.
struct Expect {
    name: &'static str,
    dims: [u32; 3],
    spacing: [f64; 3],
    ty: SourceType,
    range: (f64, f64),
    credit: Option<&'static str>,
}

const fn e(
    name: &'static str,
    dims: [u32; 3],
    spacing: [f64; 3],
    ty: SourceType,
    range: (f64, f64),
    credit: Option<&'static str>,
) -> Expect {
    Expect {
        name,
        dims,
        spacing,
        ty,
        range,
        credit,
    }
}

const U8: SourceType = SourceType::U8;

/// The PVM facts of SOURCES.md.
const PVMS: &[Expect] = &[
    e(
        "Daisy.pvm",
        [192, 180, 168],
        [1.0; 3],
        U8,
        (0.0, 254.0),
        Some("Daisy"),
    ),
    e(
        "Orange.pvm",
        [256, 256, 64],
        [0.390625, 0.390625, 1.0],
        U8,
        (0.0, 228.0),
        Some("Orange"),
    ),
    e(
        "Bucky.pvm",
        [32, 32, 32],
        [1.0; 3],
        U8,
        (0.0, 255.0),
        Some("Bucky"),
    ),
    e(
        "Neghip.pvm",
        [64, 64, 64],
        [1.0; 3],
        U8,
        (0.0, 255.0),
        Some("Neghip"),
    ),
    e(
        "Box.pvm",
        [64, 64, 64],
        [1.0; 3],
        U8,
        (0.0, 251.0),
        Some("Box"),
    ),
    e(
        "Sphere.pvm",
        [64, 64, 64],
        [1.0; 3],
        U8,
        (0.0, 251.0),
        Some("Spherical"),
    ),
    e(
        "DTI-B0.pvm",
        [128, 128, 58],
        [1.0; 3],
        SourceType::U16,
        (2.0, 3586.0),
        Some("DTI"),
    ),
    e(
        "Engine.pvm",
        [256, 256, 256],
        [1.0; 3],
        U8,
        (0.0, 255.0),
        Some("Engine"),
    ),
    e(
        "Lobster.pvm",
        [301, 324, 56],
        [1.0, 1.0, 1.4],
        U8,
        (0.0, 255.0),
        Some("Lobster"),
    ),
    e(
        "VisMale.pvm",
        [128, 256, 256],
        [1.57774, 0.995861, 1.00797],
        U8,
        (1.0, 254.0),
        Some("Visible Male"),
    ),
];

fn check(v: &Volume, x: &Expect) {
    assert_eq!(v.dims, x.dims, "{}", x.name);
    for i in 0..3 {
        assert!(
            (v.spacing[i] - x.spacing[i]).abs() < 1e-5,
            "{}: spacing {:?}",
            x.name,
            v.spacing
        );
    }
    assert_eq!(v.info.source_type, x.ty, "{}", x.name);
    assert_eq!(v.info.value_range, x.range, "{}", x.name);
    let count: u64 = x.dims.iter().map(|&d| u64::from(d)).product();
    assert_eq!(v.voxels.len() as u64, count, "{}", x.name);
    if let Some(c) = x.credit {
        assert!(
            v.info.credits.iter().any(|s| s.contains(c)),
            "{}: credits {:?}",
            x.name,
            v.info.credits
        );
    }
    println!(
        "{}: {:?} spacing {:?} {} range {:?} ({}) credits {:?}",
        x.name,
        v.dims,
        v.spacing,
        v.info.source_type.name(),
        v.info.value_range,
        v.info.format,
        v.info.credits
    );
}

#[test]
fn real_pvm_files_match_sources_md() {
    let Some(dir) = volumes_dir() else { return };
    for x in PVMS {
        let v = formats::load(&dir.join(x.name), &LoadOptions::default()).unwrap();
        check(&v, x);
        assert!(v.info.format.starts_with("PVM3"), "{}", v.info.format);
        let v3e = x.name == "Engine.pvm";
        assert_eq!(v.info.format.contains("v3e"), v3e, "{}", v.info.format);
    }
}

#[test]
fn dds_streams_decode_to_the_sizes_in_sources_md() {
    let Some(dir) = volumes_dir() else { return };
    for (name, bytes) in [
        ("Daisy.pvm", 5806263),
        ("Orange.pvm", 4195163),
        ("Engine.pvm", 16777357),
    ] {
        let path = dir.join(name);
        let file = std::fs::read(&path).unwrap();
        assert_eq!(dds::decode(&path, &file).unwrap().len(), bytes, "{name}");
    }
}

#[test]
fn real_raw_and_atlas_files_load() {
    let Some(dir) = volumes_dir() else { return };
    let none = LoadOptions::default();
    let nucleon = e("nucleon.dat", [41; 3], [1.0; 3], U8, (0.0, 249.0), None);
    check(
        &formats::load(&dir.join("nucleon.dat"), &none).unwrap(),
        &nucleon,
    );
    // The .raw alone finds its .dat beside it.
    let raw = formats::load(&dir.join("nucleon.raw"), &none).unwrap();
    assert_eq!(raw.dims, [41; 3]);
    assert!(raw.info.format.contains("QVis"), "{}", raw.info.format);

    let aneurism = dir.join("aneurism.raw.gz");
    let given = LoadOptions {
        dims: Some([256; 3]),
        source_type: Some(SourceType::U8),
        ..LoadOptions::default()
    };
    let a = formats::load(&aneurism, &given).unwrap();
    let expect = e(
        "aneurism.raw.gz",
        [256; 3],
        [1.0; 3],
        U8,
        a.info.value_range,
        None,
    );
    check(&a, &expect);
    let nonzero = match &a.voxels {
        Voxels::U8(v) => v.iter().filter(|&&x| x != 0).count(),
        Voxels::U16(_) => panic!("8-bit expected"),
    };
    // SOURCES.md: about 1 % of voxels are non-zero.
    assert!((50_000..500_000).contains(&nonzero), "{nonzero}");
    // Without dims the cube rule finds the same volume.
    let cubed = formats::load(&aneurism, &none).unwrap();
    assert_eq!(cubed.dims, [256; 3]);
    assert_eq!(cubed.voxels, a.voxels);

    // SOURCES.md: tiles 0-177 hold the 178 slices, but slices 176 and 177 are blank, so the
    // trailing-zero rule alone would find 176; the table of known atlases (by SHA-256) gives
    // the published 178, and the slice count option still wins.
    let full = formats::load(&dir.join("teapot_16_16.png"), &none).unwrap();
    let t = e(
        "teapot_16_16.png",
        [256, 256, 178],
        [1.0; 3],
        U8,
        full.info.value_range,
        None,
    );
    check(&full, &t);
    let slices = LoadOptions {
        atlas_slices: Some(176),
        ..LoadOptions::default()
    };
    let cut = formats::load(&dir.join("teapot_16_16.png"), &slices).unwrap();
    assert_eq!(cut.dims, [256, 256, 176]);
    let plane = 256 * 256;
    assert!((175 * plane..176 * plane).any(|i| full.voxels.normalized(i) > 0.0));
    assert!((176 * plane..178 * plane).all(|i| full.voxels.normalized(i) == 0.0));
    let brain = formats::load(&dir.join("brain_16_16.png"), &none).unwrap();
    let b = e(
        "brain_16_16.png",
        [256, 256, 198],
        [1.0; 3],
        U8,
        brain.info.value_range,
        None,
    );
    check(&brain, &b);
    assert!(brain.info.format.contains("alpha"), "{}", brain.info.format);
    // Tiles 0..32 of the brain are empty and kept.
    assert!((0..256 * 256 * 32).all(|i| brain.voxels.normalized(i) == 0.0));

    for (name, n) in [("blueNoise.png", 128), ("BlueNoise470.png", 470)] {
        let v = formats::load(&dir.join(name), &none).unwrap();
        check(&v, &e(name, [n, n, 1], [1.0; 3], U8, (0.0, 255.0), None));
    }
    let noise = formats::load(&dir.join("blueNoise.png"), &none).unwrap();
    let Voxels::U8(v) = &noise.voxels else {
        panic!()
    };
    let mut histogram = [0u32; 256];
    v.iter().for_each(|&x| histogram[x as usize] += 1);
    assert!(histogram.iter().all(|&c| c == 64), "each value 64 times");
}

/// A small test volume with distinct, non-trivial voxels.
fn test_volume(sixteen: bool) -> Volume {
    let dims = [7, 5, 3];
    let n = 7 * 5 * 3;
    let voxels = if sixteen {
        Voxels::U16((0..n).map(|i| (i * 977 % 65536) as u16 ^ 0x8001).collect())
    } else {
        Voxels::U8((0..n).map(|i| (i * 37 % 256) as u8).collect())
    };
    let info = SourceInfo {
        format: "test".into(),
        source_type: if sixteen { SourceType::U16 } else { U8 },
        value_range: (0.0, 0.0),
        credits: Vec::new(),
    };
    Volume::new("test", dims, [0.5, 1.25, 3.0], voxels, info).unwrap()
}

#[test]
fn writers_round_trip_bit_exact() {
    let dir = temp_dir("roundtrip");
    for sixteen in [false, true] {
        let v = test_volume(sixteen);
        for ext in ["nrrd", "nhdr", "raw", "nii", "nii.gz", "mha", "mhd"] {
            for endian in [Endian::Little, Endian::Big] {
                let path = dir.join(format!("v{}_{endian:?}.{ext}", u8::from(sixteen)));
                formats::save_with(&v, &path, endian).unwrap();
                let options = LoadOptions {
                    endian: (ext == "raw").then_some(endian),
                    ..LoadOptions::default()
                };
                let back = formats::load(&path, &options)
                    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                assert_eq!(back.dims, v.dims, "{}", path.display());
                assert_eq!(back.spacing, v.spacing, "{}", path.display());
                assert_eq!(back.voxels, v.voxels, "{}", path.display());
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Values of every type, the bytes that store them, and the voxels they must load as.
fn typed_samples(ty: SourceType, endian: Endian) -> (Vec<u8>, Voxels, (f64, f64)) {
    let values: Vec<f64> = (0..24).map(|i| f64::from((i * 53) % 97) - 40.0).collect();
    let values: Vec<f64> = match ty {
        SourceType::U8 | SourceType::U16 | SourceType::U32 => {
            values.iter().map(|v| v + 40.0).collect()
        }
        SourceType::F32 | SourceType::F64 => values.iter().map(|v| v * 0.25).collect(),
        _ => values,
    };
    let mut bytes = Vec::new();
    for &v in &values {
        let le: Vec<u8> = match ty {
            SourceType::U8 => vec![v as u8],
            SourceType::I8 => vec![v as i8 as u8],
            SourceType::U16 => (v as u16).to_le_bytes().to_vec(),
            SourceType::I16 => (v as i16).to_le_bytes().to_vec(),
            SourceType::U32 => (v as u32).to_le_bytes().to_vec(),
            SourceType::I32 => (v as i32).to_le_bytes().to_vec(),
            SourceType::F32 => (v as f32).to_le_bytes().to_vec(),
            SourceType::F64 => v.to_le_bytes().to_vec(),
        };
        match endian {
            Endian::Little => bytes.extend(le),
            Endian::Big => bytes.extend(le.into_iter().rev()),
        }
    }
    let lo = values.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = values.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let voxels = match ty {
        SourceType::U8 => Voxels::U8(values.iter().map(|&v| v as u8).collect()),
        SourceType::U16 => Voxels::U16(values.iter().map(|&v| v as u16).collect()),
        _ => Voxels::U16(
            values
                .iter()
                .map(|&v| (65535.0 * (v - lo) / (hi - lo)).round() as u16)
                .collect(),
        ),
    };
    (bytes, voxels, (lo, hi))
}

const TYPES: [SourceType; 8] = [
    SourceType::U8,
    SourceType::I8,
    SourceType::U16,
    SourceType::I16,
    SourceType::U32,
    SourceType::I32,
    SourceType::F32,
    SourceType::F64,
];

/// A NIfTI-1 header for a 4x3x2 volume of `ty` with the given scaling.
fn nifti_header(ty: SourceType, endian: Endian, slope: f32, inter: f32) -> Vec<u8> {
    let code: i16 = match ty {
        SourceType::U8 => 2,
        SourceType::I16 => 4,
        SourceType::I32 => 8,
        SourceType::F32 => 16,
        SourceType::F64 => 64,
        SourceType::I8 => 256,
        SourceType::U16 => 512,
        SourceType::U32 => 768,
    };
    let mut h = vec![0u8; 352];
    let mut put = |at: usize, le: Vec<u8>| {
        let b: Vec<u8> = if endian == Endian::Big {
            le.into_iter().rev().collect()
        } else {
            le
        };
        h[at..at + b.len()].copy_from_slice(&b);
    };
    put(0, 348i32.to_le_bytes().to_vec());
    for (i, d) in [3i16, 4, 3, 2, 1, 1, 1, 1].into_iter().enumerate() {
        put(40 + 2 * i, d.to_le_bytes().to_vec());
    }
    put(70, code.to_le_bytes().to_vec());
    put(72, (ty.size() as i16 * 8).to_le_bytes().to_vec());
    for (i, p) in [1.0f32, 0.5, 2.0, 4.0].into_iter().enumerate() {
        put(76 + 4 * i, p.to_le_bytes().to_vec());
    }
    put(108, 352f32.to_le_bytes().to_vec());
    put(112, slope.to_le_bytes().to_vec());
    put(116, inter.to_le_bytes().to_vec());
    h[344..348].copy_from_slice(b"n+1\0");
    h
}

#[test]
fn every_type_and_byte_order_reads_in_every_format() {
    let dir = temp_dir("types");
    for ty in TYPES {
        for endian in [Endian::Little, Endian::Big] {
            let (bytes, voxels, range) = typed_samples(ty, endian);
            let tag = format!("{}_{endian:?}", ty.name());
            let e_name = if endian == Endian::Big {
                "big"
            } else {
                "little"
            };
            let msb = if endian == Endian::Big {
                "True"
            } else {
                "False"
            };
            let met = match ty {
                SourceType::U8 => "MET_UCHAR",
                SourceType::I8 => "MET_CHAR",
                SourceType::U16 => "MET_USHORT",
                SourceType::I16 => "MET_SHORT",
                SourceType::U32 => "MET_UINT",
                SourceType::I32 => "MET_INT",
                SourceType::F32 => "MET_FLOAT",
                SourceType::F64 => "MET_DOUBLE",
            };
            let mut files = Vec::new();
            let mut nrrd = format!(
                "NRRD0004\ntype: {}\ndimension: 3\nsizes: 4 3 2\nspacings: 0.5 2 4\n\
                 endian: {e_name}\nencoding: raw\n\n",
                ty.name()
            )
            .into_bytes();
            nrrd.extend(&bytes);
            files.push((
                dir.join(format!("{tag}.nrrd")),
                nrrd,
                LoadOptions::default(),
            ));
            let mut mha = format!(
                "ObjectType = Image\nNDims = 3\nDimSize = 4 3 2\nElementSpacing = 0.5 2 4\n\
                 BinaryDataByteOrderMSB = {msb}\nElementType = {met}\nElementDataFile = LOCAL\n"
            )
            .into_bytes();
            mha.extend(&bytes);
            files.push((dir.join(format!("{tag}.mha")), mha, LoadOptions::default()));
            let mut nii = nifti_header(ty, endian, 0.0, 0.0);
            nii.extend(&bytes);
            files.push((dir.join(format!("{tag}.nii")), nii, LoadOptions::default()));
            let raw_options = LoadOptions {
                endian: Some(endian),
                spacing: Some([0.5, 2.0, 4.0]),
                ..LoadOptions::default()
            };
            let named = dir.join(format!(
                "t{}_4x3x2_{}.raw",
                u8::from(endian == Endian::Big),
                ty.name()
            ));
            files.push((named, bytes.clone(), raw_options.clone()));
            for (path, content, options) in files {
                std::fs::write(&path, content).unwrap();
                let v = formats::load(&path, &options)
                    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                let what = path.display().to_string();
                assert_eq!(v.dims, [4, 3, 2], "{what}");
                assert_eq!(v.spacing, [0.5, 2.0, 4.0], "{what}");
                assert_eq!(v.info.source_type, ty, "{what}");
                assert_eq!(v.info.value_range, range, "{what}");
                assert_eq!(v.voxels, voxels, "{what}");
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn nifti_scaling_applies_to_the_range() {
    let dir = temp_dir("scl");
    let (bytes, voxels, (lo, hi)) = typed_samples(SourceType::I16, Endian::Little);
    let mut nii = nifti_header(SourceType::I16, Endian::Little, 2.0, -1.0);
    nii.extend(&bytes);
    let path = dir.join("scaled.nii");
    std::fs::write(&path, nii).unwrap();
    let v = formats::load(&path, &LoadOptions::default()).unwrap();
    assert_eq!(v.info.value_range, (lo * 2.0 - 1.0, hi * 2.0 - 1.0));
    assert_eq!(v.voxels, voxels, "a positive slope keeps the mapping");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn downsample_box_filters_with_ceil_dims() {
    let dir = temp_dir("down");
    let v = test_volume(false);
    let path = dir.join("d.nrrd");
    formats::save(&v, &path).unwrap();
    let options = LoadOptions {
        downsample: 2,
        ..LoadOptions::default()
    };
    let d = formats::load(&path, &options).unwrap();
    assert_eq!(d.dims, [4, 3, 2]);
    assert_eq!(d.spacing, [1.0, 2.5, 6.0]);
    // Block (0,0,0) averages voxels x 0..2, y 0..2, z 0..2 of the 7x5x3 grid.
    let mut sum = 0u32;
    for z in 0..2 {
        for y in 0..2 {
            for x in 0..2 {
                sum += (v.at(x, y, z) * 255.0).round() as u32;
            }
        }
    }
    assert_eq!((d.at(0, 0, 0) * 255.0).round() as u32, (sum + 4) / 8);
    // The last block in x holds only voxel 6.
    assert_eq!(d.at(3, 2, 1), v.at(6, 4, 2));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Loads `path`, expecting an error; returns its message.
fn load_err(path: &Path, options: &LoadOptions) -> String {
    match formats::load(path, options) {
        Ok(v) => panic!(
            "{} loaded as {:?}, expected an error",
            path.display(),
            v.dims
        ),
        Err(e) => e.to_string(),
    }
}

/// A small DDS-compressed PVM3 file (8x8x8, 8-bit) made here.
pub fn small_pvm() -> Vec<u8> {
    let mut payload = b"PVM3\n8 8 8\n1 1 2\n1\n".to_vec();
    payload.extend((0..512u32).map(|i| ((i % 8) * 20 + (i / 64) * 3) as u8));
    payload.extend(b"tiny\0vkvol tests\0\0\0");
    dds::encode(&payload, 1, 8, false).unwrap()
}

/// A 64x64 RGBA atlas of 4x4 tiles (16x16x12 data, 4 trailing empty tiles).
fn small_atlas_png() -> Vec<u8> {
    let img = image::RgbaImage::from_fn(64, 64, |x, y| {
        let tile = (y / 16) * 4 + x / 16;
        let v = if tile < 12 {
            ((x * 3 + y * 5 + tile) % 251 + 1) as u8
        } else {
            0
        };
        image::Rgba([v, v, v, 255])
    });
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

#[test]
fn small_generated_pvm_and_atlas_load() {
    let dir = temp_dir("small");
    let pvm = dir.join("small.pvm");
    std::fs::write(&pvm, small_pvm()).unwrap();
    let v = formats::load(&pvm, &LoadOptions::default()).unwrap();
    assert_eq!((v.dims, v.spacing), ([8; 3], [1.0, 1.0, 2.0]));
    assert_eq!(v.info.credits, vec!["tiny", "vkvol tests"]);
    let atlas = dir.join("small_4_4.png");
    std::fs::write(&atlas, small_atlas_png()).unwrap();
    let v = formats::load(&atlas, &LoadOptions::default()).unwrap();
    assert_eq!(v.dims, [16, 16, 12]);
    // No flip: voxel (x, y, z) is pixel (x, y) of tile z, counted from the top-left.
    assert_eq!(
        v.at(3, 2, 5),
        f64::from((16 + 3) * 3 + (16 + 2) * 5 + 5) % 251.0 / 255.0 + 1.0 / 255.0
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn truncated_files_are_errors_at_every_offset() {
    let dir = temp_dir("trunc");
    let v = test_volume(true);
    let mut cases: Vec<(PathBuf, Vec<u8>, LoadOptions)> = Vec::new();
    for ext in ["nrrd", "nii", "nii.gz", "mha", "raw"] {
        let path = dir.join(format!("whole.{ext}"));
        formats::save(&v, &path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        cases.push((
            dir.join(format!("cut.{ext}")),
            bytes,
            LoadOptions::default(),
        ));
        if ext == "raw" {
            // The cut raw file needs its .dat beside it.
            let dat = std::fs::read_to_string(dir.join("whole.dat")).unwrap();
            std::fs::write(dir.join("cut.dat"), dat.replace("whole.raw", "cut.raw")).unwrap();
        }
    }
    cases.push((dir.join("cut.pvm"), small_pvm(), LoadOptions::default()));
    cases.push((
        dir.join("cut_4_4.png"),
        small_atlas_png(),
        LoadOptions::default(),
    ));
    for (path, bytes, options) in &cases {
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        // The PVM's last bytes hold only its credit strings: cut within the first 80 %.
        let usable = if name.ends_with(".pvm") {
            bytes.len() * 4 / 5
        } else {
            bytes.len()
        };
        for k in 0..50 {
            let cut = usable * k / 50;
            std::fs::write(path, &bytes[..cut]).unwrap();
            let msg = load_err(path, options);
            assert!(msg.contains(&name), "{name} cut at {cut}: {msg}");
            let named = [
                "truncated",
                "corrupt",
                "not ",
                "no ",
                "bad PNG",
                "empty",
                "cannot",
                "unknown",
            ];
            assert!(
                named.iter().any(|w| msg.contains(w)),
                "{name} cut at {cut}: {msg}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn lying_headers_are_errors_naming_the_problem() {
    let dir = temp_dir("lies");
    let none = LoadOptions::default();
    let write = |name: &str, bytes: &[u8]| {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    };
    let nrrd = |sizes: &str| {
        format!("NRRD0004\ntype: uint8\ndimension: 3\nsizes: {sizes}\nencoding: raw\n\n0123456789")
    };
    let cases: Vec<(PathBuf, &str)> = vec![
        (write("more.nrrd", nrrd("100 100 100").as_bytes()), "truncated"),
        (write("overflow.nrrd", nrrd("4294967295 4294967295 4294967295").as_bytes()), "more than the limit"),
        (write("big.nrrd", nrrd("65536 65536 65536").as_bytes()), "more than the limit"),
        (write("zero.nrrd", nrrd("0 4 4").as_bytes()), "contain a zero"),
        (write("enc.nrrd", b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 1 1 1\nencoding: bzip2\n\nx"), "bzip2"),
        (write("pvm.pvm", b"PVM3\n4294967295 4294967295 4294967295\n1 1 1\n1\nxx"), "more than the limit"),
        (write("pvm0.pvm", b"PVM2\n0 1 1\n1 1 1\n1\nxx"), "contain a zero"),
        (write("rgb.pvm", b"PVM2\n1 1 1\n1 1 1\n3\nxxx"), "3 bytes per voxel"),
        (write("scale.pvm", b"PVM2\n1 1 1\n1 -1 1\n1\nx"), "scale"),
        (write("v3x.pvm", b"DDS v3x\n\x00\x00\x00\x00"), "unknown DDS version"),
        (write("mha.mha", b"NDims = 3\nDimSize = 9 9 9\nElementType = MET_UCHAR\nElementDataFile = LOCAL\nabc"), "truncated"),
        (write("mha2.mha", b"NDims = 3\nDimSize = 9 9 9\nElementType = MET_UCHAR\n"), "ElementDataFile"),
        (write("mha3.mha", b"NDims = 3\nDimSize = 9 9\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n"), "DimSize"),
        (write("junk.raw", &[1u8; 1001]), "cannot tell the dimensions"),
        (write("rawname_10x10x10_uint16.raw", &[1u8; 1000]), "truncated"),
        (write("huge.nii", &{
            let mut h = vec![0u8; 352];
            h[..4].copy_from_slice(&348i32.to_le_bytes());
            for (i, d) in [3i16, 30000, 30000, 30000].into_iter().enumerate() {
                h[40 + 2 * i..42 + 2 * i].copy_from_slice(&d.to_le_bytes());
            }
            h[70..72].copy_from_slice(&2i16.to_le_bytes());
            h[108..112].copy_from_slice(&352f32.to_le_bytes());
            h[344..348].copy_from_slice(b"n+1\0");
            h
        }), "more than the limit"),
    ];
    for (path, want) in cases {
        let msg = load_err(&path, &none);
        assert!(
            msg.contains(want),
            "{}: `{msg}` lacks `{want}`",
            path.display()
        );
        assert!(
            msg.contains(&*path.file_name().unwrap().to_string_lossy()),
            "{msg}"
        );
    }

    // Corrupt gzip: flip bytes in the middle of a gzipped raw volume.
    let v = test_volume(false);
    let raw = dir.join("c.raw");
    formats::save(&v, &raw).unwrap();
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    std::io::Write::write_all(&mut gz, &std::fs::read(&raw).unwrap()).unwrap();
    let mut gz = gz.finish().unwrap();
    let mid = gz.len() / 2;
    gz[mid..mid + 4].iter_mut().for_each(|b| *b ^= 0x5a);
    let options = LoadOptions {
        dims: Some(v.dims),
        ..LoadOptions::default()
    };
    let msg = load_err(&write("corrupt.raw.gz", &gz), &options);
    assert!(msg.contains("gzip"), "{msg}");

    // An atlas whose size is not a multiple of its tile grid.
    let img = image::GrayImage::from_pixel(100, 100, image::Luma([7]));
    let png = dir.join("odd_16_16.png");
    img.save(&png).unwrap();
    let msg = load_err(&png, &none);
    assert!(
        msg.contains("not a multiple of the 16x16 tile grid"),
        "{msg}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
