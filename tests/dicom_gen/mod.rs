//! Test data for the DICOM loader, made here: synthetic volumes with known voxels written as
//! DICOM series with dicom-rs's writer (one file per slice, or one multi-frame file), with
//! shuffled file names and the defects the loader must refuse.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use dicom_core::smallvec::SmallVec;
use dicom_core::value::DataSetSequence;
use dicom_core::{DataElement, PrimitiveValue, VR};
use dicom_dictionary_std::tags;
use dicom_object::{FileMetaTableBuilder, InMemDicomObject};

/// Explicit VR Little Endian.
pub const EXPLICIT_LE: &str = "1.2.840.10008.1.2.1";
/// Implicit VR Little Endian.
pub const IMPLICIT_LE: &str = "1.2.840.10008.1.2";
/// Explicit VR Big Endian (retired, still read).
pub const EXPLICIT_BE: &str = "1.2.840.10008.1.2.2";
/// Deflated Explicit VR Little Endian.
pub const DEFLATED: &str = "1.2.840.10008.1.2.1.99";

/// One synthetic series.
#[derive(Clone, Debug)]
pub struct Series {
    /// Columns, rows, slices.
    pub dims: [u32; 3],
    /// PixelSpacing as DICOM writes it: (between rows, between columns).
    pub pixel_spacing: [f64; 2],
    /// Distance between slices along the normal.
    pub slice_spacing: f64,
    /// ImageOrientationPatient's row direction, then its column direction.
    pub orientation: [f64; 6],
    /// ImagePositionPatient of slice 0.
    pub origin: [f64; 3],
    /// PixelRepresentation 1.
    pub signed: bool,
    /// BitsAllocated (8 or 16).
    pub bits_allocated: u16,
    /// BitsStored.
    pub bits_stored: u16,
    /// RescaleSlope, RescaleIntercept (written when not (1, 0)).
    pub rescale: (f64, f64),
    /// WindowCenter, WindowWidth.
    pub window: Option<(f64, f64)>,
    /// SeriesInstanceUID.
    pub uid: String,
    /// SeriesNumber.
    pub number: i32,
    /// Modality.
    pub modality: &'static str,
    /// The transfer syntax UID of the files.
    pub transfer_syntax: &'static str,
    /// One multi-frame (enhanced) file instead of a file per slice.
    pub multi_frame: bool,
    /// Slices left out (a missing slice).
    pub skip: Vec<usize>,
    /// Extra distance added to one slice's position along the normal: (slice, mm).
    pub nudge: Option<(usize, f64)>,
    /// Shift of each slice's position along the row direction per slice (gantry tilt), mm.
    pub tilt_per_slice: f64,
    /// Seed of the file-name shuffle.
    pub seed: u64,
    /// A head-like phantom instead of the test pattern (stored values for HU = stored - 1024).
    pub head: bool,
}

impl Series {
    /// A small axial CT-like series: unsigned 12 bits in 16, non-square pixels.
    pub fn axial(uid: &str) -> Series {
        Series {
            dims: [10, 7, 6],
            pixel_spacing: [0.7, 0.4],
            slice_spacing: 2.5,
            orientation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            origin: [-12.5, 30.25, -40.0],
            signed: false,
            bits_allocated: 16,
            bits_stored: 12,
            rescale: (1.0, 0.0),
            window: None,
            uid: uid.to_string(),
            number: 1,
            modality: "MR",
            transfer_syntax: EXPLICIT_LE,
            multi_frame: false,
            skip: Vec::new(),
            nudge: None,
            tilt_per_slice: 0.0,
            seed: 1,
            head: false,
        }
    }

    /// The slice normal (row x column).
    pub fn normal(&self) -> [f64; 3] {
        let o = self.orientation;
        let (r, c) = ([o[0], o[1], o[2]], [o[3], o[4], o[5]]);
        [
            r[1] * c[2] - r[2] * c[1],
            r[2] * c[0] - r[0] * c[2],
            r[0] * c[1] - r[1] * c[0],
        ]
    }

    /// The stored value at (x, y, z): a fixed pattern filling much of the stored range.
    pub fn stored(&self, x: u32, y: u32, z: u32) -> i64 {
        if self.head {
            return head_hu(self, x, y, z) + 1024;
        }
        let span = 1i64 << self.bits_stored;
        let v = (i64::from(x) * 37 + i64::from(y) * 91 + i64::from(z) * 211 + i64::from(x * y) * 3)
            * 17
            % span;
        if self.signed { v - span / 2 } else { v }
    }

