//! Stefan Roettger's DDS ("differential data stream") codec, which wraps most PVM files.
//!
//! A file is an 8-byte magic, `DDS v3d\n` or `DDS v3e\n`, then one MSB-first bit stream (bits
//! past the end read as zero):
//!
//! - 2 bits `skip - 1` and 16 bits `strip - 1`;
//! - runs: 7 bits of run length `n` (0 ends the stream), 3 bits of width code `c` (the width is
//!   `b = 0` for `c = 0`, else `c + 1`, so 0 or 2..=8), then `n` residuals of `b` bits each. A
//!   residual `r` adds `r - 2^b / 2` to the running byte value, modulo 256. Past the first
//!   `strip` bytes the running value is also pushed by the difference of the two bytes one strip
//!   back (`out[i - strip] - out[i - strip - 1]`): the previous scan line predicts the slope.
//! - The decoded bytes are in *interleaved* order: for `skip = 2` (16-bit voxels) all high bytes
//!   come first, then all low bytes. Version `v3d` interleaves the whole stream at once; `v3e`
//!   does it in chunks of `skip * 2^24` bytes (the last chunk shorter).
//!
//! This module only turns bytes into bytes; the PVM header inside is [`super::pvm`]'s business.

use std::path::Path;

use crate::error::{Error, Result};

/// The magic of the whole-stream interleaved version.
pub const MAGIC_V3D: &[u8; 8] = b"DDS v3d\n";
/// The magic of the chunk-interleaved version.
pub const MAGIC_V3E: &[u8; 8] = b"DDS v3e\n";
/// The chunk length (in units of `skip` bytes) of version `v3e`.
const V3E_BLOCK: usize = 1 << 24;
/// Bits of a run length.
const RUN_BITS: u32 = 7;
/// The largest decoded stream we accept: the original codec counts bytes in 32 bits.
const MAX_DECODED: u64 = u32::MAX as u64;

/// An MSB-first bit reader over bytes; bits past the end read as zero.
#[derive(Debug)]
pub struct BitReader<'a> {
    data: &'a [u8],
    /// Index of the next byte to load into `acc`.
    next: usize,
    /// Loaded bits not yet consumed, right-aligned; only the low `avail` bits are set.
    acc: u64,
    avail: u32,
}

impl<'a> BitReader<'a> {
    /// A reader at the first bit of `data`.
    pub fn new(data: &'a [u8]) -> Self {
        BitReader {
            data,
            next: 0,
            acc: 0,
            avail: 0,
        }
    }

    /// Reads `n <= 32` bits as an unsigned number, first bit most significant.
    pub fn read(&mut self, n: u32) -> u32 {
        let n = n.min(32);
        if n == 0 {
            return 0;
        }
        while self.avail < n {
            let byte = self.data.get(self.next).copied().unwrap_or(0);
            self.next = self.next.saturating_add(1);
            self.acc = (self.acc << 8) | u64::from(byte);
            self.avail += 8;
        }
        self.avail -= n;
        let value = (self.acc >> self.avail) & ((1u64 << n) - 1);
        self.acc &= (1u64 << self.avail) - 1;
        value as u32
    }

    /// Bits consumed so far.
    pub fn position(&self) -> u64 {
        (self.next as u64) * 8 - u64::from(self.avail)
    }

    /// Bits in the underlying data.
    pub fn len_bits(&self) -> u64 {
        self.data.len() as u64 * 8
    }
}

/// Which DDS version a file is, from its first bytes: `Some(false)` for `v3d`, `Some(true)` for
/// `v3e`, `None` when it is not DDS at all.
///
/// # Errors
/// [`Error::Volume`] when the file starts `DDS ` but names another version.
pub fn version(path: &Path, bytes: &[u8]) -> Result<Option<bool>> {
    if bytes.starts_with(MAGIC_V3D) {
        Ok(Some(false))
    } else if bytes.starts_with(MAGIC_V3E) {
        Ok(Some(true))
    } else if bytes.starts_with(b"DDS ") {
        let head: String = bytes[..bytes.len().min(8)]
            .iter()
            .map(|&b| char::from(b).escape_default().to_string())
            .collect();
        Err(Error::volume(
            path,
            format!("unknown DDS version `{head}` (only `DDS v3d` and `DDS v3e` exist)"),
        ))
    } else {
        Ok(None)
    }
}

