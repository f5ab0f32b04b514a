//! One DICOM file: a bounded pre-check of every element length, the header fields a volume
//! needs (single-frame attributes or the multi-frame functional groups), and the stored pixel
//! values decoded by `dicom-pixeldata`.
//!
//! The parsing is dicom-rs's. What this file adds is a walk over the element headers before
//! dicom-rs reads the values: dicom-rs allocates each value at its declared length, so a file
//! claiming a 4 GiB element would allocate 4 GiB. The walk (with dicom-rs's own header decoder)
//! refuses any declared length past the end of the file, so every allocation is bounded by the
//! file's size; encapsulated pixel data is bounded by [`MAX_EXPANSION`] times its compressed
//! bytes. Knows nothing of series.

use std::io::Read;
use std::path::{Path, PathBuf};

use dicom_core::{Tag, VR};
use dicom_dictionary_std::tags;
use dicom_encoding::TransferSyntaxIndex;
use dicom_encoding::decode::Decode;
use dicom_object::file::ReadPreamble;
use dicom_object::{DefaultDicomObject, InMemDicomObject, OpenFileOptions};
use dicom_pixeldata::PixelDecoder;
use dicom_transfer_syntax_registry::TransferSyntaxRegistry;

use crate::error::{Error, Result};
use crate::volume::MAX_VOXELS;

/// Bytes before the `DICM` marker.
const PREAMBLE: usize = 128;
/// Item, item delimiter and sequence delimiter tags live in group FFFE.
const ITEM: Tag = Tag(0xFFFE, 0xE000);
/// Ends an undefined-length sequence (or the encapsulated pixel data).
const SEQUENCE_DELIMITER: Tag = Tag(0xFFFE, 0xE0DD);
/// Deflated Explicit VR Little Endian: the data set is a raw deflate stream.
const DEFLATED: &str = "1.2.840.10008.1.2.1.99";
/// The largest inflated data set we accept from a deflated file (deflate tops out near 1032:1,
/// so this only bites on files over 2 MiB that inflate that far).
const MAX_INFLATED: u64 = 1 << 31;
/// Decoded pixel bytes allowed per compressed byte (RLE reaches 64:1, JPEG of a flat image a
/// few hundred to one); more means the header's size is not the data's.
pub(super) const MAX_EXPANSION: u64 = 1024;

/// True when `head` has the `DICM` marker after the 128-byte preamble.
pub fn looks_like(head: &[u8]) -> bool {
    head.len() >= PREAMBLE + 4 && &head[PREAMBLE..PREAMBLE + 4] == b"DICM"
}

/// Geometry and value scaling of one frame (a single-frame file has one).
#[derive(Clone, Debug, PartialEq)]
pub(super) struct FrameGeometry {
    /// ImagePositionPatient: LPS centre of the first pixel, mm.
    pub position: Option<[f64; 3]>,
    /// ImageOrientationPatient: the row direction (columns increase), then the column
    /// direction (rows increase).
    pub orientation: Option<[f64; 6]>,
    /// PixelSpacing: between rows, then between columns (mm).
    pub pixel_spacing: Option<[f64; 2]>,
    /// RescaleSlope, RescaleIntercept (1, 0 when absent).
    pub rescale: (f64, f64),
}