    /// Slice `z`'s ImagePositionPatient.
    pub fn position(&self, z: usize) -> [f64; 3] {
        let n = self.normal();
        let o = self.orientation;
        let mut along = z as f64 * self.slice_spacing;
        if let Some((k, d)) = self.nudge
            && k == z
        {
            along += d;
        }
        let shift = z as f64 * self.tilt_per_slice;
        [0, 1, 2].map(|i| self.origin[i] + along * n[i] + shift * o[i])
    }

    /// The slices written, in volume order.
    pub fn slices(&self) -> Vec<usize> {
        (0..self.dims[2] as usize)
            .filter(|z| !self.skip.contains(z))
            .collect()
    }

    /// Every stored value of the written slices, x fastest, slices in volume order.
    pub fn expected_stored(&self) -> Vec<i64> {
        let [nx, ny, _] = self.dims;
        let mut out = Vec::new();
        for z in self.slices() {
            for y in 0..ny {
                for x in 0..nx {
                    out.push(self.stored(x, y, z as u32));
                }
            }
        }
        out
    }
}

/// A fixed-seed shuffle (xorshift) of `0..n`.
pub fn shuffled(n: usize, seed: u64) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    let mut s = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    for i in (1..n).rev() {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        order.swap(i, (s % (i as u64 + 1)) as usize);
    }
    order
}

fn ds(values: &[f64]) -> PrimitiveValue {
    let text: Vec<String> = values.iter().map(|v| format!("{v}")).collect();
    PrimitiveValue::from(text.join("\\"))
}

fn put(obj: &mut InMemDicomObject, tag: dicom_core::Tag, vr: VR, value: PrimitiveValue) {
    obj.put(DataElement::new(tag, vr, value));
}

fn item(elements: Vec<DataElement<InMemDicomObject>>) -> InMemDicomObject {
    InMemDicomObject::from_element_iter(elements)
}

fn seq(tag: dicom_core::Tag, items: Vec<InMemDicomObject>) -> DataElement<InMemDicomObject> {
    DataElement::new(tag, VR::SQ, DataSetSequence::from(items))
}

/// The attributes every image of the series shares.
fn common(s: &Series, instance: usize) -> InMemDicomObject {
    let mut obj = InMemDicomObject::new_empty();
    let sop_class = if s.multi_frame {
        "1.2.840.10008.5.1.4.1.1.2.1"
    } else {
        "1.2.840.10008.5.1.4.1.1.2"
    };
    put(&mut obj, tags::SOP_CLASS_UID, VR::UI, sop_class.into());
    put(
        &mut obj,
        tags::SOP_INSTANCE_UID,
        VR::UI,
        format!("{}.{}", s.uid, instance + 1).into(),
    );
    put(&mut obj, tags::MODALITY, VR::CS, s.modality.into());
    put(
        &mut obj,
        tags::STUDY_INSTANCE_UID,
        VR::UI,
        "1.2.826.0.1.3680043.9.7.1".into(),
    );
    put(
        &mut obj,
        tags::SERIES_INSTANCE_UID,
        VR::UI,
        s.uid.clone().into(),
    );
    put(
        &mut obj,
        tags::SERIES_NUMBER,
        VR::IS,
        format!("{}", s.number).into(),
    );
    put(
        &mut obj,
        tags::SERIES_DESCRIPTION,
        VR::LO,
        format!("synthetic {}", s.number).into(),
    );
    put(
        &mut obj,
        tags::INSTANCE_NUMBER,
        VR::IS,
        format!("{}", instance + 1).into(),
    );
    put(
        &mut obj,
        tags::SAMPLES_PER_PIXEL,
        VR::US,
        PrimitiveValue::from(1u16),
    );
    put(
        &mut obj,
        tags::PHOTOMETRIC_INTERPRETATION,
        VR::CS,
        "MONOCHROME2".into(),
    );
    put(
        &mut obj,
        tags::ROWS,
        VR::US,
        PrimitiveValue::from(s.dims[1] as u16),
    );
    put(
        &mut obj,
        tags::COLUMNS,
        VR::US,
        PrimitiveValue::from(s.dims[0] as u16),
    );
    put(
        &mut obj,
        tags::BITS_ALLOCATED,
        VR::US,
        PrimitiveValue::from(s.bits_allocated),
    );
    put(
        &mut obj,
        tags::BITS_STORED,
        VR::US,
        PrimitiveValue::from(s.bits_stored),
    );
    put(
        &mut obj,
        tags::HIGH_BIT,
        VR::US,
        PrimitiveValue::from(s.bits_stored - 1),
    );
    put(
        &mut obj,
        tags::PIXEL_REPRESENTATION,
        VR::US,
        PrimitiveValue::from(u16::from(s.signed)),
    );
    put(
        &mut obj,
        tags::SLICE_THICKNESS,
        VR::DS,
        ds(&[s.slice_spacing * 1.5]),
    );
    if let Some((c, w)) = s.window {
        put(&mut obj, tags::WINDOW_CENTER, VR::DS, ds(&[c]));
        put(&mut obj, tags::WINDOW_WIDTH, VR::DS, ds(&[w]));
    }
    obj
}