/// Decodes a whole DDS file (magic included) into its payload bytes.
///
/// The output never exceeds what the input could encode (each 10-bit run header yields at most
/// 127 bytes), so a corrupt stream cannot make us allocate much more than its own size allows.
///
/// # Errors
/// [`Error::Volume`] for an unknown version, an empty stream, or a stream that ends before its
/// end marker.
pub fn decode(path: &Path, file: &[u8]) -> Result<Vec<u8>> {
    let v3e = version(path, file)?.ok_or_else(|| Error::volume(path, "not a DDS file"))?;
    let body = &file[MAGIC_V3D.len()..];
    let mut bits = BitReader::new(body);
    let skip = bits.read(2) as usize + 1;
    let strip = bits.read(16) as usize + 1;
    let max_runs = bits.len_bits() / u64::from(RUN_BITS + 3) + 1;
    let cap = max_runs.saturating_mul(127).min(MAX_DECODED);
    let mut out: Vec<u8> = Vec::with_capacity(body.len().saturating_mul(4).min(cap as usize));
    let mut act: i32 = 0;
    loop {
        let run_start = bits.position();
        let run = bits.read(RUN_BITS) as usize;
        if run == 0 {
            if run_start > bits.len_bits() {
                return Err(Error::volume(
                    path,
                    format!(
                        "truncated: DDS stream ends without its end marker after {} bytes",
                        out.len()
                    ),
                ));
            }
            break;
        }
        if out.len() as u64 + run as u64 > cap {
            return Err(Error::volume(
                path,
                format!("DDS stream decodes to more than {cap} bytes"),
            ));
        }
        let code = bits.read(3);
        let width = if code == 0 { 0 } else { code + 1 };
        let half = (1i32 << width) / 2;
        for _ in 0..run {
            let residual = bits.read(width) as i32 - half;
            let i = out.len();
            let slope = if strip > 1 && i > strip {
                i32::from(out[i - strip]) - i32::from(out[i - strip - 1])
            } else {
                0
            };
            act = (act + slope + residual).rem_euclid(256);
            out.push(act as u8);
        }
    }
    if out.is_empty() {
        return Err(Error::volume(path, "DDS stream is empty"));
    }
    let block = if v3e { V3E_BLOCK } else { 0 };
    Ok(restore_interleave(out, skip, block))
}

/// Undoes the codec's byte interleave (see the module doc); `block = 0` means one chunk.
fn restore_interleave(data: Vec<u8>, skip: usize, block: usize) -> Vec<u8> {
    if skip <= 1 {
        return data;
    }
    let chunk = if block == 0 {
        data.len()
    } else {
        skip.saturating_mul(block)
    };
    let mut out = vec![0u8; data.len()];
    for (src, dst) in data.chunks(chunk.max(1)).zip(out.chunks_mut(chunk.max(1))) {
        let mut from = src.iter();
        for phase in 0..skip {
            for slot in dst.iter_mut().skip(phase).step_by(skip) {
                // The phases partition `dst`, so `src` has exactly one byte per slot.
                *slot = from.next().copied().unwrap_or(0);
            }
        }
    }
    out
}

/// Applies the codec's interleave (the inverse of [`restore_interleave`]).
fn interleave(data: &[u8], skip: usize, block: usize) -> Vec<u8> {
    if skip <= 1 {
        return data.to_vec();
    }
    let chunk = if block == 0 {
        data.len()
    } else {
        skip.saturating_mul(block)
    };
    let mut out = Vec::with_capacity(data.len());
    for src in data.chunks(chunk.max(1)) {
        for phase in 0..skip {
            out.extend(src.iter().skip(phase).step_by(skip));
        }
    }
    out
}

/// An MSB-first bit writer (the encoder's half of [`BitReader`]).
#[derive(Debug, Default)]
struct BitWriter {
    out: Vec<u8>,
    acc: u64,
    used: u32,
}

impl BitWriter {
    fn write(&mut self, value: u32, n: u32) {
        if n == 0 {
            return;
        }
        self.acc = (self.acc << n) | (u64::from(value) & ((1u64 << n) - 1));
        self.used += n;
        while self.used >= 8 {
            self.used -= 8;
            self.out.push((self.acc >> self.used) as u8);
        }
        self.acc &= (1u64 << self.used) - 1;
    }

    fn finish(mut self) -> Vec<u8> {
        if self.used > 0 {
            self.out.push((self.acc << (8 - self.used)) as u8);
        }
        self.out
    }
}

