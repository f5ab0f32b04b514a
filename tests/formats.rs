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
