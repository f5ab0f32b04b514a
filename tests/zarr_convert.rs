//! `vkvol convert SCENE out.ome.zarr`: a scene's synthetic field streams into OME-Zarr, and
//! every level-0 voxel reads back equal to the field's own, through whole chunks (decoded in
//! place), chunks cut by the level's edge (re-cut) and a codec that does not decode in place.

use std::path::PathBuf;

use vkvol::volume::Voxels;
use vkvol::volume::bricks::{BrickSource, Region};
use vkvol::volume::sources::FieldSource;
use vkvol::volume::synthetic::FieldKind;
use vkvol::volume::zarr::{self, Pick};

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vkvol-zarr-convert-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn read(source: &dyn BrickSource, origin: [i64; 3], size: [u32; 3]) -> Voxels {
    let mut out = Voxels::U8(vec![]);
    let region = Region {
        level: 0,
        origin,
        size,
    };
    source.read_region(&region, &mut out).unwrap();
    out
}

#[test]
fn a_scene_with_a_synthetic_field_converts_voxel_for_voxel() {
    let exe = env!("CARGO_BIN_EXE_vkvol");
    let dir = temp_dir("scene");
    let scene = dir.join("ml.json");
    std::fs::write(
        &scene,
        r#"{"volume": {"synthetic": {"kind": "marschner_lobb", "n": 40}}}"#,
    )
    .unwrap();
    let field = FieldSource::new(FieldKind::MarschnerLobb, [40; 3], [1.0; 3]).unwrap();
    let whole = read(&field, [0; 3], [40; 3]);
    assert!(matches!(&whole, Voxels::U16(v) if v.iter().any(|&x| x != v[0])));
    let cases: [(&str, &[&str]); 3] = [
        ("sharded", &["--chunks", "16", "--shard", "32"]),
        ("unsharded", &["--chunks", "16", "--shard", "0"]),
        ("gzip", &["--chunks", "16", "--codec", "gzip"]),
    ];
    for (name, flags) in cases {
        let out = dir.join(format!("{name}.ome.zarr"));
        let o = std::process::Command::new(exe)
            .args(["convert", scene.to_str().unwrap(), out.to_str().unwrap()])
            .args(flags)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(stdout.contains("40x40x40 16-bit voxels"), "{stdout}");
        let source = zarr::open(&out.display().to_string(), &Pick::default()).unwrap();
        assert_eq!(source.levels()[0], [40; 3]);
        // Whole: 16³ chunks, the last along each axis cut to 8 by the level's edge.
        assert_eq!(read(&source, [0; 3], [40; 3]), whole, "{name}");
        // One whole chunk alone (the in-place path), and a box across chunk edges with a
        // clamped apron.
        assert_eq!(
            read(&source, [16, 0, 16], [16; 3]),
            read(&field, [16, 0, 16], [16; 3]),
            "{name}"
        );
        assert_eq!(
            read(&source, [-1, 15, 30], [18, 18, 12]),
            read(&field, [-1, 15, 30], [18, 18, 12]),
            "{name}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
