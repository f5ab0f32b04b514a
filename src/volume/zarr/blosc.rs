//! Blosc 1 frames: the 16-byte header, the block offsets, per block one stream or `typesize`
//! split streams, each LZ4, Zstandard or zlib (or stored), then the byte or bit shuffle
//! undone. Written from the Blosc chunk-format description; blosclz and snappy frames are
//! refused by name. The writer's side ([`encode`]) shuffles, compresses each block as one
//! stream (`DONT_SPLIT`), stores a block that does not shrink, and stores the whole frame when
//! compressing does not pay.

use std::io::{Read, Write};

/// Blosc's settings as the array metadata gives them: decoding reads the frame header
/// instead, so these only describe (for `info`) and drive the writer.
#[derive(Clone, Debug, PartialEq)]
pub struct Settings {
    /// The inner codec: `lz4`, `zstd`, `zlib` (written and read), `blosclz`, `snappy`, ...
    pub cname: String,
    /// The compression level (0 to 9; LZ4 here has one level).
    pub clevel: i32,
    /// The shuffle before compressing.
    pub shuffle: Shuffle,
}

/// Blosc's shuffle filter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shuffle {
    /// None.
    None,
    /// Byte shuffle: byte 0 of every element, then byte 1, ...
    Byte,
    /// Bit shuffle: bit planes.
    Bit,
}

impl Shuffle {
    /// The v3 metadata's name.
    pub fn v3_name(self) -> &'static str {
        match self {
            Shuffle::None => "noshuffle",
            Shuffle::Byte => "shuffle",
            Shuffle::Bit => "bitshuffle",
        }
    }
}

impl Settings {
    /// From a v2 `compressor` or v3 `configuration` object (absent keys: lz4, 5, shuffle).
    pub fn from_json(v: &serde_json::Value) -> Settings {
        let cname = v.get("cname").and_then(|c| c.as_str()).unwrap_or("lz4");
        let shuffle = match v.get("shuffle") {
            Some(serde_json::Value::String(s)) => match s.as_str() {
                "noshuffle" => Shuffle::None,
                "bitshuffle" => Shuffle::Bit,
                _ => Shuffle::Byte,
            },
            Some(n) => match n.as_i64() {
                Some(0) => Shuffle::None,
                Some(2) => Shuffle::Bit,
                _ => Shuffle::Byte,
            },
            None => Shuffle::Byte,
        };
        Settings {
            cname: cname.to_string(),
            clevel: v
                .get("clevel")
                .and_then(|c| c.as_i64())
                .unwrap_or(5)
                .clamp(0, 9) as i32,
            shuffle,
        }
    }

    /// The inner codec's number in the frame flags, for the codecs the writer writes.
    fn code(&self) -> Option<u8> {
        match self.cname.as_str() {
            "lz4" => Some(1),
            "zlib" => Some(3),
            "zstd" => Some(4),
            _ => None,
        }
    }

    /// Whether [`encode`] writes this inner codec.
    pub fn writable(&self) -> bool {
        self.code().is_some()
    }
}

const HEADER: usize = 16;
const DOSHUFFLE: u8 = 0x01;
const MEMCPYED: u8 = 0x02;
const DOBITSHUFFLE: u8 = 0x04;
const DODELTA: u8 = 0x08;
const DONT_SPLIT: u8 = 0x10;

fn u32_at(b: &[u8], at: usize) -> Result<usize, String> {
    b.get(at..at + 4)
        .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]) as usize)
        .ok_or_else(|| format!("blosc frame truncated at byte {at}"))
}

