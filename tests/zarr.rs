//! OME-Zarr: fixtures from an independent writer (ome-zarr-py, `tests/zarr_fixtures.py`, in
//! the venv `.ci/run` makes at `target/zarr-venv`) read voxel for voxel; vkvol's own output
//! read back by ome-zarr-py to the same arrays; bad files, each a one-line error naming the
//! file and the key. The fixture tests skip, saying so, without the venv.

use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use vkvol::volume::bricks::{BrickSource, MemoryPyramid, MemorySource, Region};
use vkvol::volume::formats::{self, LoadOptions};
use vkvol::volume::zarr::blosc::{self, Shuffle};
use vkvol::volume::zarr::{self, Pick, metadata::Compressor, writer};
use vkvol::volume::{SourceInfo, SourceType, Volume, Voxels, stats};

fn temp_dir(tag: &str) -> PathBuf {
    use std::sync::atomic::{AtomicU32, Ordering};
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("vkvol-zarr-{}-{tag}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The venv's python, or `None` with a message.
fn python() -> Option<PathBuf> {
    let p = std::env::var_os("VKVOL_ZARR_PYTHON").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join("target/zarr-venv/bin/python"),
        PathBuf::from,
    );
    if p.is_file() {
        Some(p)
    } else {
        println!(
            "skipping: no ome-zarr-py venv at {} (.ci/run makes it; or set VKVOL_ZARR_PYTHON)",
            p.display()
        );
        None
    }
}

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/zarr_fixtures.py")
}

/// The fixtures folder (made once per test process) and its manifest.
fn fixtures() -> Option<&'static (PathBuf, serde_json::Value)> {
    static DIR: OnceLock<Option<(PathBuf, serde_json::Value)>> = OnceLock::new();
    DIR.get_or_init(|| {
        let py = python()?;
        let dir = temp_dir("fixtures");
        let out = std::process::Command::new(py)
            .arg(script())
            .arg("make")
            .arg(&dir)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "fixture script failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let manifest = std::fs::read(dir.join("manifest.json")).unwrap();
        Some((dir, serde_json::from_slice(&manifest).unwrap()))
    })
    .as_ref()
}

fn raw_values(bytes: &[u8], dtype: &str) -> Vec<f64> {
    match dtype {
        "uint8" => bytes.iter().map(|&b| f64::from(b)).collect(),
        "uint16" => bytes
            .chunks_exact(2)
            .map(|c| f64::from(u16::from_le_bytes([c[0], c[1]])))
            .collect(),
        "int16" => bytes
            .chunks_exact(2)
            .map(|c| f64::from(i16::from_le_bytes([c[0], c[1]])))
            .collect(),
        "uint32" => bytes
            .chunks_exact(4)
            .map(|c| f64::from(u32::from_le_bytes([c[0], c[1], c[2], c[3]])))
            .collect(),
        "float32" => bytes
            .chunks_exact(4)
            .map(|c| f64::from(f32::from_le_bytes([c[0], c[1], c[2], c[3]])))
            .collect(),
        other => panic!("dtype {other}"),
    }
}

fn pick_of(f: &serde_json::Value) -> Pick {
    Pick {
        series: f["series"].as_str().map(String::from),
        t: f["t"].as_u64().map(|v| v as u32),
        c: f["c"].as_u64().map(|v| v as u32),
        array: None,
    }
}

fn whole(level: u32, dims: [u32; 3]) -> Region {
    Region {
        level,
        origin: [0; 3],
        size: dims,
    }
}