/// What one file's header says.
#[derive(Clone, Debug)]
pub(super) struct FileHeader {
    /// The file.
    pub path: PathBuf,
    /// SeriesInstanceUID (empty when absent).
    pub series_uid: String,
    /// SeriesNumber.
    pub series_number: Option<i64>,
    /// SeriesDescription.
    pub description: String,
    /// Modality (CT, MR, ...).
    pub modality: String,
    /// The transfer syntax's UID and name.
    pub transfer_syntax: (String, String),
    /// Rows and Columns.
    pub rows: u32,
    /// Columns: the x size.
    pub cols: u32,
    /// BitsAllocated, BitsStored, HighBit.
    pub bits: (u16, u16, u16),
    /// PixelRepresentation 1.
    pub signed: bool,
    /// SamplesPerPixel.
    pub samples: u16,
    /// PhotometricInterpretation.
    pub photometric: String,
    /// One per frame.
    pub frames: Vec<FrameGeometry>,
    /// The first WindowCenter/WindowWidth pair.
    pub window: Option<(f64, f64)>,
    /// SliceThickness and SpacingBetweenSlices (only used for single slices and legacy
    /// multi-frame files).
    pub thickness: Option<f64>,
    /// SpacingBetweenSlices.
    pub spacing_between: Option<f64>,
    /// RescaleType (`HU`, `US`, ...), empty when absent.
    pub rescale_type: String,
    /// True when this file had a single ImagePositionPatient for several frames: their
    /// positions were laid out along the normal by SpacingBetweenSlices.
    pub legacy_frames: bool,
}

/// Reads `path` completely and checks the element lengths (see the module docs).
fn read_checked(path: &Path) -> Result<(Vec<u8>, String)> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if !looks_like(&bytes) {
        return Err(Error::volume(
            path,
            "not a DICOM file: no `DICM` marker after the 128-byte preamble",
        ));
    }
    let bad = |reason: String| Error::volume(path, reason);
    // The file meta group: always explicit VR little endian, group 0002.
    let meta = &bytes[PREAMBLE + 4..];
    let mut rest = meta;
    let mut ts_uid = None;
    while rest.len() >= 8 && rest[..2] == [0x02, 0x00] {
        let at = PREAMBLE + 4 + meta.len() - rest.len();
        let (header, _) = dicom_encoding::decode::file_header_decoder()
            .decode_header(&mut rest)
            .map_err(|e| bad(format!("malformed file meta element at byte {at}: {e}")))?;
        let len = header.len.get().ok_or_else(|| {
            bad(format!(
                "file meta element {} at byte {at} has an undefined length",
                header.tag
            ))
        })? as usize;
        if len > rest.len() {
            return Err(bad(format!(
                "file meta element {} at byte {at} declares {len} bytes, only {} remain",
                header.tag,
                rest.len()
            )));
        }
        if header.tag == tags::TRANSFER_SYNTAX_UID {
            let uid = String::from_utf8_lossy(&rest[..len]);
            ts_uid = Some(uid.trim_end_matches(['\0', ' ']).to_string());
        }
        rest = &rest[len..];
    }
    let ts_uid =
        ts_uid.ok_or_else(|| bad("the file meta group has no TransferSyntaxUID".into()))?;
    let ts = TransferSyntaxRegistry.get(&ts_uid).ok_or_else(|| {
        bad(format!(
            "transfer syntax {ts_uid} is unknown to dicom-rs; convert the series to \
             Explicit VR Little Endian (e.g. dcmtk's `dcmconv +te`)"
        ))
    })?;
    if ts.is_unsupported() || !ts.can_decode_all() {
        return Err(bad(format!(
            "transfer syntax {} ({ts_uid}) cannot be decoded here: supported are implicit and \
             explicit VR little endian, explicit VR big endian, deflate, RLE lossless and \
             JPEG baseline, extended and lossless; convert the series first (e.g. dcmtk's \
             `dcmdjpeg` or `dcmconv +te`)",
            ts.name()
        )));
    }
    let data_start = PREAMBLE + 4 + meta.len() - rest.len();
    let inflated;
    let dataset: &[u8] = if ts_uid == DEFLATED {
        let mut out = Vec::new();
        flate2::read::DeflateDecoder::new(rest)
            .take(MAX_INFLATED + 1)
            .read_to_end(&mut out)
            .map_err(|e| bad(format!("corrupt deflated data set: {e}")))?;
        if out.len() as u64 > MAX_INFLATED {
            return Err(bad(format!(
                "the deflated data set inflates past {MAX_INFLATED} bytes"
            )));
        }
        inflated = out;
        &inflated
    } else {
        rest
    };
    let decoder = ts
        .decoder_for::<&[u8]>()
        .ok_or_else(|| bad(format!("no element decoder for {}", ts.name())))?;
    let mut rest = dataset;
    let mut in_fragments = false;
    // Fewer than 8 bytes cannot hold an element header: trailing padding, left to dicom-rs.
    while rest.len() >= 8 {
        let at = data_start + dataset.len() - rest.len();
        let (header, _) = decoder
            .decode_header(&mut rest)
            .map_err(|e| bad(format!("malformed element header at byte {at}: {e}")))?;
        let len = header.len.get().map(|l| l as usize);
        if let Some(len) = len.filter(|&l| l > rest.len()) {
            return Err(bad(format!(
                "element {} at byte {at} declares {len} bytes, only {} remain",
                header.tag,
                rest.len()
            )));
        }
        if header.tag.group() == 0xFFFE {
            // An item of encapsulated pixel data is a fragment (skipped); an item of a
            // sequence is a data set (walked into); delimiters have no value.
            if header.tag == SEQUENCE_DELIMITER {
                in_fragments = false;
            } else if header.tag == ITEM && in_fragments {
                rest = &rest[len.unwrap_or(0)..];
            }
            continue;
        }
        match len {
            None if header.tag == tags::PIXEL_DATA => in_fragments = true,
            // Undefined lengths and sequences: walk into them.
            None => {}
            Some(_) if header.vr == VR::SQ => {}
            Some(len) => rest = &rest[len..],
        }
    }
    drop(decoder);
    Ok((bytes, ts_uid))
}