/// Decodes one Blosc frame holding at most `max_out` bytes.
///
/// # Errors
/// A message for a malformed or truncated frame, an unsupported inner codec, or a frame that
/// claims more than `max_out` bytes.
pub fn decode(src: &[u8], max_out: usize) -> Result<Vec<u8>, String> {
    if src.len() < HEADER {
        return Err(format!("blosc frame of {} bytes has no header", src.len()));
    }
    let version = src[0];
    let flags = src[2];
    let typesize = usize::from(src[3]).max(1);
    let nbytes = u32_at(src, 4)?;
    let blocksize = u32_at(src, 8)?;
    let cbytes = u32_at(src, 12)?;
    if nbytes > max_out {
        return Err(format!(
            "blosc frame holds {nbytes} bytes, the chunk only {max_out}"
        ));
    }
    if cbytes > src.len() {
        return Err(format!(
            "blosc frame truncated: header says {cbytes} bytes, {} present",
            src.len()
        ));
    }
    if flags & DODELTA != 0 {
        return Err("blosc delta filter is not supported".into());
    }
    if flags & MEMCPYED != 0 {
        return src
            .get(HEADER..HEADER + nbytes)
            .map(<[u8]>::to_vec)
            .ok_or_else(|| "blosc stored frame truncated".into());
    }
    if nbytes == 0 {
        return Ok(Vec::new());
    }
    if blocksize == 0 {
        return Err("blosc block size 0".into());
    }
    let codec = flags >> 5;
    let nblocks = nbytes.div_ceil(blocksize);
    let mut out = vec![0u8; nbytes];
    let mut tmp = vec![0u8; blocksize];
    for b in 0..nblocks {
        let start = u32_at(src, HEADER + 4 * b)?;
        let bsize = blocksize.min(nbytes - b * blocksize);
        let leftover = bsize < blocksize;
        let nsplits = if flags & DONT_SPLIT == 0 && !leftover && typesize <= 16 {
            typesize
        } else {
            1
        };
        if bsize % nsplits != 0 {
            return Err("blosc block does not split evenly".into());
        }
        let part = bsize / nsplits;
        let mut at = start;
        for s in 0..nsplits {
            let csize = u32_at(src, at)?;
            at += 4;
            let stream = src
                .get(at..at + csize)
                .ok_or_else(|| format!("blosc stream of block {b} truncated"))?;
            at += csize;
            let dest = &mut tmp[s * part..(s + 1) * part];
            if csize == part {
                dest.copy_from_slice(stream);
            } else {
                inner(codec, stream, dest)?;
            }
        }
        let dest = &mut out[b * blocksize..b * blocksize + bsize];
        if flags & DOSHUFFLE != 0 && typesize > 1 {
            unshuffle(&tmp[..bsize], dest, typesize);
        } else if flags & DOBITSHUFFLE != 0
            && bsize >= typesize
            && (version > 2 || (bsize / typesize) % 8 == 0)
        {
            // Format 2 (Blosc 1) bit-shuffles only blocks of a multiple of 8 elements and
            // stores the others as they are; later formats shuffle the first multiple of 8.
            bitunshuffle(&tmp[..bsize], dest, typesize);
        } else {
            dest.copy_from_slice(&tmp[..bsize]);
        }
    }
    Ok(out)
}

/// The largest block [`encode`] writes.
const BLOCK: usize = 1 << 18;

/// Encodes `src` (elements of `typesize` bytes) as one Blosc 1 frame.
///
/// # Errors
/// A message for an inner codec the writer does not write, a `typesize` of 0 or past 255, or
/// a failing compressor.
pub fn encode(src: &[u8], typesize: usize, settings: &Settings) -> Result<Vec<u8>, String> {
    let code = settings.code().ok_or_else(|| {
        format!(
            "blosc: the writer writes lz4, zstd or zlib, not `{}`",
            settings.cname
        )
    })?;
    if typesize == 0 || typesize > 255 || u32::try_from(src.len()).is_err() {
        return Err(format!("blosc: typesize {typesize} or {} bytes", src.len()));
    }
    let mut flags = DONT_SPLIT | (code << 5);
    flags |= match settings.shuffle {
        Shuffle::None => 0,
        Shuffle::Byte if typesize > 1 => DOSHUFFLE,
        Shuffle::Byte => 0,
        Shuffle::Bit => DOBITSHUFFLE,
    };
    // Blocks hold whole groups of 8 elements, so a bit shuffle covers all but the last.
    let group = 8 * typesize;
    let blocksize = if src.len() <= BLOCK {
        src.len()
    } else {
        BLOCK / group * group
    };
    let header = |flags: u8, cbytes: usize| {
        let mut h = vec![2, 1, flags, typesize as u8];
        for v in [src.len(), blocksize, cbytes] {
            h.extend((v as u32).to_le_bytes());
        }
        h
    };
    let stored = || {
        let mut out = header(MEMCPYED | DONT_SPLIT, HEADER + src.len());
        out.extend_from_slice(src);
        out
    };
    if src.is_empty() {
        return Ok(stored());
    }
    let nblocks = src.len().div_ceil(blocksize);
    let mut out = header(flags, 0);
    out.resize(HEADER + 4 * nblocks, 0);
    let mut shuffled = vec![0u8; blocksize];
    for (b, block) in src.chunks(blocksize).enumerate() {
        let start = out.len() as u32;
        out[HEADER + 4 * b..HEADER + 4 * b + 4].copy_from_slice(&start.to_le_bytes());
        let tmp = &mut shuffled[..block.len()];
        if flags & DOSHUFFLE != 0 {
            shuffle(block, tmp, typesize);
        } else if flags & DOBITSHUFFLE != 0 && (block.len() / typesize).is_multiple_of(8) {
            // Format 2 bit-shuffles only blocks of a multiple of 8 elements (as decoding
            // expects); any other is stored as it is.
            bitshuffle(block, tmp, typesize);
        } else {
            tmp.copy_from_slice(block);
        }
        let packed = compress(code, settings.clevel, tmp)?;
        let (len, body) = if packed.len() < tmp.len() {
            (packed.len(), &packed[..])
        } else {
            (tmp.len(), &tmp[..])
        };
        out.extend((len as u32).to_le_bytes());
        out.extend_from_slice(body);
        if out.len() >= HEADER + src.len() {
            return Ok(stored());
        }
    }
    let cbytes = out.len() as u32;
    out[12..16].copy_from_slice(&cbytes.to_le_bytes());
    Ok(out)
}

