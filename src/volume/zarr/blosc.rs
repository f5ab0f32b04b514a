//! Blosc 1 frames, decoding only: the 16-byte header, the block offsets, per block one stream
//! or `typesize` split streams, each LZ4, Zstandard or zlib (or stored), then the byte or bit
//! shuffle undone. Written from the Blosc chunk-format description; blosclz and snappy frames
//! are refused by name.

use std::io::Read;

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
