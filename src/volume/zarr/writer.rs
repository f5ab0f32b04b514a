//! Writes OME-Zarr: 0.5 on Zarr v3 (default: 64³ chunks in 256³ shards, zstd) or 0.4 on Zarr
//! v2 (`zarr: 2`, unsharded), levels to SPEC §8's coarsest by [`halve`], 3D `zyx` arrays of the
//! source's precision (uint8 or uint16), spacing doubled per level with the half-voxel
//! translation the mean rule implies.
//!
//! Memory is bounded by slabs: level 0 is read from the source one slab of `slab` z-rows at a
//! time (the shard side, or the chunk side unsharded), written, halved into the next level's
//! pending rows, and so on down; each level holds at most two slabs. Shards (or chunks) of a
//! slab are encoded on every core. Everything goes into a temporary folder beside the output,
//! renamed into place at the end.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde_json::json;

use super::blosc::Shuffle;
use super::codecs;
use super::metadata::Compressor;
use super::sharding::{self, Entry};
use crate::error::{Error, Result};
use crate::volume::Voxels;
use crate::volume::bricks::{BrickSource, Precision, Region, halve, level_dims};

/// What to write.
#[derive(Clone, Debug, PartialEq)]
pub struct WriteOptions {
    /// 3 (OME-Zarr 0.5) or 2 (0.4).
    pub zarr: u8,
    /// The chunk side.
    pub chunk: u32,
    /// The shard side (a multiple of `chunk`); `None`: unsharded.
    pub shard: Option<u32>,
    /// The bytes codec (`None`: stored).
    pub codec: Option<Compressor>,
    /// At most this many levels (SPEC §8's count when `None`).
    pub levels: Option<usize>,
}

impl Default for WriteOptions {
    fn default() -> Self {
        WriteOptions {
            zarr: 3,
            chunk: 64,
            shard: Some(256),
            codec: Some(Compressor::Zstd(3)),
            levels: None,
        }
    }
}

impl WriteOptions {
    /// Checks the combination; errors name the flag.
    ///
    /// # Errors
    /// [`Error::Volume`] naming `out` for an odd or zero chunk side, a shard side that is not a
    /// multiple of it, sharding with Zarr v2, or blosc.
    pub fn check(&self, out: &Path) -> Result<()> {
        let bad = |why: String| Err(Error::volume(out, why));
        if self.chunk < 2 || !self.chunk.is_multiple_of(2) || self.chunk > 1024 {
            return bad(format!(
                "--chunks {}: an even side in [2, 1024]",
                self.chunk
            ));
        }
        if let Some(s) = self.shard {
            if s % self.chunk != 0 || s > 4096 {
                return bad(format!(
                    "--shard {s}: a multiple of the chunk side {} up to 4096",
                    self.chunk
                ));
            }
            if self.zarr == 2 {
                return bad("--shard: Zarr v2 (--zarr 2) has no sharding; pass --shard 0".into());
            }
        }
        if !matches!(self.zarr, 2 | 3) {
            return bad(format!("--zarr {}: 2 or 3", self.zarr));
        }
        if self.levels == Some(0) {
            return bad("--levels 0: at least 1".into());
        }
        if self.zarr == 3 && matches!(self.codec, Some(Compressor::Zlib(_))) {
            return bad("--codec zlib: Zarr v2 only (v3 has gzip)".into());
        }
        match &self.codec {
            Some(Compressor::Crc32c) => {
                return bad("--codec: zstd, gzip, zlib, blosc or none".into());
            }
            Some(Compressor::Blosc(b)) if !b.writable() => {
                return bad(format!(
                    "--codec blosc:{}: blosc:lz4, blosc:zstd or blosc:zlib",
                    b.cname
                ));
            }
            _ => {}
        }
        Ok(())
    }

    fn slab(&self) -> u32 {
        self.shard.unwrap_or(self.chunk)
    }
}

/// One level being written: its dims and the z-rows received but not yet written.
struct Pending {
    dims: [u32; 3],
    z0: u32,
    rows: Voxels,
}

fn plane(dims: [u32; 3]) -> usize {
    dims[0] as usize * dims[1] as usize
}

fn z_rows(p: &Pending) -> u32 {
    (p.rows.len() / plane(p.dims)) as u32
}

fn append(a: &mut Voxels, b: Voxels) {
    match (a, b) {
        (Voxels::U8(a), Voxels::U8(b)) => a.extend(b),
        (Voxels::U16(a), Voxels::U16(b)) => a.extend(b),
        (Voxels::U8(a), Voxels::U16(b)) => a.extend(b.iter().map(|&v| v as u8)),
        (Voxels::U16(a), Voxels::U8(b)) => a.extend(b.iter().map(|&v| u16::from(v))),
    }
}