/// Parses `bytes` (checked by [`read_checked`]) with dicom-rs, up to the pixel data or all of it.
fn parse(path: &Path, bytes: &[u8], pixels: bool) -> Result<DefaultDicomObject> {
    let mut options = OpenFileOptions::new().read_preamble(ReadPreamble::Never);
    if !pixels {
        options = options.read_until(tags::PIXEL_DATA);
    }
    options
        .from_reader(&bytes[PREAMBLE..])
        .map_err(|e| Error::volume(path, format!("cannot parse DICOM: {e}")))
}

/// The first element `tag` in `obj`, as a trimmed string (empty when absent).
fn text(obj: &InMemDicomObject, tag: Tag) -> String {
    obj.element_opt(tag)
        .ok()
        .flatten()
        .and_then(|e| e.to_str().ok().map(|s| s.trim().to_string()))
        .unwrap_or_default()
}

/// `tag`'s numbers, or `None` when absent, unreadable or not finite.
fn numbers(obj: &InMemDicomObject, tag: Tag) -> Option<Vec<f64>> {
    let v = obj
        .element_opt(tag)
        .ok()
        .flatten()?
        .to_multi_float64()
        .ok()?;
    v.iter().all(|x| x.is_finite()).then_some(v)
}

/// Exactly `N` numbers of `tag`; an error when present with another count.
fn fixed<const N: usize>(
    path: &Path,
    obj: &InMemDicomObject,
    tag: Tag,
) -> Result<Option<[f64; N]>> {
    match numbers(obj, tag) {
        None => Ok(None),
        Some(v) => v.try_into().map(Some).map_err(|v: Vec<f64>| {
            Error::volume(
                path,
                format!("{tag} holds {} numbers, expected {N}", v.len()),
            )
        }),
    }
}

/// An unsigned integer attribute, `None` when absent.
fn unsigned(path: &Path, obj: &InMemDicomObject, tag: Tag, name: &str) -> Result<Option<u32>> {
    match obj.element_opt(tag).ok().flatten() {
        None => Ok(None),
        Some(e) => e
            .to_int::<u32>()
            .map(Some)
            .map_err(|_| Error::volume(path, format!("{name} is not a non-negative integer"))),
    }
}