#[test]
fn every_fixture_reads_voxel_for_voxel() {
    let Some((dir, manifest)) = fixtures() else {
        return;
    };
    let list = manifest["fixtures"].as_array().unwrap();
    assert_eq!(list.len(), 7);
    for f in list {
        let name = f["name"].as_str().unwrap();
        let path = dir.join(f["path"].as_str().unwrap());
        let source = zarr::open(&path.display().to_string(), &pick_of(f))
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        let levels = f["levels"].as_array().unwrap();
        assert_eq!(source.levels().len(), levels.len(), "{name}");
        for (l, level) in levels.iter().enumerate() {
            let dims: Vec<u32> = level["dims"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_u64().unwrap() as u32)
                .collect();
            let dims = [dims[0], dims[1], dims[2]];
            assert_eq!(source.levels()[l], dims, "{name} level {l}");
            let raw = std::fs::read(dir.join(level["raw"].as_str().unwrap())).unwrap();
            let want = raw_values(&raw, level["dtype"].as_str().unwrap());
            let got = source
                .read_values(l as u32, [0; 3], dims.map(u64::from))
                .unwrap_or_else(|e| panic!("{name} level {l}: {e}"));
            assert_eq!(got.len(), want.len(), "{name} level {l}");
            let bad = got.iter().zip(&want).position(|(a, b)| a != b);
            assert!(
                bad.is_none(),
                "{name} level {l}: first difference at {bad:?}"
            );
            // The paged read (cache, mapping) agrees with the file values.
            let mut voxels = Voxels::U8(vec![]);
            source
                .read_region(&whole(l as u32, dims), &mut voxels)
                .unwrap();
            let (lo, hi) = source.info().value_range;
            for (i, w) in want.iter().enumerate() {
                let expect = match source.info().source_type {
                    SourceType::U8 | SourceType::U16 => *w,
                    _ => ((w - lo) / (hi - lo) * 65535.0).round().clamp(0.0, 65535.0),
                };
                let v = match &voxels {
                    Voxels::U8(v) => f64::from(v[i]),
                    Voxels::U16(v) => f64::from(v[i]),
                };
                assert_eq!(v, expect, "{name} level {l} voxel {i}");
            }
        }
        // Every command's loader opens the same folder as an ordinary volume.
        let options = LoadOptions {
            series: f["series"].as_str().map(String::from),
            t: f["t"].as_u64().map(|v| v as u32),
            c: f["c"].as_u64().map(|v| v as u32),
            ..LoadOptions::default()
        };
        assert_eq!(
            formats::sniff_format(&path),
            formats::Format::Zarr,
            "{name}"
        );
        let volume = formats::load(&path, &options).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(volume.dims, source.levels()[0], "{name}");
        println!("{name}: {} levels, {}", levels.len(), source.info().format);
    }
}

#[test]
fn omero_channels_and_a_path_to_one_array() {
    let Some((dir, _)) = fixtures() else {
        return;
    };
    let image = dir.join("v04_blosc_lz4_czyx.ome.zarr");
    let source = zarr::open(&image.display().to_string(), &Pick::default()).unwrap();
    let c = &source.image.channels[0];
    assert_eq!(
        (c.label.as_deref(), c.color.as_deref(), c.window),
        (Some("dapi"), Some("0000FF"), Some((100.0, 2000.0)))
    );
    let lines = zarr::info_lines(&source).join("\n");
    assert!(
        lines.contains("channel 0: dapi colour 0000FF window 100 .. 2000"),
        "{lines}"
    );
    let v5 = dir.join("v05_zstd_tczyx.ome.zarr");
    let source = zarr::open(&v5.display().to_string(), &Pick::default()).unwrap();
    assert_eq!(source.image.channels.len(), 3);
    assert_eq!(source.image.channels[2].window, Some((2.0, 202.0)));
    let array = dir.join("v04_blosc_lz4_czyx.ome.zarr/s1");
    let source = zarr::open(&array.display().to_string(), &Pick::default()).unwrap();
    assert_eq!(source.levels(), &[[15, 12, 10], [8, 6, 5]]);
}