fn split_rows(v: &mut Voxels, at: usize) -> Voxels {
    match v {
        Voxels::U8(a) => {
            let rest = a.split_off(at);
            Voxels::U8(std::mem::replace(a, rest))
        }
        Voxels::U16(a) => {
            let rest = a.split_off(at);
            Voxels::U16(std::mem::replace(a, rest))
        }
    }
}

/// Writes `source`'s level 0 and its halvings to `out` (which must not exist); `progress` gets
/// the fraction of level 0 done.
///
/// # Errors
/// [`Error::Volume`] for bad options or a failed read; [`Error::Io`] for a failed write.
pub fn write(
    source: &dyn BrickSource,
    out: &Path,
    options: &WriteOptions,
    progress: &mut dyn FnMut(f64),
) -> Result<()> {
    options.check(out)?;
    let dims0 = source.levels()[0];
    let mut all = level_dims(dims0);
    if let Some(n) = options.levels {
        all.truncate(n);
    }
    let dir = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = out
        .file_name()
        .ok_or_else(|| Error::volume(out, "no file name"))?
        .to_string_lossy()
        .into_owned();
    let tmp = dir.join(format!(".{name}.vkvol-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let result = write_into(source, &tmp, &all, options, progress);
    if let Err(e) = result {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    // An existing output (the caller checked --force) is moved aside, then removed.
    let old = dir.join(format!(".{name}.vkvol-old-{}", std::process::id()));
    let replaced = out.exists();
    if replaced {
        std::fs::rename(out, &old).map_err(|e| Error::io(out, e))?;
    }
    let renamed = std::fs::rename(&tmp, out);
    if let Err(e) = renamed {
        let _ = std::fs::remove_dir_all(&tmp);
        if replaced {
            let _ = std::fs::rename(&old, out);
        }
        return Err(Error::io(out, e));
    }
    if replaced {
        let removed = std::fs::remove_dir_all(&old).or_else(|_| std::fs::remove_file(&old));
        removed.map_err(|e| Error::io(&old, e))?;
    }
    Ok(())
}

fn mkdir(p: &Path) -> Result<()> {
    std::fs::create_dir_all(p).map_err(|e| Error::io(p, e))
}

fn write_file(p: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(parent) = p.parent() {
        mkdir(parent)?;
    }
    std::fs::write(p, bytes).map_err(|e| Error::io(p, e))
}

fn write_into(
    source: &dyn BrickSource,
    root: &Path,
    all: &[[u32; 3]],
    options: &WriteOptions,
    progress: &mut dyn FnMut(f64),
) -> Result<()> {
    mkdir(root)?;
    let precision = source.precision();
    write_metadata(root, all, source.spacing(), precision, options)?;
    let slab = options.slab();
    let mut pending: Vec<Pending> = all
        .iter()
        .map(|&dims| Pending {
            dims,
            z0: 0,
            rows: precision.buffer(0),
        })
        .collect();
    let nz = all[0][2];
    let mut z = 0;
    while z < nz {
        let t = slab.min(nz - z);
        let region = Region {
            level: 0,
            origin: [0, 0, i64::from(z)],
            size: [all[0][0], all[0][1], t],
        };
        let mut rows = precision.buffer(0);
        source.read_region(&region, &mut rows)?;
        push(root, &mut pending, 0, rows, options)?;
        z += t;
        progress(f64::from(z) / f64::from(nz));
    }
    Ok(())
}

/// Adds z-rows to level `l`, writing every full slab (and the rest at the level's end) and
/// passing its halving down.
fn push(
    root: &Path,
    pending: &mut [Pending],
    l: usize,
    rows: Voxels,
    options: &WriteOptions,
) -> Result<()> {
    append(&mut pending[l].rows, rows);
    let slab = options.slab();
    loop {
        let p = &mut pending[l];
        let have = z_rows(p);
        let end = p.z0 + have == p.dims[2];
        if have == 0 || (have < slab && !end) {
            return Ok(());
        }
        let t = have.min(slab);
        let dims = p.dims;
        let z0 = p.z0;
        let cut = split_rows(&mut p.rows, t as usize * plane(dims));
        p.z0 += t;
        write_slab(root, l, dims, z0, t, &cut, options)?;
        if l + 1 < pending.len() {
            let (_, half) = halve([dims[0], dims[1], t], &cut);
            push(root, pending, l + 1, half, options)?;
        }
    }
}

/// Writes the shards (or chunks) of z-rows `z0 .. z0 + t` of level `l`.
fn write_slab(
    root: &Path,
    l: usize,
    dims: [u32; 3],
    z0: u32,
    t: u32,
    rows: &Voxels,
    options: &WriteOptions,
) -> Result<()> {
    let outer = options.slab();
    let grid = [dims[0].div_ceil(outer), dims[1].div_ceil(outer)];
    let gz = z0 / outer;
    let cells: Vec<[u32; 2]> = (0..grid[1])
        .flat_map(|y| (0..grid[0]).map(move |x| [x, y]))
        .collect();
    cells.par_iter().try_for_each(|&[gx, gy]| {
        let origin = [gx * outer, gy * outer, z0];
        let key = [gz, gy, gx];
        let path = chunk_path(root, l, key, options);
        let bytes = match options.shard {
            None => encode_chunk(rows, dims, t, origin, options)?,
            Some(_) => {
                let per = outer / options.chunk;
                let mut data = Vec::new();
                let mut index: Vec<Entry> = Vec::new();
                for cz in 0..per {
                    for cy in 0..per {
                        for cx in 0..per {
                            let o = [
                                origin[0] + cx * options.chunk,
                                origin[1] + cy * options.chunk,
                                z0 + cz * options.chunk,
                            ];
                            if o[0] >= dims[0] || o[1] >= dims[1] || o[2] >= z0 + t {
                                index.push(None);
                                continue;
                            }
                            let c = encode_chunk(rows, dims, t, o, options)?;
                            index.push(Some((data.len() as u64, c.len() as u64)));
                            data.extend(c);
                        }
                    }
                }
                data.extend(sharding::encode_index(&index, true));
                data
            }
        };
        write_file(&path, &bytes)
    })
}

/// One chunk of side `options.chunk` at level-coordinates `origin` (z within the slab's rows
/// from `rows`, whose first row is level row `z0`), padded with 0, encoded.
fn encode_chunk(
    rows: &Voxels,
    dims: [u32; 3],
    t: u32,
    origin: [u32; 3],
    options: &WriteOptions,
) -> Result<Vec<u8>> {
    let c = options.chunk as usize;
    let bpv = rows.bytes_per_voxel();
    let mut raw = vec![0u8; c * c * c * bpv];
    let (nx, ny) = (dims[0] as usize, dims[1] as usize);
    let slab_z0 = origin[2] - origin[2] % options.slab();
    for z in 0..c {
        let lz = origin[2] as usize + z;
        if lz >= (slab_z0 + t) as usize || lz >= dims[2] as usize {
            break;
        }
        let rz = lz - slab_z0 as usize;
        for y in 0..c {
            let ly = origin[1] as usize + y;
            if ly >= ny {
                break;
            }
            let x0 = origin[0] as usize;
            let n = c.min(nx - x0);
            let src = x0 + nx * (ly + ny * rz);
            let dst = (z * c + y) * c * bpv;
            match rows {
                Voxels::U8(v) => raw[dst..dst + n].copy_from_slice(&v[src..src + n]),
                Voxels::U16(v) => {
                    for (i, s) in v[src..src + n].iter().enumerate() {
                        raw[dst + 2 * i..dst + 2 * i + 2].copy_from_slice(&s.to_le_bytes());
                    }
                }
            }
        }
    }
    let chain: Vec<Compressor> = options.codec.iter().cloned().collect();
    codecs::encode(&chain, raw, bpv).map_err(|e| Error::volume("zarr writer", e))
}

fn chunk_path(root: &Path, l: usize, key: [u32; 3], options: &WriteOptions) -> PathBuf {
    let mut p = root.join(l.to_string());
    if options.zarr == 3 {
        p = p.join("c");
    }
    for k in key {
        p = p.join(k.to_string());
    }
    p
}

fn codec_json(codec: &Option<Compressor>, zarr: u8, typesize: usize) -> serde_json::Value {
    match (codec, zarr) {
        (Some(Compressor::Blosc(b)), 3) => json!([{"name": "blosc", "configuration": {
            "cname": b.cname, "clevel": b.clevel, "shuffle": b.shuffle.v3_name(),
            "typesize": typesize, "blocksize": 0
        }}]),
        (Some(Compressor::Blosc(b)), _) => json!({
            "id": "blosc", "cname": b.cname, "clevel": b.clevel,
            "shuffle": match b.shuffle {
                Shuffle::None => 0,
                Shuffle::Byte => 1,
                Shuffle::Bit => 2,
            },
            "blocksize": 0
        }),
        (None, 3) => json!([]),
        (None, _) => serde_json::Value::Null,
        (Some(Compressor::Zstd(l)), 3) => {
            json!([{"name": "zstd", "configuration": {"level": l, "checksum": false}}])
        }
        (Some(Compressor::Gzip(l)), 3) => json!([{"name": "gzip", "configuration": {"level": l}}]),
        (Some(Compressor::Zstd(l)), _) => json!({"id": "zstd", "level": l}),
        (Some(Compressor::Gzip(l)), _) => json!({"id": "gzip", "level": l}),
        (Some(Compressor::Zlib(l)), _) => json!({"id": "zlib", "level": l}),
        // zlib is v2 only; check() refuses crc32c.
        (Some(_), _) => serde_json::Value::Null,
    }
}

fn write_metadata(
    root: &Path,
    all: &[[u32; 3]],
    spacing: [f64; 3],
    precision: Precision,
    options: &WriteOptions,
) -> Result<()> {
    let axes = json!([
        {"name": "z", "type": "space"},
        {"name": "y", "type": "space"},
        {"name": "x", "type": "space"}
    ]);
    let datasets: Vec<serde_json::Value> = (0..all.len())
        .map(|l| {
            let f = f64::from(1u32 << l);
            let s = [spacing[2] * f, spacing[1] * f, spacing[0] * f];
            let t = [2, 1, 0].map(|i| spacing[i] * (f - 1.0) / 2.0);
            json!({"path": l.to_string(), "coordinateTransformations": [
                {"type": "scale", "scale": s},
                {"type": "translation", "translation": t}
            ]})
        })
        .collect();
    let pretty = |v: &serde_json::Value| serde_json::to_vec_pretty(v).unwrap_or_default();
    let (v2_type, v3_type) = match precision {
        Precision::U8 => ("|u1", "uint8"),
        Precision::U16 => ("<u2", "uint16"),
    };
    if options.zarr == 3 {
        let ms = json!({"ome": {"version": "0.5", "multiscales": [
            {"name": "vkvol", "axes": axes, "datasets": datasets}
        ]}});
        let group = json!({"zarr_format": 3, "node_type": "group", "attributes": ms});
        write_file(&root.join("zarr.json"), &pretty(&group))?;
    } else {
        let ms = json!({"multiscales": [
            {"version": "0.4", "name": "vkvol", "axes": axes, "datasets": datasets}
        ]});
        write_file(&root.join(".zgroup"), &pretty(&json!({"zarr_format": 2})))?;
        write_file(&root.join(".zattrs"), &pretty(&ms))?;
    }
    let c = options.chunk;
    for (l, d) in all.iter().enumerate() {
        let shape = [d[2], d[1], d[0]];
        let dir = root.join(l.to_string());
        if options.zarr == 3 {
            let bytes = json!({"name": "bytes", "configuration": {"endian": "little"}});
            let mut inner = vec![bytes.clone()];
            if let serde_json::Value::Array(list) = codec_json(&options.codec, 3, precision.bytes())
            {
                inner.extend(list);
            }
            let (grid, codecs) = match options.shard {
                Some(s) => (
                    [s; 3],
                    json!([{"name": "sharding_indexed", "configuration": {
                        "chunk_shape": [c, c, c],
                        "codecs": inner,
                        "index_codecs": [bytes, {"name": "crc32c"}],
                        "index_location": "end"
                    }}]),
                ),
                None => ([c; 3], serde_json::Value::Array(inner)),
            };
            let meta = json!({
                "zarr_format": 3, "node_type": "array", "shape": shape,
                "data_type": v3_type,
                "chunk_grid": {"name": "regular", "configuration": {"chunk_shape": grid}},
                "chunk_key_encoding": {"name": "default", "configuration": {"separator": "/"}},
                "fill_value": 0, "codecs": codecs, "dimension_names": ["z", "y", "x"],
                "attributes": {}
            });
            write_file(&dir.join("zarr.json"), &pretty(&meta))?;
        } else {
            let meta = json!({
                "zarr_format": 2, "shape": shape, "chunks": [c, c, c], "dtype": v2_type,
                "compressor": codec_json(&options.codec, 2, precision.bytes()), "fill_value": 0, "order": "C",
                "filters": null, "dimension_separator": "/"
            });
            write_file(&dir.join(".zarray"), &pretty(&meta))?;
        }
    }
    Ok(())
}
