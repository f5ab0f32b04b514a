//! A bounded, deterministic mutation fuzz loop over every reader: valid small inputs get bit
//! flips, byte sets, truncations, insertions and duplicated runs from a fixed-seed xorshift
//! generator, and every case must load or fail with an error: never panic.

mod dicom_gen;

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;

use vkvol::volume::formats::{self, Endian, LoadOptions, dds};
use vkvol::volume::{SourceInfo, SourceType, Volume, Voxels};

/// Cases per parser.
const CASES: usize = 2000;

/// xorshift64*: tiny, fixed-seed, good enough to pick mutations.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// One to four random mutations of `seed`.
fn mutate(rng: &mut Rng, seed: &[u8]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for _ in 0..1 + rng.below(4) {
        let at = rng.below(b.len());
        match rng.below(6) {
            0 if !b.is_empty() => b[at] ^= 1 << rng.below(8),
            1 if !b.is_empty() => {
                let values = [0u8, 0xff, 0x7f, 0x80, b'9', b'0', b'\n', b' ', b'-'];
                b[at] = if rng.below(2) == 0 {
                    values[rng.below(values.len())]
                } else {
                    rng.next() as u8
                };
            }
            2 => b.truncate(at),
            3 => {
                let n = 1 + rng.below(8);
                let bytes: Vec<u8> = (0..n).map(|_| rng.next() as u8).collect();
                b.splice(at..at, bytes);
            }
            4 if !b.is_empty() => {
                let len = 1 + rng.below(16.min(b.len() - at));
                let run = b[at..at + len].to_vec();
                b.splice(at..at, run);
            }
            _ if !b.is_empty() => {
                let end = (at + 1 + rng.below(8)).min(b.len());
                b.drain(at..end);
            }
            _ => b.push(rng.next() as u8),
        }
    }
    b
}

fn small_volume(sixteen: bool) -> Volume {
    let n = 6 * 5 * 4;
    let voxels = if sixteen {
        Voxels::U16((0..n).map(|i| (i * 1009 % 65536) as u16).collect())
    } else {
        Voxels::U8((0..n).map(|i| (i * 37 % 256) as u8).collect())
    };
    let info = SourceInfo {
        format: "fuzz".into(),
        source_type: if sixteen {
            SourceType::U16
        } else {
            SourceType::U8
        },
        value_range: (0.0, 0.0),
        credits: Vec::new(),
    };
    Volume::new("fuzz", [6, 5, 4], [1.0, 2.0, 0.5], voxels, info).unwrap()
}

/// Valid seed files for a parser: (file name to write, seed bytes).
fn seeds(dir: &std::path::Path, parser: &str) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    match parser {
        "pvm" => {
            for (skip, strip, v3e, bpv) in [(1, 6, false, 1), (2, 12, false, 2), (1, 1, true, 1)] {
                let mut payload = format!("PVM3\n6 5 4\n1 2 0.5\n{bpv}\n").into_bytes();
                payload.extend((0..120 * bpv).map(|i| (i * 7 % 251) as u8));
                payload.extend(b"desc\0court\0\0\0");
                out.push(dds::encode(&payload, skip, strip, v3e).unwrap());
            }
            out.push(b"PVM2\n2 2 1\n1 1 1\n1\nabcd".to_vec());
        }
        "dicom" => {
            // A slice file in three transfer syntaxes, signed with a rescale, and a multi-frame
            // file: small, so mutations reach the header and the functional groups.
            let mut s = dicom_gen::Series::axial("1.2.826.0.1.3680043.9.7.200");
            s.dims = [4, 3, 2];
            for (i, ts) in [
                dicom_gen::EXPLICIT_LE,
                dicom_gen::IMPLICIT_LE,
                dicom_gen::DEFLATED,
            ]
            .into_iter()
            .enumerate()
            {
                s.transfer_syntax = ts;
                s.signed = i == 1;
                s.rescale = if i == 1 { (2.0, -1024.0) } else { (1.0, 0.0) };
                s.dims[2] = 1;
                let files = dicom_gen::write_series(&dir.join(format!("dicom-seed-{i}")), &s);
                out.push(std::fs::read(&files[0]).unwrap());
            }
            s.transfer_syntax = dicom_gen::EXPLICIT_LE;
            s.dims[2] = 3;
            s.multi_frame = true;
            let files = dicom_gen::write_series(&dir.join("dicom-seed-mf"), &s);
            out.push(std::fs::read(&files[0]).unwrap());
        }
        "atlas" => {
            let img = image::GrayAlphaImage::from_fn(16, 16, |x, y| {
                image::LumaA([if x > 4 { 255 } else { 0 }, ((x * 7 + y * 3) % 200) as u8])
            });
            let mut png = std::io::Cursor::new(Vec::new());
            img.write_to(&mut png, image::ImageFormat::Png).unwrap();
            out.push(png.into_inner());
        }
        ext => {
            for sixteen in [false, true] {
                for endian in [Endian::Little, Endian::Big] {
                    let p = dir.join(format!("seed.{ext}"));
                    formats::save_with(&small_volume(sixteen), &p, endian).unwrap();
                    out.push(std::fs::read(&p).unwrap());
                }
            }
            if ext == "nrrd" {
                let mut gz = flate2::write::GzEncoder::new(Vec::new(), Default::default());
                std::io::Write::write_all(&mut gz, &[5u8; 120]).unwrap();
                let mut f = b"NRRD0004\ntype: short\ndimension: 3\nsizes: 6 5 2\n\
                    space directions: (1,0,0) (0,2,0) (0,0,3)\nendian: big\nencoding: gzip\n\n"
                    .to_vec();
                f.extend(gz.finish().unwrap());
                out.push(f);
            }
        }
    }
    out
}