#[test]
fn several_series_need_a_pick_and_t_out_of_range_is_named() {
    let Some((dir, _)) = fixtures() else {
        return;
    };
    let b2r = dir.join("b2r.ome.zarr").display().to_string();
    let e = zarr::open(&b2r, &Pick::default())
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("2 bioformats2raw series") && e.contains("--series"),
        "{e}"
    );
    let e = zarr::open(
        &b2r,
        &Pick {
            series: Some("3".into()),
            ..Pick::default()
        },
    )
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("no series `3`"), "{e}");
    let tczyx = dir.join("v05_zstd_tczyx.ome.zarr").display().to_string();
    let e = zarr::open(
        &tczyx,
        &Pick {
            t: Some(2),
            ..Pick::default()
        },
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        e.contains("zarr.json") && e.contains("`volume.load.t` 2 is out of range"),
        "{e}"
    );
}

/// A small u16 volume with structure on every axis (odd sides, so levels round up).
pub fn test_volume(dims: [u32; 3]) -> Volume {
    let n = dims.iter().product::<u32>();
    let voxels: Vec<u16> = (0..n)
        .map(|i| ((i * 2654435761u32) >> 20) as u16 ^ (i as u16))
        .collect();
    let info = SourceInfo {
        format: "test".into(),
        source_type: SourceType::U16,
        value_range: (0.0, 65535.0),
        credits: vec![],
    };
    Volume::new("test", dims, [1.0, 1.5, 2.0], Voxels::U16(voxels), info).unwrap()
}

fn write(volume: &Volume, out: &Path, options: &writer::WriteOptions) {
    let source = MemorySource::new("test", Arc::new(volume.clone()));
    writer::write(&source, out, options, &mut |_| {}).unwrap();
}

/// 16³ chunks (in 32³ shards for v3) of Blosc `cname` with `shuffle`.
fn blosc_options(zarr: u8, cname: &str, shuffle: Shuffle) -> writer::WriteOptions {
    writer::WriteOptions {
        zarr,
        chunk: 16,
        shard: (zarr == 3).then_some(32),
        codec: Some(Compressor::Blosc(blosc::Settings {
            cname: cname.into(),
            clevel: 5,
            shuffle,
        })),
        ..Default::default()
    }
}

#[test]
fn vkvol_output_reads_back_in_vkvol_and_in_ome_zarr_py() {
    let volume = test_volume([70, 45, 38]);
    let pyramid = MemoryPyramid::new("test", Arc::new(volume.clone()));
    let dir = temp_dir("out");
    let cases = [
        (
            "sharded.ome.zarr",
            writer::WriteOptions {
                chunk: 16,
                shard: Some(32),
                ..Default::default()
            },
        ),
        (
            "unsharded.ome.zarr",
            writer::WriteOptions {
                chunk: 16,
                shard: None,
                ..Default::default()
            },
        ),
        (
            "v2.ome.zarr",
            writer::WriteOptions {
                zarr: 2,
                chunk: 16,
                shard: None,
                codec: Some(Compressor::Gzip(3)),
                ..Default::default()
            },
        ),
        ("blosc_lz4.ome.zarr", blosc_options(3, "lz4", Shuffle::Byte)),
        (
            "v2_blosc_zstd.ome.zarr",
            blosc_options(2, "zstd", Shuffle::Bit),
        ),
    ];
    for (name, options) in cases {
        let out = dir.join(name);
        write(&volume, &out, &options);
        let source = zarr::open(&out.display().to_string(), &Pick::default()).unwrap();
        assert_eq!(source.levels(), pyramid.levels(), "{name}");
        let mut expected = Vec::new();
        for (l, &dims) in pyramid.levels().iter().enumerate() {
            let mut want = Voxels::U8(vec![]);
            pyramid
                .read_region(&whole(l as u32, dims), &mut want)
                .unwrap();
            let mut got = Voxels::U8(vec![]);
            source
                .read_region(&whole(l as u32, dims), &mut got)
                .unwrap();
            assert_eq!(got, want, "{name} level {l}");
            expected.push((dims, stats::hex(&stats::sha256(&want))));
        }
        let Some(py) = python() else {
            continue;
        };
        let run = std::process::Command::new(py)
            .arg(script())
            .arg("check")
            .arg(&out)
            .output()
            .unwrap();
        assert!(
            run.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&run.stderr)
        );
        let report: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
        let levels = report["levels"].as_array().unwrap();
        assert_eq!(levels.len(), expected.len(), "{name}");
        for (l, (level, (dims, sha))) in levels.iter().zip(&expected).enumerate() {
            let shape: Vec<u64> = level["shape"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_u64().unwrap())
                .collect();
            assert_eq!(
                shape,
                vec![u64::from(dims[2]), u64::from(dims[1]), u64::from(dims[0])],
                "{name} {l}"
            );
            assert_eq!(level["dtype"], "uint16");
            assert_eq!(level["sha256"].as_str().unwrap(), sha, "{name} level {l}");
        }
        println!("{name}: {} levels read back by ome-zarr-py", levels.len());
    }
}