/// The pixel data element for `slices` (in that order), x fastest.
fn pixel_data(s: &Series, slices: &[usize]) -> DataElement<InMemDicomObject> {
    let [nx, ny, _] = s.dims;
    let mut values = Vec::new();
    for &z in slices {
        for y in 0..ny {
            for x in 0..nx {
                values.push(s.stored(x, y, z as u32));
            }
        }
    }
    if s.bits_allocated == 8 {
        let bytes: Vec<u8> = values.iter().map(|&v| v as u8).collect();
        DataElement::new(tags::PIXEL_DATA, VR::OB, PrimitiveValue::from(bytes))
    } else {
        let words: Vec<u16> = values.iter().map(|&v| v as u16).collect();
        DataElement::new(
            tags::PIXEL_DATA,
            VR::OW,
            PrimitiveValue::U16(SmallVec::from_vec(words)),
        )
    }
}

fn write(obj: InMemDicomObject, ts: &str, path: &Path) {
    obj.with_meta(FileMetaTableBuilder::new().transfer_syntax(ts))
        .unwrap()
        .write_to_file(path)
        .unwrap_or_else(|e| panic!("writing {}: {e}", path.display()));
}

/// Writes the series into `dir` (created if needed); returns the files, slice order.
pub fn write_series(dir: &Path, s: &Series) -> Vec<PathBuf> {
    std::fs::create_dir_all(dir).unwrap();
    let slices = s.slices();
    let o = &s.orientation;
    if s.multi_frame {
        // One enhanced file, its frames in shuffled order.
        let frames: Vec<usize> = shuffled(slices.len(), s.seed)
            .into_iter()
            .map(|i| slices[i])
            .collect();
        let mut obj = common(s, 0);
        put(
            &mut obj,
            tags::NUMBER_OF_FRAMES,
            VR::IS,
            format!("{}", frames.len()).into(),
        );
        let mut shared = vec![
            seq(
                tags::PLANE_ORIENTATION_SEQUENCE,
                vec![item(vec![DataElement::new(
                    tags::IMAGE_ORIENTATION_PATIENT,
                    VR::DS,
                    ds(o),
                )])],
            ),
            seq(
                tags::PIXEL_MEASURES_SEQUENCE,
                vec![item(vec![
                    DataElement::new(tags::PIXEL_SPACING, VR::DS, ds(&s.pixel_spacing)),
                    DataElement::new(tags::SLICE_THICKNESS, VR::DS, ds(&[s.slice_spacing])),
                ])],
            ),
        ];
        if s.rescale != (1.0, 0.0) {
            shared.push(seq(
                tags::PIXEL_VALUE_TRANSFORMATION_SEQUENCE,
                vec![item(vec![
                    DataElement::new(tags::RESCALE_INTERCEPT, VR::DS, ds(&[s.rescale.1])),
                    DataElement::new(tags::RESCALE_SLOPE, VR::DS, ds(&[s.rescale.0])),
                ])],
            ));
        }
        obj.put(seq(
            tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE,
            vec![item(shared)],
        ));
        let per_frame = frames
            .iter()
            .map(|&z| {
                item(vec![seq(
                    tags::PLANE_POSITION_SEQUENCE,
                    vec![item(vec![DataElement::new(
                        tags::IMAGE_POSITION_PATIENT,
                        VR::DS,
                        ds(&s.position(z)),
                    )])],
                )])
            })
            .collect();
        obj.put(seq(tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE, per_frame));
        obj.put(pixel_data(s, &frames));
        let path = dir.join(format!("enhanced_{}.dcm", s.number));
        write(obj, s.transfer_syntax, &path);
        return vec![path];
    }
    let names = shuffled(slices.len(), s.seed);
    let mut files = Vec::new();
    for (k, &z) in slices.iter().enumerate() {
        let mut obj = common(s, z);
        put(
            &mut obj,
            tags::IMAGE_POSITION_PATIENT,
            VR::DS,
            ds(&s.position(z)),
        );
        put(&mut obj, tags::IMAGE_ORIENTATION_PATIENT, VR::DS, ds(o));
        put(&mut obj, tags::PIXEL_SPACING, VR::DS, ds(&s.pixel_spacing));
        if s.rescale != (1.0, 0.0) {
            put(
                &mut obj,
                tags::RESCALE_INTERCEPT,
                VR::DS,
                ds(&[s.rescale.1]),
            );
            put(&mut obj, tags::RESCALE_SLOPE, VR::DS, ds(&[s.rescale.0]));
            put(&mut obj, tags::RESCALE_TYPE, VR::LO, "HU".into());
        }
        obj.put(pixel_data(s, &[z]));
        // Names that sort in neither position nor instance order.
        let path = dir.join(format!("IM{:04}_{}", names[k] * 7919 % 10000, s.number));
        write(obj, s.transfer_syntax, &path);
        files.push(path);
    }
    files
}