/// The first item of sequence `seq` in `obj`.
fn first_item(obj: &InMemDicomObject, seq: Tag) -> Option<&InMemDicomObject> {
    obj.element_opt(seq).ok().flatten()?.items()?.first()
}

/// Attribute `tag` from the functional group `group` (per-frame first, then shared), else
/// from the top level.
fn grouped<'a>(
    top: &'a InMemDicomObject,
    per_frame: Option<&'a InMemDicomObject>,
    shared: Option<&'a InMemDicomObject>,
    group: Tag,
) -> impl Fn(Tag) -> &'a InMemDicomObject {
    move |tag| {
        [per_frame, shared]
            .into_iter()
            .flatten()
            .filter_map(|g| first_item(g, group))
            .find(|item| item.element_opt(tag).ok().flatten().is_some())
            .unwrap_or(top)
    }
}

/// Reads the header of one file (not its pixel data); `None` for a DICOM file that holds no
/// image (a DICOMDIR, a report: no Rows, Columns or BitsAllocated).
///
/// # Errors
/// [`Error::Io`] when it cannot be read; [`Error::Volume`] naming it for a malformed file, an
/// unsupported transfer syntax, or inconsistent frame attributes.
pub(super) fn read_header(path: &Path) -> Result<Option<FileHeader>> {
    let (bytes, ts_uid) = read_checked(path)?;
    let obj = parse(path, &bytes, false)?;
    let top: &InMemDicomObject = &obj;
    let bad = |reason: String| Error::volume(path, reason);
    let rows = unsigned(path, top, tags::ROWS, "Rows")?;
    let cols = unsigned(path, top, tags::COLUMNS, "Columns")?;
    let bits_allocated = unsigned(path, top, tags::BITS_ALLOCATED, "BitsAllocated")?;
    let (Some(rows), Some(cols), Some(bits_allocated)) = (rows, cols, bits_allocated) else {
        return Ok(None);
    };
    let frame_count = match text(top, tags::NUMBER_OF_FRAMES) {
        t if t.is_empty() => 1,
        t => t
            .parse::<u32>()
            .ok()
            .filter(|&n| n > 0)
            .ok_or_else(|| bad(format!("NumberOfFrames `{t}` is not a positive integer")))?,
    };
    let voxels = u64::from(rows) * u64::from(cols) * u64::from(frame_count);
    // Bound the frame list and the decode by what the file can hold (module docs).
    let held = bytes.len() as u64 * MAX_EXPANSION;
    if voxels > MAX_VOXELS || u64::from(frame_count) > bytes.len() as u64 || voxels > held {
        return Err(bad(format!(
            "{cols}x{rows} pixels times {frame_count} frames is more than a {}-byte file can \
             hold (or than {MAX_VOXELS} voxels)",
            bytes.len()
        )));
    }
    let shared = first_item(top, tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE);
    let per_frame: Vec<&InMemDicomObject> = top
        .element_opt(tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE)
        .ok()
        .flatten()
        .and_then(|e| e.items())
        .map(|items| items.iter().collect())
        .unwrap_or_default();
    if !per_frame.is_empty() && per_frame.len() != frame_count as usize {
        return Err(bad(format!(
            "PerFrameFunctionalGroupsSequence has {} items for {frame_count} frames",
            per_frame.len()
        )));
    }
    let mut frames = Vec::with_capacity(frame_count.min(1 << 16) as usize);
    for f in 0..frame_count as usize {
        let pf = per_frame.get(f).copied();
        let position = grouped(top, pf, shared, tags::PLANE_POSITION_SEQUENCE);
        let orientation = grouped(top, pf, shared, tags::PLANE_ORIENTATION_SEQUENCE);
        let measures = grouped(top, pf, shared, tags::PIXEL_MEASURES_SEQUENCE);
        let values = grouped(top, pf, shared, tags::PIXEL_VALUE_TRANSFORMATION_SEQUENCE);
        let one = |t: Tag| fixed::<1>(path, values(t), t);
        let slope = one(tags::RESCALE_SLOPE)?.map_or(1.0, |[v]| v);
        let intercept = one(tags::RESCALE_INTERCEPT)?.map_or(0.0, |[v]| v);
        if slope == 0.0 {
            return Err(bad("RescaleSlope is 0".into()));
        }
        frames.push(FrameGeometry {
            position: fixed(
                path,
                position(tags::IMAGE_POSITION_PATIENT),
                tags::IMAGE_POSITION_PATIENT,
            )?,
            orientation: fixed(
                path,
                orientation(tags::IMAGE_ORIENTATION_PATIENT),
                tags::IMAGE_ORIENTATION_PATIENT,
            )?,
            pixel_spacing: fixed(path, measures(tags::PIXEL_SPACING), tags::PIXEL_SPACING)?,
            rescale: (slope, intercept),
        });
    }
    let measures = grouped(
        top,
        per_frame.first().copied(),
        shared,
        tags::PIXEL_MEASURES_SEQUENCE,
    );
    let first = |t: Tag| numbers(measures(t), t).and_then(|v| v.first().copied());
    let thickness = first(tags::SLICE_THICKNESS);
    let spacing_between = first(tags::SPACING_BETWEEN_SLICES).filter(|s| *s > 0.0);
    // A legacy multi-frame file (one position for all frames): lay the frames out along the
    // normal by SpacingBetweenSlices, the only spacing such a file states.
    let legacy_frames = frame_count > 1 && per_frame.is_empty();
    if legacy_frames && let (Some(p), Some(o)) = (frames[0].position, frames[0].orientation) {
        let step = spacing_between.ok_or_else(|| {
            bad(format!(
                "{frame_count} frames share one ImagePositionPatient and there is no \
                 SpacingBetweenSlices to place them"
            ))
        })?;
        let n = super::vector::normal(&o);
        for (k, frame) in frames.iter_mut().enumerate() {
            frame.position = Some([0, 1, 2].map(|i| p[i] + k as f64 * step * n[i]));
        }
    }
    let window = {
        let voi = grouped(
            top,
            per_frame.first().copied(),
            shared,
            tags::FRAME_VOILUT_SEQUENCE,
        );
        match (
            numbers(voi(tags::WINDOW_CENTER), tags::WINDOW_CENTER),
            numbers(voi(tags::WINDOW_WIDTH), tags::WINDOW_WIDTH),
        ) {
            (Some(c), Some(w)) if !c.is_empty() && !w.is_empty() && w[0] > 0.0 => {
                Some((c[0], w[0]))
            }
            _ => None,
        }
    };
    let bits_stored =
        unsigned(path, top, tags::BITS_STORED, "BitsStored")?.unwrap_or(bits_allocated);
    let high_bit =
        unsigned(path, top, tags::HIGH_BIT, "HighBit")?.unwrap_or(bits_stored.saturating_sub(1));
    if ![8, 16, 32].contains(&bits_allocated)
        || !(1..=bits_allocated).contains(&bits_stored)
        || high_bit >= bits_allocated
        || high_bit + 1 < bits_stored
    {
        return Err(bad(format!(
            "BitsAllocated {bits_allocated}, BitsStored {bits_stored}, HighBit {high_bit}: \
             need 8, 16 or 32 bits allocated and BitsStored - 1 <= HighBit < BitsAllocated"
        )));
    }
    let narrow = |v: u32| u16::try_from(v).unwrap_or(u16::MAX);
    let ts_name = TransferSyntaxRegistry
        .get(&ts_uid)
        .map_or_else(String::new, |ts| ts.name().to_string());
    Ok(Some(FileHeader {
        path: path.to_path_buf(),
        series_uid: text(top, tags::SERIES_INSTANCE_UID),
        series_number: text(top, tags::SERIES_NUMBER).parse().ok(),
        description: text(top, tags::SERIES_DESCRIPTION),
        modality: text(top, tags::MODALITY),
        transfer_syntax: (ts_uid, ts_name),
        rows,
        cols,
        bits: (
            narrow(bits_allocated),
            narrow(bits_stored),
            narrow(high_bit),
        ),
        signed: unsigned(path, top, tags::PIXEL_REPRESENTATION, "PixelRepresentation")? == Some(1),
        samples: narrow(
            unsigned(path, top, tags::SAMPLES_PER_PIXEL, "SamplesPerPixel")?.unwrap_or(1),
        ),
        photometric: text(top, tags::PHOTOMETRIC_INTERPRETATION),
        frames,
        window,
        thickness,
        spacing_between,
        rescale_type: text(top, tags::RESCALE_TYPE),
        legacy_frames,
    }))
}