/// Writes `files` (key, bytes) under a fresh folder.
fn store(tag: &str, files: &[(&str, Vec<u8>)]) -> PathBuf {
    let dir = temp_dir(tag).join("x.ome.zarr");
    for (key, bytes) in files {
        let p = dir.join(key);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, bytes).unwrap();
    }
    dir
}

fn attrs(axes: &str, paths: &[&str]) -> Vec<u8> {
    let datasets: Vec<String> = paths
        .iter()
        .map(|p| format!(r#"{{"path": "{p}"}}"#))
        .collect();
    format!(
        r#"{{"multiscales": [{{"version": "0.4", "axes": {axes}, "datasets": [{}]}}]}}"#,
        datasets.join(",")
    )
    .into_bytes()
}

fn zarray(shape: &[u32], chunks: &[u32], dtype: &str, compressor: &str) -> Vec<u8> {
    format!(
        r#"{{"zarr_format": 2, "shape": {shape:?}, "chunks": {chunks:?}, "dtype": "{dtype}",
           "compressor": {compressor}, "fill_value": 0, "order": "C", "filters": null}}"#
    )
    .into_bytes()
}

const ZYX: &str = r#"[{"name": "z", "type": "space"}, {"name": "y", "type": "space"}, {"name": "x", "type": "space"}]"#;