/// One stream compressed by inner codec `code`.
fn compress(code: u8, level: i32, src: &[u8]) -> Result<Vec<u8>, String> {
    match code {
        1 => Ok(lz4_flex::block::compress(src)),
        3 => {
            let mut e = flate2::write::ZlibEncoder::new(
                Vec::new(),
                flate2::Compression::new(level.clamp(0, 9) as u32),
            );
            e.write_all(src).map_err(|e| format!("blosc zlib: {e}"))?;
            e.finish().map_err(|e| format!("blosc zlib: {e}"))
        }
        _ => zstd::bulk::compress(src, level).map_err(|e| format!("blosc zstd: {e}")),
    }
}

/// Byte shuffle, the inverse of [`unshuffle`].
fn shuffle(src: &[u8], dest: &mut [u8], typesize: usize) {
    let n = src.len() / typesize;
    for j in 0..typesize {
        for i in 0..n {
            dest[j * n + i] = src[i * typesize + j];
        }
    }
    let tail = n * typesize;
    dest[tail..].copy_from_slice(&src[tail..]);
}

/// Bit shuffle, the inverse of [`bitunshuffle`].
fn bitshuffle(src: &[u8], dest: &mut [u8], typesize: usize) {
    let m = (src.len() / typesize) & !7;
    let row = m / 8;
    dest[..m * typesize].fill(0);
    for i in 0..m {
        for j in 0..typesize {
            let v = src[i * typesize + j];
            for k in 0..8 {
                if v >> k & 1 == 1 {
                    dest[(j * 8 + k) * row + i / 8] |= 1 << (i % 8);
                }
            }
        }
    }
    let tail = m * typesize;
    dest[tail..].copy_from_slice(&src[tail..]);
}

/// Decompresses one stream into exactly `dest`.
fn inner(codec: u8, stream: &[u8], dest: &mut [u8]) -> Result<(), String> {
    let n = match codec {
        1 => lz4_flex::block::decompress_into(stream, dest)
            .map_err(|e| format!("blosc lz4 stream: {e}"))?,
        3 => {
            let mut z = flate2::read::ZlibDecoder::new(stream);
            let mut n = 0;
            while n < dest.len() {
                match z.read(&mut dest[n..]) {
                    Ok(0) => break,
                    Ok(k) => n += k,
                    Err(e) => return Err(format!("blosc zlib stream: {e}")),
                }
            }
            n
        }
        4 => zstd::bulk::decompress_to_buffer(stream, dest)
            .map_err(|e| format!("blosc zstd stream: {e}"))?,
        0 => return Err("blosc inner codec blosclz is not supported (use lz4 or zstd)".into()),
        2 => return Err("blosc inner codec snappy is not supported (use lz4 or zstd)".into()),
        c => return Err(format!("blosc inner codec {c} is unknown")),
    };
    if n != dest.len() {
        return Err(format!(
            "blosc stream gave {n} bytes, {} expected",
            dest.len()
        ));
    }
    Ok(())
}

/// Byte unshuffle: `src` holds byte 0 of every element, then byte 1, ...; a tail shorter than
/// an element is stored as is.
fn unshuffle(src: &[u8], dest: &mut [u8], typesize: usize) {
    let n = src.len() / typesize;
    for j in 0..typesize {
        let plane = &src[j * n..(j + 1) * n];
        for (i, &b) in plane.iter().enumerate() {
            dest[i * typesize + j] = b;
        }
    }
    let tail = n * typesize;
    dest[tail..].copy_from_slice(&src[tail..]);
}