/// The stored pixel values of every frame of `header.path` (frames in file order, x fastest),
/// sign-extended from BitsStored, before any rescale; as f32, exact up to 24 bits (32-bit data
/// keeps its 24 leading bits).
///
/// # Errors
/// [`Error::Volume`] naming the file when it changed since its header was read, when the pixel
/// data is shorter than Rows x Columns x frames, or when the codec fails.
pub(super) fn read_stored(header: &FileHeader) -> Result<Vec<f32>> {
    let path = header.path.as_path();
    let bad = |reason: String| Error::volume(path, reason);
    let (bytes, _) = read_checked(path)?;
    let obj = parse(path, &bytes, true)?;
    let (allocated, stored, high) = header.bits;
    let frames = header.frames.len() as u64;
    let count = u64::from(header.rows) * u64::from(header.cols) * frames;
    let needed = count * u64::from(allocated / 8);
    let pixel_data = obj
        .element_opt(tags::PIXEL_DATA)
        .ok()
        .flatten()
        .ok_or_else(|| bad("no PixelData".into()))?;
    // Bound what the codec will allocate by what the file holds (module docs).
    let held: u64 = match pixel_data.value().fragments() {
        Some(fragments) => fragments.iter().map(|f| f.len() as u64).sum::<u64>() * MAX_EXPANSION,
        None => pixel_data.to_bytes().map_or(0, |b| b.len() as u64),
    };
    if needed > held {
        return Err(bad(format!(
            "PixelData holds too few bytes for {}x{} pixels x {frames} frames of {allocated} bits",
            header.cols, header.rows
        )));
    }
    let decoded = obj.decode_pixel_data().map_err(|e| {
        bad(format!(
            "cannot decode the pixel data ({}): {e}",
            header.transfer_syntax.1
        ))
    })?;
    let data = decoded.data();
    if (data.len() as u64) < needed {
        return Err(bad(format!(
            "decoded pixel data has {} bytes, {needed} expected",
            data.len()
        )));
    }
    let shift = u32::from(high + 1).saturating_sub(u32::from(stored));
    let mask: u32 = if stored >= 32 {
        u32::MAX
    } else {
        (1u32 << stored) - 1
    };
    let sign_bit = 1u32 << (stored.clamp(1, 32) - 1);
    let value = |raw: u32| -> f32 {
        let v = (raw >> shift) & mask;
        if header.signed && v & sign_bit != 0 {
            // Two's complement in `stored` bits: the value minus 2^stored.
            (i64::from(v) - (1i64 << stored.min(32))) as f32
        } else {
            v as f32
        }
    };
    let count = count as usize;
    let out = match allocated {
        8 => data[..count].iter().map(|&b| value(u32::from(b))).collect(),
        16 => data[..count * 2]
            .chunks_exact(2)
            .map(|c| value(u32::from(u16::from_ne_bytes([c[0], c[1]]))))
            .collect(),
        32 => data[..count * 4]
            .chunks_exact(4)
            .map(|c| value(u32::from_ne_bytes([c[0], c[1], c[2], c[3]])))
            .collect(),
        _ => return Err(bad(format!("BitsAllocated {allocated} is not 8, 16 or 32"))),
    };
    Ok(out)
}
