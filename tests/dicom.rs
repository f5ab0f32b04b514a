//! The DICOM series loader against series written here (see `dicom_gen`): voxels against the
//! generator's array (and its SHA-256), geometry, values, orientation, the errors for stacks
//! that are not one volume, other transfer syntaxes, NIfTI export, `vkvol info`, and dcmtk's
//! RLE and JPEG-lossless copies when dcmtk is installed.

mod dicom_gen;

use std::path::{Path, PathBuf};
use std::process::Command;

use dicom_gen::{DEFLATED, EXPLICIT_BE, IMPLICIT_LE, Series, write_series};
use vkvol::volume::formats::{self, LoadOptions, dicom};
use vkvol::volume::{SourceType, Volume, Voxels, stats};

/// A fresh folder for one test, removed when the test passes (kept for a look when it fails).
struct Folder(PathBuf);

impl std::ops::Deref for Folder {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Folder {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

fn folder(name: &str) -> Folder {
    let dir = std::env::temp_dir().join(format!("vkvol-dicom-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    Folder(dir)
}

/// What the loader must produce for `s`: stored values as they are (unsigned, one rescale), or
/// mapped into 16 bits by the range of the rescaled values (the loader's documented formula).
fn expected_voxels(s: &Series) -> (Voxels, (f64, f64)) {
    let stored = s.expected_stored();
    let (slope, inter) = s.rescale;
    let value = |v: i64| f64::from(v as f32) * slope + inter;
    if !s.signed {
        let (lo, hi) = (
            value(*stored.iter().min().unwrap()),
            value(*stored.iter().max().unwrap()),
        );
        let voxels = if s.bits_allocated == 8 {
            Voxels::U8(stored.iter().map(|&v| v as u8).collect())
        } else {
            Voxels::U16(stored.iter().map(|&v| v as u16).collect())
        };
        return (voxels, (lo.min(hi), lo.max(hi)));
    }
    let values: Vec<f64> = stored.iter().map(|&v| value(v)).collect();
    let lo = values.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = values.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let span = hi - lo;
    let mapped = values
        .iter()
        .map(|&v| (65535.0 * (v - lo) / span).round().clamp(0.0, 65535.0) as u16)
        .collect();
    (Voxels::U16(mapped), (lo, hi))
}

fn load(path: &Path) -> vkvol::Result<Volume> {
    formats::load(path, &LoadOptions::default())
}

fn load_series(path: &Path, series: &str) -> vkvol::Result<Volume> {
    let options = LoadOptions {
        series: Some(series.to_string()),
        ..LoadOptions::default()
    };
    formats::load(path, &options)
}

/// Checks dims, spacing, voxels (and their SHA-256), range and frame of `v` against `s`.
fn check(v: &Volume, s: &Series) {
    let (voxels, range) = expected_voxels(s);
    assert_eq!(v.dims, s.dims, "{}", v.info.format);
    let [row, col] = s.pixel_spacing;
    for (got, want) in v.spacing.iter().zip([col, row, s.slice_spacing]) {
        assert!((got - want).abs() < 1e-9, "spacing {:?}", v.spacing);
    }
    assert_eq!(
        stats::hex(&stats::sha256(&v.voxels)),
        stats::hex(&stats::sha256(&voxels)),
        "voxel SHA-256"
    );
    assert!(v.voxels == voxels, "voxels differ from the generator's");
    assert_eq!(v.info.value_range, range);
    let p = v
        .patient
        .as_ref()
        .expect("a DICOM volume has a patient frame");
    let o = s.orientation;
    let want = [[o[0], o[1], o[2]], [o[3], o[4], o[5]], s.normal()];
    for (a, b) in p.axes_lps.iter().zip(want) {
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() < 1e-9, "axes {:?}", p.axes_lps);
        }
    }
    for (a, b) in p.origin_lps.iter().zip(s.position(0)) {
        assert!((a - b).abs() < 1e-9, "origin {:?}", p.origin_lps);
    }
}

#[test]
fn shuffled_names_and_non_square_pixels_load_exactly() {
    let dir = folder("axial");
    let s = Series::axial("1.2.826.0.1.3680043.9.7.10");
    write_series(&dir, &s);
    std::fs::write(dir.join("README.txt"), "not DICOM").unwrap();
    let v = load(&dir).unwrap();
    check(&v, &s);
    assert_eq!(v.info.source_type, SourceType::U16);
    assert!(v.info.format.contains("1 non-DICOM"), "{}", v.info.format);
    assert!(v.info.format.contains("12 of 16 bits"), "{}", v.info.format);
    let p = v.patient.unwrap();
    assert_eq!(p.value_from_stored, (1.0, 0.0));
    assert_eq!(p.rotation_deg(), [-90.0, 0.0, 0.0]);
    let words = dicom::describe(&p.axes_lps);
    assert!(
        words.starts_with("LPS-ish") && words.contains("axial slices, stacked feet to head"),
        "{words}"
    );
    // One file of the series names the series.
    let one = std::fs::read_dir(&*dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.file_name().unwrap().to_string_lossy().starts_with("IM"))
        .unwrap();
    check(&load(&one).unwrap(), &s);
}

#[test]
fn two_series_in_one_folder_are_listed_and_picked() {
    let dir = folder("two");
    let a = Series::axial("1.2.826.0.1.3680043.9.7.21");
    let mut b = Series::axial("1.2.826.0.1.3680043.9.7.22");
    b.number = 2;
    b.dims = [6, 8, 4];
    b.seed = 7;
    write_series(&dir, &a);
    write_series(&dir, &b);
    let msg = load(&dir).unwrap_err().to_string();
    assert!(
        msg.contains("2 DICOM series") && msg.contains(&a.uid) && msg.contains(&b.uid),
        "{msg}"
    );
    assert!(msg.contains("--series"), "{msg}");
    let list = dicom::list_series(&dir).unwrap();
    assert_eq!(list.len(), 2);
    assert_eq!((list[0].uid.as_str(), list[0].files), (a.uid.as_str(), 6));
    check(&load_series(&dir, "2").unwrap(), &b);
    check(&load_series(&dir, &a.uid).unwrap(), &a);
    let msg = load_series(&dir, "3").unwrap_err().to_string();
    assert!(msg.contains("no series `3`"), "{msg}");
    // The scene key does the same as --series.
    let scene_file = dir.join("scene.json");
    std::fs::write(
        &scene_file,
        format!(
            r#"{{"volume": {{"path": "{}", "load": {{"series": "2"}}}}}}"#,
            dir.display()
        ),
    )
    .unwrap();
    let scene = vkvol::scene::Scene::load(&scene_file).unwrap();
    check(&vkvol::load_scene_volume(&scene).unwrap(), &b);
}

#[test]
fn signed_ct_with_an_intercept_reads_in_hounsfield_units() {
    let dir = folder("ct");
    let mut s = Series::axial("1.2.826.0.1.3680043.9.7.30");
    s.modality = "CT";
    s.signed = true;
    s.rescale = (1.0, -1024.0);
    s.window = Some((40.0, 400.0));
    write_series(&dir, &s);
    let v = load(&dir).unwrap();
    check(&v, &s);
    assert_eq!(v.info.source_type, SourceType::I16);
    let (lo, hi) = v.info.value_range;
    assert!(lo >= -2048.0 - 1024.0 && hi <= 2047.0 - 1024.0 && hi - lo > 3000.0);
    let p = v.patient.clone().unwrap();
    assert_eq!(p.unit, "HU");
    let (a, b) = p.value_from_stored;
    assert_eq!(b, lo);
    assert!((a * 65535.0 + b - hi).abs() < 1e-9);
    // The window [-160, 240] HU as densities.
    let [w0, w1] = p.density_window(65535.0).unwrap();
    assert!((w0 * 65535.0 * a + b + 160.0).abs() < 1e-6, "{w0}");
    assert!((w1 * 65535.0 * a + b - 240.0).abs() < 1e-6, "{w1}");

    // A scene built around the series opens in the file's window, the patient upright.
    let mut scene = vkvol::scene::Scene::default();
    vkvol::apply_volume_defaults(&mut scene, &v);
    assert_eq!(scene.volume.window, [w0, w1]);
    assert_eq!(scene.model.rotation_deg, [-90.0, 0.0, 0.0]);

    // Unsigned CT with the usual -1024 intercept keeps its stored values.
    let dir = folder("ct-unsigned");
    s.signed = false;
    write_series(&dir, &s);
    let v = load(&dir).unwrap();
    check(&v, &s);
    assert_eq!(v.patient.unwrap().value_from_stored, (1.0, -1024.0));
}

#[test]
fn an_oblique_stack_keeps_its_orientation() {
    let dir = folder("oblique");
    let mut s = Series::axial("1.2.826.0.1.3680043.9.7.40");
    // Rows turned 30 degrees about the patient's S axis, columns tipped 20 degrees toward S.
    let (c30, s30) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
    let (c20, s20) = (20f64.to_radians().cos(), 20f64.to_radians().sin());
    s.orientation = [c30, s30, 0.0, -s30 * c20, c30 * c20, -s20];
    s.bits_allocated = 8;
    s.bits_stored = 8;
    write_series(&dir, &s);
    let v = load(&dir).unwrap();
    check(&v, &s);
    assert_eq!(v.info.source_type, SourceType::U8);
    let words = dicom::describe(&v.patient.as_ref().unwrap().axes_lps);
    assert!(
        words.contains("oblique slices (20.0 degrees from axial)"),
        "{words}"
    );
    // The model rotation stands the volume as the patient: voxel z (the normal) maps to the
    // world direction (L, S, A) of the normal.
    let r = v.patient.unwrap().world_from_unit_rotation();
    let n = s.normal();
    for (i, want) in [n[0], n[2], -n[1]].into_iter().enumerate() {
        assert!((r[i][2] - want).abs() < 1e-9);
    }
}

#[test]
fn a_multi_frame_file_loads_like_its_series() {
    let dir = folder("enhanced");
    let mut s = Series::axial("1.2.826.0.1.3680043.9.7.50");
    s.multi_frame = true;
    s.signed = true;
    s.rescale = (0.5, 10.0);
    write_series(&dir, &s);
    let v = load(&dir).unwrap();
    check(&v, &s);
    assert!(v.info.format.contains("6 frames"), "{}", v.info.format);
}

#[test]
fn other_transfer_syntaxes_give_the_same_voxels() {
    for (i, ts) in [IMPLICIT_LE, EXPLICIT_BE, DEFLATED].into_iter().enumerate() {
        let dir = folder(&format!("ts{i}"));
        let mut s = Series::axial("1.2.826.0.1.3680043.9.7.60");
        s.transfer_syntax = ts;
        write_series(&dir, &s);
        let v = load(&dir).unwrap_or_else(|e| panic!("{ts}: {e}"));
        check(&v, &s);
    }
}

/// Rewrites the TransferSyntaxUID of `path` (same length) to `uid`.
fn relabel(path: &Path, from: &str, uid: &str) {
    assert_eq!(from.len(), uid.len());
    let mut bytes = std::fs::read(path).unwrap();
    let at = bytes
        .windows(from.len())
        .position(|w| w == from.as_bytes())
        .unwrap();
    bytes[at..at + uid.len()].copy_from_slice(uid.as_bytes());
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn unsupported_transfer_syntaxes_and_lying_lengths_are_named() {
    let dir = folder("jp2");
    let mut s = Series::axial("1.2.826.0.1.3680043.9.7.70");
    s.dims[2] = 1;
    let file = dir.join("jp2.dcm");
    dicom_gen::write_encapsulated(&file, &s, "1.2.840.10008.1.2.4.90");
    let msg = load(&dir).unwrap_err().to_string();
    assert!(
        msg.contains("JPEG 2000") && msg.contains("cannot be decoded"),
        "{msg}"
    );
    assert!(msg.contains(&file.display().to_string()), "{msg}");
    std::fs::remove_file(&file).unwrap();
    let files = write_series(&dir, &s);
    relabel(&files[0], "1.2.840.10008.1.2.1", "1.2.840.10008.9.9.9");
    let msg = load(&dir).unwrap_err().to_string();
    assert!(msg.contains("1.2.840.10008.9.9.9 is unknown"), "{msg}");

    // A pixel data element that claims 4 GiB fails before anything is allocated.
    let dir = folder("lying");
    let files = write_series(&dir, &s);
    let mut bytes = std::fs::read(&files[0]).unwrap();
    let tag = [0xE0, 0x7F, 0x10, 0x00, b'O', b'W', 0, 0];
    let at = bytes.windows(8).rposition(|w| w == tag).unwrap() + 8;
    bytes[at..at + 4].copy_from_slice(&0xFFFF_FFF0u32.to_le_bytes());
    std::fs::write(&files[0], bytes).unwrap();
    let msg = load(&dir).unwrap_err().to_string();
    assert!(msg.contains("declares 4294967280 bytes"), "{msg}");
}

/// Loads the series `s` written with `change` applied and returns the error.
fn broken(name: &str, change: impl FnOnce(&mut Series, &Path)) -> String {
    let dir = folder(name);
    let mut s = Series::axial(&format!("1.2.826.0.1.3680043.9.7.8{}", name.len()));
    change(&mut s, &dir);
    write_series(&dir, &s);
    match load(&dir) {
        Ok(v) => panic!("{name}: loaded {:?} instead of failing", v.dims),
        Err(e) => e.to_string(),
    }
}

#[test]
fn stacks_that_are_not_one_volume_are_errors() {
    let msg = broken("missing", |s, _| s.skip = vec![3]);
    assert!(
        msg.contains("1 slice(s) missing") && msg.contains("IM"),
        "{msg}"
    );
    let msg = broken("duplicate", |s, _| s.nudge = Some((3, -2.5)));
    assert!(msg.contains("duplicate slice position"), "{msg}");
    let msg = broken("uneven", |s, _| s.nudge = Some((3, 0.6)));
    assert!(msg.contains("uneven slice spacing"), "{msg}");
    let msg = broken("tilt", |s, _| s.tilt_per_slice = 0.4);
    assert!(
        msg.contains("gantry tilt") && msg.contains("9.09 degrees"),
        "{msg}"
    );
    let msg = broken("sizes", |s, dir| {
        let mut other = s.clone();
        other.dims = [8, 7, 1];
        other.origin = s.position(s.dims[2] as usize);
        other.number = 3;
        write_series(dir, &other);
    });
    assert!(msg.contains("mixed image sizes"), "{msg}");
}

#[test]
fn convert_to_nifti_keeps_spacing_orientation_and_units() {
    let dir = folder("nifti");
    let mut s = Series::axial("1.2.826.0.1.3680043.9.7.90");
    s.modality = "CT";
    s.rescale = (1.0, -1024.0);
    write_series(&dir, &s);
    let v = load(&dir).unwrap();
    let out = dir.join("out.nii");
    formats::save(&v, &out).unwrap();
    let back = load(&out).unwrap();
    assert_eq!(back.dims, v.dims);
    for (a, b) in back.spacing.iter().zip(v.spacing) {
        assert!((a - b).abs() < 1e-6, "{:?}", back.spacing);
    }
    assert!(back.voxels == v.voxels);
    assert_eq!(back.info.value_range, v.info.value_range);
    let h = std::fs::read(&out).unwrap();
    let f32_at = |at: usize| f32::from_le_bytes(h[at..at + 4].try_into().unwrap());
    let i16_at = |at: usize| i16::from_le_bytes(h[at..at + 2].try_into().unwrap());
    assert_eq!((i16_at(252), i16_at(254)), (1, 1), "qform and sform codes");
    // RAS rows: x = -L spacing 0.4, y = -P spacing 0.7, z = S spacing 2.5; offset = RAS origin.
    let o = s.position(0);
    let srow = [280, 296, 312].map(|at| [0, 1, 2, 3].map(|i| f32_at(at + 4 * i)));
    assert_eq!(srow[0], [-0.4, 0.0, 0.0, -o[0] as f32]);
    assert_eq!(srow[1], [0.0, -0.7, 0.0, -o[1] as f32]);
    assert_eq!(srow[2], [0.0, 0.0, 2.5, o[2] as f32]);
    // qform: a rotation by 180 degrees about z, (b, c, d) = (0, 0, 1).
    assert_eq!([f32_at(256), f32_at(260), f32_at(264)], [0.0, 0.0, 1.0]);
}

#[test]
fn info_prints_orientation_range_and_mapping() {
    let dir = folder("info");
    let mut s = Series::axial("1.2.826.0.1.3680043.9.7.100");
    s.modality = "CT";
    s.signed = true;
    s.rescale = (1.0, -1024.0);
    s.window = Some((40.0, 400.0));
    write_series(&dir, &s);
    let out = Command::new(env!("CARGO_BIN_EXE_vkvol"))
        .args(["info", "--no-gpu"])
        .arg(&*dir)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{text}");
    let (lo, hi) = expected_voxels(&s).1;
    let range = format!("range:     {lo} .. {hi} (file units)");
    let mapping = format!("mapping:   HU = {} * stored - {}", (hi - lo) / 65535.0, -lo);
    for want in [
        range.as_str(),
        mapping.as_str(),
        "series:    1: 1.2.826.0.1.3680043.9.7.100 #1 \"synthetic 1\" (CT, 6 files, 10x7)",
        "format:    DICOM series (CT, Explicit VR Little Endian, 6 files",
        "spacing:   0.4 0.7 2.5",
        "orientation: LPS-ish (voxel x to left, y to posterior, z to head): axial slices, \
         stacked feet to head",
        "\"rotation_deg\": [-90, 0, 0]",
        "window:    center 40 width 400 HU",
    ] {
        assert!(text.contains(want), "missing `{want}` in:\n{text}");
    }
}

/// Runs a dcmtk tool; `None` (with a message) when it is not installed.
fn dcmtk(tool: &str, args: &[&Path]) -> Option<()> {
    match Command::new(tool).args(args).output() {
        Err(_) => {
            println!("skipped: dcmtk's `{tool}` is not installed (apt-get install dcmtk)");
            None
        }
        Ok(out) => {
            assert!(
                out.status.success(),
                "{tool}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            Some(())
        }
    }
}

#[test]
fn dcmtk_rle_and_jpeg_lossless_copies_decode_to_the_same_voxels() {
    let src = folder("dcmtk-src");
    let mut s = Series::axial("1.2.826.0.1.3680043.9.7.110");
    s.signed = true;
    s.modality = "CT";
    s.rescale = (1.0, -1024.0);
    let files = write_series(&src, &s);
    // dcmtk's own reader agrees on what we wrote.
    let dump = Command::new("dcmdump").arg(&files[0]).output();
    match dump {
        Err(_) => {
            println!("skipped: dcmtk is not installed (apt-get install dcmtk)");
            return;
        }
        Ok(out) => {
            let text = String::from_utf8_lossy(&out.stdout);
            let p = s.position(0);
            let want = format!("{}\\{}\\{}", p[0], p[1], p[2]);
            assert!(
                text.contains(&want),
                "dcmdump: no position {want} in\n{text}"
            );
        }
    }
    for (tool, name, label) in [
        ("dcmcrle", "rle", "RLE Lossless"),
        ("dcmcjpeg", "jpeg", "JPEG Lossless"),
    ] {
        let dir = folder(&format!("dcmtk-{name}"));
        for f in &files {
            let out = dir.join(f.file_name().unwrap());
            if dcmtk(tool, &[f.as_path(), out.as_path()]).is_none() {
                return;
            }
        }
        let v = load(&dir).unwrap_or_else(|e| panic!("{tool}: {e}"));
        assert!(v.info.format.contains(label), "{}", v.info.format);
        check(&v, &s);
    }
    // JPEG-LS has no pure-Rust codec here: a clear error naming it.
    let dir = folder("dcmtk-jpls");
    for f in &files {
        let out = dir.join(f.file_name().unwrap());
        if dcmtk("dcmcjpls", &[f.as_path(), out.as_path()]).is_none() {
            return;
        }
    }
    let msg = load(&dir).unwrap_err().to_string();
    assert!(
        msg.contains("JPEG-LS") && msg.contains("cannot be decoded"),
        "{msg}"
    );
    // JPEG baseline (lossy, 8 bits): the same volume, close to the source.
    let src8 = folder("dcmtk-src8");
    let mut s8 = Series::axial("1.2.826.0.1.3680043.9.7.111");
    s8.bits_allocated = 8;
    s8.bits_stored = 8;
    let files8 = write_series(&src8, &s8);
    let dir = folder("dcmtk-baseline");
    for f in &files8 {
        let out = dir.join(f.file_name().unwrap());
        let q = Path::new("+eb");
        if dcmtk("dcmcjpeg", &[q, f.as_path(), out.as_path()]).is_none() {
            return;
        }
    }
    let v = load(&dir).unwrap();
    assert!(v.info.format.contains("JPEG Baseline"), "{}", v.info.format);
    assert_eq!((v.dims, v.spacing), (s8.dims, [0.4, 0.7, 2.5]));
    // dcmtk rescales each lossy slice into 8 bits with its own RescaleIntercept: the loader
    // maps those slices by their range into 16 bits, and value_from_stored undoes that.
    let (a, b) = v.patient.as_ref().unwrap().value_from_stored;
    let want = s8.expected_stored();
    let mean = (0..want.len())
        .map(|i| (a * v.voxels.normalized(i) * 65535.0 + b - want[i] as f64).abs())
        .sum::<f64>()
        / want.len() as f64;
    println!("JPEG baseline: mean absolute error {mean:.2} of 255");
    assert!(mean < 8.0, "mean absolute error {mean}");
}

/// Writes the head phantom series to `$VKVOL_PHANTOM_DIR` for a look (`cargo test --release
/// --test dicom head_phantom -- --ignored`, then `vkvol info` / `vkvol view` the folder).
#[test]
#[ignore = "writes a phantom series for a look; set VKVOL_PHANTOM_DIR"]
fn head_phantom() {
    let Some(dir) = std::env::var_os("VKVOL_PHANTOM_DIR") else {
        println!("skipped: set VKVOL_PHANTOM_DIR to the folder to write");
        return;
    };
    let mut s = Series::axial("1.2.826.0.1.3680043.9.7.120");
    s.head = true;
    s.modality = "CT";
    s.signed = true;
    s.bits_stored = 16;
    s.rescale = (1.0, -1024.0);
    s.window = Some((400.0, 1800.0));
    s.dims = [96, 112, 80];
    s.pixel_spacing = [2.0, 1.8];
    s.slice_spacing = 3.0;
    write_series(Path::new(&dir), &s);
    let v = load(Path::new(&dir)).unwrap();
    assert_eq!(v.dims, s.dims);
}