/// Encodes `data` as a DDS file (magic included) with the given `skip` (1..=4, bytes per
/// voxel) and `strip` (1..=65536, bytes per scan line; 1 turns the line predictor off).
/// `v3e` picks the chunked interleave. Used by tests and a future PVM writer.
///
/// # Errors
/// [`Error::Volume`] naming `"DDS encoder"` when `skip` or `strip` is out of range.
pub fn encode(data: &[u8], skip: usize, strip: usize, v3e: bool) -> Result<Vec<u8>> {
    if !(1..=4).contains(&skip) || !(1..=65536).contains(&strip) {
        return Err(Error::volume(
            "DDS encoder",
            format!("skip {skip} must be 1..=4 and strip {strip} 1..=65536"),
        ));
    }
    let block = if v3e { V3E_BLOCK } else { 0 };
    let stream = interleave(data, skip, block);
    // Residuals, each in -128..=127, as the decoder will see them.
    let mut residuals = Vec::with_capacity(stream.len());
    let mut act: i32 = 0;
    for (i, &b) in stream.iter().enumerate() {
        let slope = if strip > 1 && i > strip {
            i32::from(stream[i - strip]) - i32::from(stream[i - strip - 1])
        } else {
            0
        };
        let r = (i32::from(b) - act - slope).rem_euclid(256);
        residuals.push(if r >= 128 { r - 256 } else { r });
        act = i32::from(b);
    }
    let width_of = |r: i32| -> u32 {
        (0..=8u32)
            .filter(|&w| w != 1)
            .find(|&w| {
                let half = (1i32 << w) / 2;
                (0..(1i32 << w)).contains(&(r + half))
            })
            .unwrap_or(8)
    };
    let mut bits = BitWriter::default();
    bits.write((skip - 1) as u32, 2);
    bits.write((strip - 1) as u32, 16);
    for run in residuals.chunks(127) {
        let width = run.iter().map(|&r| width_of(r)).max().unwrap_or(0);
        bits.write(run.len() as u32, RUN_BITS);
        bits.write(if width == 0 { 0 } else { width - 1 }, 3);
        let half = (1i32 << width) / 2;
        for &r in run {
            bits.write((r + half) as u32, width);
        }
    }
    bits.write(0, RUN_BITS);
    let mut file = if v3e { MAGIC_V3E } else { MAGIC_V3D }.to_vec();
    file.extend(bits.finish());
    Ok(file)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bit_reader_is_msb_first_and_zero_past_the_end() {
        let mut r = BitReader::new(&[0b1011_0001, 0xff]);
        assert_eq!(r.read(1), 1);
        assert_eq!(r.read(3), 0b011);
        assert_eq!(r.read(0), 0);
        assert_eq!(r.read(6), 0b00_0111);
        assert_eq!(r.position(), 10);
        assert_eq!(r.read(16), 0b1111_1100_0000_0000);
        assert_eq!(r.read(32), 0);
    }

    #[test]
    fn bit_writer_and_reader_agree() {
        let mut w = BitWriter::default();
        let values = [
            (5u32, 3u32),
            (0, 0),
            (1023, 10),
            (1, 1),
            (0xabcd, 16),
            (77, 7),
        ];
        for &(v, n) in &values {
            w.write(v, n);
        }
        let bytes = w.finish();
        let mut r = BitReader::new(&bytes);
        for &(v, n) in &values {
            assert_eq!(r.read(n), v);
        }
    }

    #[test]
    fn interleave_round_trips_with_and_without_blocks() {
        let data: Vec<u8> = (0..1001u32).map(|i| (i * 7 % 251) as u8).collect();
        for skip in 1..=4 {
            for block in [0, 1, 5, 1000] {
                let mixed = interleave(&data, skip, block);
                assert_eq!(restore_interleave(mixed, skip, block), data);
            }
        }
        assert_eq!(interleave(&[1, 2, 3, 4, 5], 2, 0), vec![1, 3, 5, 2, 4]);
    }

    #[test]
    fn encode_decode_round_trip() {
        let data: Vec<u8> = (0..5000u32)
            .map(|i| ((i % 64) * 3 + (i / 64) % 5 + i.wrapping_mul(2654435761) % 3) as u8)
            .collect();
        for (skip, strip, v3e) in [
            (1, 1, false),
            (1, 64, false),
            (2, 128, false),
            (2, 64, true),
        ] {
            let file = encode(&data, skip, strip, v3e).unwrap();
            assert_eq!(decode(Path::new("t"), &file).unwrap(), data);
        }
    }

    #[test]
    fn bad_streams_are_errors() {
        let p = Path::new("t");
        assert!(
            decode(p, b"DDS v3f\nxxxx")
                .unwrap_err()
                .to_string()
                .contains("unknown DDS")
        );
        assert!(
            decode(p, b"DDS v3d\n")
                .unwrap_err()
                .to_string()
                .contains("truncated")
        );
        let data: Vec<u8> = (0..1000u32).map(|i| (i * 37 % 251) as u8).collect();
        let file = encode(&data, 1, 1, false).unwrap();
        let e = decode(p, &file[..file.len() / 2]);
        assert!(e.is_err() || e.unwrap().len() < 1000);
    }
}