fn open_error(path: &Path, pick: &Pick) -> String {
    match zarr::open(&path.display().to_string(), pick) {
        Ok(_) => panic!("{} opened", path.display()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_files_name_the_file_and_the_key() {
    let f4 = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    // No metadata at all.
    let empty = store("empty", &[("readme.txt", b"hi".to_vec())]);
    let e = open_error(&empty, &Pick::default());
    assert!(
        e.contains("x.ome.zarr") && e.contains("no zarr.json, .zattrs"),
        "{e}"
    );
    // multiscales names an array that is not there.
    let missing = store(
        "missing",
        &[
            (".zattrs", attrs(ZYX, &["0", "1"])),
            ("0/.zarray", zarray(&[2, 2, 2], &[2, 2, 2], "<u2", "null")),
        ],
    );
    let e = open_error(&missing, &Pick::default());
    assert!(
        e.contains(".zattrs")
            && e.contains("multiscales[0].datasets[1].path")
            && e.contains("names `1`"),
        "{e}"
    );
    // Levels that do not halve.
    let halving = store(
        "halving",
        &[
            (".zattrs", attrs(ZYX, &["0", "1"])),
            // x: 9 halves to 5 (ceil) or 4 (floor, as bioformats2raw writes), never 3.
            ("0/.zarray", zarray(&[8, 8, 9], &[4, 4, 4], "<u2", "null")),
            ("1/.zarray", zarray(&[4, 4, 3], &[4, 4, 4], "<u2", "null")),
        ],
    );
    let e = open_error(&halving, &Pick::default());
    assert!(
        e.contains("multiscales[0].datasets[1]") && e.contains("must halve"),
        "{e}"
    );
    // An unknown codec.
    let codec = store(
        "codec",
        &[
            (".zattrs", attrs(ZYX, &["0"])),
            (
                "0/.zarray",
                zarray(&[2, 2, 2], &[2, 2, 2], "<u2", r#"{"id": "lzma"}"#),
            ),
        ],
    );
    let e = open_error(&codec, &Pick::default());
    assert!(
        e.contains("0/.zarray")
            && e.contains("compressor.id")
            && e.contains("unknown codec `lzma`"),
        "{e}"
    );
    // A chunk of the wrong size (7 of 8 bytes for 2x2x2 u8).
    let short = store(
        "short",
        &[
            (".zattrs", attrs(ZYX, &["0"])),
            ("0/.zarray", zarray(&[2, 2, 2], &[2, 2, 2], "|u1", "null")),
            ("0/0.0.0", vec![1; 7]),
        ],
    );
    // u8 opens without a scan; the read finds the chunk.
    let e = zarr::load(&short.display().to_string(), &Pick::default())
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("0/0.0.0") && e.contains("chunk of the wrong size"),
        "{e}"
    );
    // A 5D array with t out of range.
    let tczyx = r#"[{"name": "t", "type": "time"}, {"name": "c", "type": "channel"},
        {"name": "z", "type": "space"}, {"name": "y", "type": "space"}, {"name": "x", "type": "space"}]"#;
    let five = store(
        "five",
        &[
            (".zattrs", attrs(tczyx, &["0"])),
            (
                "0/.zarray",
                zarray(&[2, 1, 2, 2, 2], &[1, 1, 2, 2, 2], "|u1", "null"),
            ),
        ],
    );
    let e = open_error(
        &five,
        &Pick {
            t: Some(2),
            ..Pick::default()
        },
    );
    assert!(
        e.contains(".zattrs") && e.contains("`volume.load.t` 2 is out of range"),
        "{e}"
    );
    assert!(
        zarr::open(
            &five.display().to_string(),
            &Pick {
                t: Some(1),
                ..Pick::default()
            }
        )
        .is_ok()
    );
    // Non-finite floats.
    let nan = store(
        "nan",
        &[
            (".zattrs", attrs(ZYX, &["0"])),
            ("0/.zarray", zarray(&[2, 2, 2], &[2, 2, 2], "<f4", "null")),
            (
                "0/0.0.0",
                f4(&[0.0, 1.0, f32::NAN, 2.0, 0.0, 0.0, 0.0, 0.0]),
            ),
        ],
    );
    let e = open_error(&nan, &Pick::default());
    assert!(
        e.contains("x.ome.zarr/0") && e.contains("non-finite value NaN"),
        "{e}"
    );
    // A missing space axis.
    let zy = r#"[{"name": "z", "type": "space"}, {"name": "y", "type": "space"}]"#;
    let flat = store(
        "flat",
        &[
            (".zattrs", attrs(zy, &["0"])),
            ("0/.zarray", zarray(&[2, 2], &[2, 2], "|u1", "null")),
        ],
    );
    let e = open_error(&flat, &Pick::default());
    assert!(
        e.contains("multiscales[0].axes") && e.contains("no space axis `x`"),
        "{e}"
    );
    // Each is one line.
    assert!(!e.contains('\n'));
}

#[test]
fn missing_chunks_read_the_fill_value() {
    let dir = store(
        "fill",
        &[
            (".zattrs", attrs(ZYX, &["0"])),
            (
                "0/.zarray",
                br#"{"zarr_format": 2, "shape": [2, 2, 4], "chunks": [2, 2, 2], "dtype": "|u1",
                   "compressor": null, "fill_value": 9, "order": "C", "filters": null}"#
                    .to_vec(),
            ),
            ("0/0.0.1", (1..=8).collect()),
        ],
    );
    let v = zarr::load(&dir.display().to_string(), &Pick::default()).unwrap();
    assert_eq!(v.dims, [4, 2, 2]);
    let Voxels::U8(data) = &v.voxels else {
        panic!("u8 stays 8-bit")
    };
    assert_eq!(&data[..8], &[9, 9, 1, 2, 9, 9, 3, 4]);
}

#[test]
fn a_raw_file_converts_with_bounded_slabs_and_levels_cap() {
    // The writer reads level 0 by slabs of the shard side: a source that refuses larger boxes
    // proves it never asks for the whole volume.
    struct Slabs(MemorySource, u32);
    impl BrickSource for Slabs {
        fn name(&self) -> &str {
            self.0.name()
        }
        fn spacing(&self) -> [f64; 3] {
            self.0.spacing()
        }
        fn precision(&self) -> vkvol::volume::bricks::Precision {
            self.0.precision()
        }
        fn levels(&self) -> &[[u32; 3]] {
            self.0.levels()
        }
        fn info(&self) -> &SourceInfo {
            self.0.info()
        }
        fn read_region(&self, region: &Region, out: &mut Voxels) -> vkvol::error::Result<()> {
            assert!(region.size[2] <= self.1, "asked for {:?}", region.size);
            self.0.read_region(region, out)
        }
    }
    let volume = test_volume([40, 36, 100]);
    let source = Slabs(MemorySource::new("t", Arc::new(volume.clone())), 16);
    let out = temp_dir("slabs").join("s.ome.zarr");
    let options = writer::WriteOptions {
        chunk: 8,
        shard: Some(16),
        levels: Some(2),
        ..Default::default()
    };
    let mut seen = Vec::new();
    writer::write(&source, &out, &options, &mut |f| seen.push(f)).unwrap();
    assert_eq!(seen.last(), Some(&1.0));
    let back = zarr::load(&out.display().to_string(), &Pick::default()).unwrap();
    assert_eq!(back.voxels, volume.voxels);
    let source = zarr::open(&out.display().to_string(), &Pick::default()).unwrap();
    assert_eq!(source.levels(), &[[40, 36, 100], [20, 18, 50]]);
}

#[test]
fn convert_and_info_on_the_command_line() {
    let exe = env!("CARGO_BIN_EXE_vkvol");
    let dir = temp_dir("cli");
    let volume = test_volume([33, 20, 70]);
    let raw = dir.join("v_33x20x70_uint16.raw");
    std::fs::write(&raw, volume.voxels.to_le_bytes()).unwrap();
    let out = dir.join("v.ome.zarr");
    let run = |args: &[&str]| {
        let o = std::process::Command::new(exe).args(args).output().unwrap();
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stdout).to_string(),
            String::from_utf8_lossy(&o.stderr).to_string(),
        )
    };
    let (r, o) = (raw.to_str().unwrap(), out.to_str().unwrap());
    let flags = [
        "--dims", "33,20,70", "--type", "uint16", "--chunks", "16", "--shard", "32",
    ];
    let (ok, stdout, stderr) = run(&[&["convert", r, o][..], &flags].concat());
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains("OME-Zarr 0.5 (16³ chunks in 32³ shards)"),
        "{stdout}"
    );
    let (ok, _, stderr) = run(&[&["convert", r, o][..], &flags].concat());
    assert!(
        !ok && stderr.contains("already exists: pass --force"),
        "{stderr}"
    );
    let (ok, _, stderr) = run(&[
        "convert", r, o, "--dims", "33,20,70", "--type", "uint16", "--zarr", "2", "--force",
    ]);
    assert!(ok, "{stderr}");
    let (ok, stdout, stderr) = run(&["info", "--no-gpu", o]);
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains("zarr:      OME-Zarr 0.4 (Zarr v2)"),
        "{stdout}"
    );
    assert!(stdout.contains("level 1:   17x10x35"), "{stdout}");
    let sha = stats::hex(&stats::sha256(&volume.voxels));
    assert!(stdout.contains(&format!("sha256:    {sha}")), "{stdout}");
    let (ok, _, stderr) = run(&[
        "convert", r, o, "--dims", "33,20,70", "--type", "uint16", "--zarr", "2", "--shard", "64",
        "--force",
    ]);
    assert!(!ok && stderr.contains("--shard: Zarr v2"), "{stderr}");
}