#[test]
fn mutated_inputs_never_panic() {
    let dir = std::env::temp_dir().join(format!("vkvol-fuzz-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let parsers = [
        ("pvm", "fuzz.pvm"),
        ("atlas", "fuzz_4_4.png"),
        ("nrrd", "fuzz.nrrd"),
        ("nii", "fuzz.nii"),
        ("nii.gz", "fuzz.nii.gz"),
        ("mha", "fuzz.mha"),
        ("raw", "fuzz_6x5x4_uint8.raw"),
        ("dicom", "dicom/fuzz.dcm"),
    ];
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let mut failures = Vec::new();
    for (parser, file) in parsers {
        let seeds = seeds(&dir, parser);
        let path: PathBuf = dir.join(file);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).unwrap();
        }
        let (mut ok, mut err) = (0, 0);
        for case in 0..CASES {
            let input = mutate(&mut rng, &seeds[case % seeds.len()]);
            std::fs::write(&path, &input).unwrap();
            let options = LoadOptions {
                downsample: if case % 7 == 0 { 2 } else { 1 },
                ..LoadOptions::default()
            };
            match catch_unwind(AssertUnwindSafe(|| formats::load(&path, &options))) {
                Ok(Ok(_)) => ok += 1,
                Ok(Err(_)) => err += 1,
                Err(_) => {
                    let keep = dir.join(format!("panic-{parser}-{case}"));
                    let _ = std::fs::write(&keep, &input);
                    failures.push(format!(
                        "{parser} case {case}: panic (input kept at {})",
                        keep.display()
                    ));
                }
            }
        }
        println!("fuzz {parser}: {CASES} inputs, {ok} loaded, {err} errors");
    }
    assert!(failures.is_empty(), "{failures:#?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The OME-Zarr metadata parser (group and array documents, v2 and v3) and the chunk path
/// under mutation: opening and reading a small box may fail, never panic. Reads are small
/// boxes, so a mutated shape cannot make the test allocate a whole claimed volume.
#[test]
fn mutated_zarr_metadata_never_panics() {
    use std::sync::Arc;
    use vkvol::volume::bricks::{BrickSource, MemorySource, Region};
    use vkvol::volume::zarr::{self, Pick, metadata::Compressor, writer};

    const ZARR_CASES: usize = 300;
    let dir = std::env::temp_dir().join(format!("vkvol-fuzz-zarr-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let volume = Arc::new(small_volume(true));
    let source = MemorySource::new("fuzz", volume);
    let mut rng = Rng(0x51_7cc1_b727_220a);
    let mut failures = Vec::new();
    let cases = [
        (
            "v3.ome.zarr",
            3,
            Some(4),
            vec!["zarr.json", "0/zarr.json", "0/c/0/0/0"],
        ),
        (
            "v2.ome.zarr",
            2,
            None,
            vec![".zattrs", "0/.zarray", "0/0/0/0"],
        ),
    ];
    for (name, zarr_format, shard, files) in cases {
        let out = dir.join(name);
        let options = writer::WriteOptions {
            zarr: zarr_format,
            chunk: 2,
            shard,
            codec: Some(Compressor::Zstd(1)),
            levels: None,
        };
        writer::write(&source, &out, &options, &mut |_| {}).unwrap();
        let location = out.display().to_string();
        assert!(
            zarr::open(&location, &Pick::default()).is_ok(),
            "{name} seed opens"
        );
        for file in files {
            let path = out.join(file);
            let seed = std::fs::read(&path).unwrap();
            let (mut ok, mut err) = (0, 0);
            for case in 0..ZARR_CASES {
                let input = mutate(&mut rng, &seed);
                std::fs::write(&path, &input).unwrap();
                let run = || -> vkvol::error::Result<()> {
                    let s = zarr::open(&location, &Pick::default())?;
                    let mut voxels = s.precision().buffer(0);
                    for level in [0, s.levels().len() as u32 - 1] {
                        let region = Region {
                            level,
                            origin: [-1, 0, 0],
                            size: [4, 3, 5],
                        };
                        s.read_region(&region, &mut voxels)?;
                    }
                    Ok(())
                };
                match catch_unwind(AssertUnwindSafe(run)) {
                    Ok(Ok(())) => ok += 1,
                    Ok(Err(_)) => err += 1,
                    Err(_) => {
                        let keep =
                            dir.join(format!("panic-{name}-{}-{case}", file.replace('/', "_")));
                        let _ = std::fs::write(&keep, &input);
                        failures.push(format!(
                            "{name} {file} case {case}: panic (kept at {})",
                            keep.display()
                        ));
                    }
                }
            }
            std::fs::write(&path, &seed).unwrap();
            println!("fuzz zarr {name} {file}: {ZARR_CASES} inputs, {ok} read, {err} errors");
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
    let _ = std::fs::remove_dir_all(&dir);
}