/// Writes slice 0 of `s` as one file in transfer syntax `ts` with encapsulated pixel data that
/// is not a real codestream (for syntaxes that must be refused before decoding).
pub fn write_encapsulated(path: &Path, s: &Series, ts: &str) {
    use dicom_core::value::{PixelFragmentSequence, Value};
    let mut obj = common(s, 0);
    put(
        &mut obj,
        tags::IMAGE_POSITION_PATIENT,
        VR::DS,
        ds(&s.position(0)),
    );
    put(
        &mut obj,
        tags::IMAGE_ORIENTATION_PATIENT,
        VR::DS,
        ds(&s.orientation),
    );
    put(&mut obj, tags::PIXEL_SPACING, VR::DS, ds(&s.pixel_spacing));
    let fragments = PixelFragmentSequence::new(Vec::<u32>::new(), vec![vec![0xffu8; 64]]);
    obj.put(DataElement::new(
        tags::PIXEL_DATA,
        VR::OB,
        Value::PixelSequence(fragments),
    ));
    write(obj, ts, path);
}

/// A head-like phantom in HU at voxel (x, y, z) of an axial series (x to the patient's left,
/// y to the back, z to the head): an ellipsoidal skull around brain, a nose in front, a bright
/// marker ball by the left ear, on a neck; air elsewhere. Left, front and up tell apart.
fn head_hu(s: &Series, x: u32, y: u32, z: u32) -> i64 {
    let [nx, ny, nz] = s.dims.map(f64::from);
    // Millimetres from the centre of the head (which sits in the upper part of the stack).
    let [sy, sx] = s.pixel_spacing;
    let px = (f64::from(x) + 0.5 - nx / 2.0) * sx;
    let py = (f64::from(y) + 0.5 - ny / 2.0) * sy;
    let pz = (f64::from(z) + 0.5 - nz * 0.6) * s.slice_spacing;
    let (a, b, c) = (70.0, 85.0, 90.0);
    let r = ((px / a).powi(2) + (py / b).powi(2) + (pz / c).powi(2)).sqrt();
    let ear = ((px - 72.0).powi(2) + py.powi(2) + (pz + 5.0).powi(2)).sqrt();
    let nose =
        ((px / 12.0).powi(2) + ((py + 88.0) / 14.0).powi(2) + ((pz + 15.0) / 25.0).powi(2)).sqrt();
    let neck = (px / 40.0).powi(2) + (py / 45.0).powi(2) < 1.0 && pz < -60.0;
    if ear < 9.0 {
        1500
    } else if r < 0.88 {
        35
    } else if r < 0.97 {
        1200
    } else if r < 1.0 || nose < 1.0 || neck {
        40
    } else {
        -1000
    }
}