/// Bit unshuffle: for `m` elements (a multiple of 8, the rest stored as is), `src` holds for
/// each element byte `j` and bit `k` a row of `m` bits, element `i` at bit `i % 8` of byte
/// `i / 8`.
fn bitunshuffle(src: &[u8], dest: &mut [u8], typesize: usize) {
    let m = (src.len() / typesize) & !7;
    let row = m / 8;
    dest[..m * typesize].fill(0);
    for j in 0..typesize {
        for k in 0..8 {
            let bits = &src[(j * 8 + k) * row..(j * 8 + k + 1) * row];
            for (byte, &v) in bits.iter().enumerate() {
                if v == 0 {
                    continue;
                }
                for e in 0..8 {
                    if v >> e & 1 == 1 {
                        dest[(byte * 8 + e) * typesize + j] |= 1 << k;
                    }
                }
            }
        }
    }
    let tail = m * typesize;
    dest[tail..].copy_from_slice(&src[tail..]);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A hand-made frame: 2 blocks of u16 (typesize 2), byte-shuffled, split, LZ4 streams.
    #[test]
    fn shuffled_split_lz4_frame_decodes() {
        let data: Vec<u8> = (0u16..24).flat_map(|v| (v * 300).to_le_bytes()).collect();
        let blocksize = 32;
        let mut frame = vec![2, 1, DOSHUFFLE | (1 << 5), 2];
        frame.extend((data.len() as u32).to_le_bytes());
        frame.extend((blocksize as u32).to_le_bytes());
        frame.extend([0; 4]);
        let nblocks = data.len().div_ceil(blocksize);
        let starts_at = frame.len();
        frame.extend(vec![0; 4 * nblocks]);
        for (b, block) in data.chunks(blocksize).enumerate() {
            let start = frame.len() as u32;
            frame[starts_at + 4 * b..starts_at + 4 * b + 4].copy_from_slice(&start.to_le_bytes());
            let n = block.len() / 2;
            let mut shuffled = vec![0; block.len()];
            for i in 0..n {
                shuffled[i] = block[2 * i];
                shuffled[n + i] = block[2 * i + 1];
            }
            let splits = if block.len() == blocksize { 2 } else { 1 };
            for part in shuffled.chunks(block.len() / splits) {
                let c = lz4_flex::block::compress(part);
                frame.extend((c.len() as u32).to_le_bytes());
                frame.extend(c);
            }
        }
        let len = frame.len() as u32;
        frame[12..16].copy_from_slice(&len.to_le_bytes());
        assert_eq!(decode(&frame, 1000).unwrap(), data);
        assert!(decode(&frame, 10).is_err());
        assert!(decode(&frame[..frame.len() - 3], 1000).is_err());
    }

    #[test]
    fn encoded_frames_decode_for_every_codec_and_shuffle() {
        // Smooth u16 data over several blocks and a short last one; and incompressible bytes.
        let smooth: Vec<u8> = (0..(BLOCK + 1000) as u32 / 2)
            .flat_map(|i| ((i / 7) as u16).to_le_bytes())
            .collect();
        let noise: Vec<u8> = (0..5000u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        for cname in ["lz4", "zstd", "zlib"] {
            for shuffle in [Shuffle::None, Shuffle::Byte, Shuffle::Bit] {
                let settings = Settings {
                    cname: cname.into(),
                    clevel: 5,
                    shuffle,
                };
                for data in [&smooth, &noise, &smooth[..6]] {
                    let frame = encode(data, 2, &settings).unwrap();
                    assert_eq!(decode(&frame, data.len()).unwrap(), *data, "{settings:?}");
                }
                let size = encode(&smooth, 2, &settings).unwrap().len();
                assert!(size < smooth.len() / 3, "{settings:?}: {size} bytes");
            }
        }
        let bad = Settings {
            cname: "blosclz".into(),
            clevel: 5,
            shuffle: Shuffle::Byte,
        };
        assert!(encode(&smooth, 2, &bad).unwrap_err().contains("blosclz"));
    }

    #[test]
    fn bit_unshuffle_inverts_the_bit_transpose() {
        let typesize = 2;
        let data: Vec<u8> = (0u16..16).flat_map(|v| (v * 4099).to_le_bytes()).collect();
        let m = 16;
        let mut shuffled = vec![0u8; data.len()];
        for i in 0..m {
            for j in 0..typesize {
                for k in 0..8 {
                    if data[i * typesize + j] >> k & 1 == 1 {
                        shuffled[(j * 8 + k) * (m / 8) + i / 8] |= 1 << (i % 8);
                    }
                }
            }
        }
        let mut out = vec![0; data.len()];
        bitunshuffle(&shuffled, &mut out, typesize);
        assert_eq!(out, data);
    }
}
