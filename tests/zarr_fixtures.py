"""OME-Zarr fixtures for tests/zarr.rs, written by an independent writer (ome-zarr-py on
zarr-python), and a reader check of vkvol's own output.

    python zarr_fixtures.py make OUTDIR   # writes the fixtures and OUTDIR/manifest.json
    python zarr_fixtures.py check PATH    # prints each level's shape and SHA-256 as JSON

`make` dumps, for every fixture and level, the 3D (z, y, x) array of the (t, c) the test reads,
little-endian, x fastest, so the test can compare vkvol's reads voxel for voxel.
"""

import hashlib
import json
import os
import sys

import numpy as np
import zarr
from numcodecs import Blosc, GZip, Zstd
from ome_zarr.format import FormatV04, FormatV05
from ome_zarr.writer import write_multiscale
from zarr.codecs import BloscCodec, ZstdCodec


def pyramid(a, levels):
    """Levels by ceil(n / 2) on the three space axes (mean of the voxels that exist)."""
    out = [a]
    for _ in range(levels - 1):
        p = out[-1]
        lead = p.shape[:-3]
        z, y, x = p.shape[-3:]
        pad = np.pad(
            p.astype(np.float64),
            [(0, 0)] * len(lead) + [(0, z % 2), (0, y % 2), (0, x % 2)],
            mode="constant",
            constant_values=np.nan,
        )
        s = pad.reshape(lead + (pad.shape[-3] // 2, 2, pad.shape[-2] // 2, 2, pad.shape[-1] // 2, 2))
        m = np.nanmean(s, axis=(-5, -3, -1))
        if np.issubdtype(a.dtype, np.integer):
            m = np.floor(m + 0.5)
        out.append(m.astype(a.dtype))
    return out


def field(shape, dtype, seed):
    rng = np.random.default_rng(seed)
    idx = np.indices(shape).sum(axis=0).astype(np.float64)
    noise = rng.integers(0, 50, size=shape)
    if dtype == np.float32:
        return (np.sin(idx / 3.0) * 100.0 + noise * 0.25).astype(np.float32)
    if dtype == np.int16:
        return (np.sin(idx / 4.0) * 3000.0 + noise).astype(np.int16)
    info = np.iinfo(dtype)
    return ((idx * 37 + noise) % (info.max // 2)).astype(dtype)


def axes_for(names):
    kinds = {"t": "time", "c": "channel"}
    return [{"name": n, "type": kinds.get(n, "space")} for n in names]


def dump(outdir, name, levels, names, t, c):
    files = []
    for i, level in enumerate(levels):
        sel = level
        if "t" in names:
            sel = sel[t]
        if "c" in names:
            sel = sel[c]
        fname = f"{name}.level{i}.bin"
        np.ascontiguousarray(sel).astype(sel.dtype.newbyteorder("<")).tofile(os.path.join(outdir, fname))
        z, y, x = sel.shape
        files.append({"dims": [x, y, z], "dtype": str(sel.dtype), "raw": fname})
    return files


def image(outdir, name, shape, names, dtype, fmt, options, nlevels, t=0, c=0, seed=1, omero=None):
    a = field(shape, dtype, seed)
    levels = pyramid(a, nlevels)
    path = os.path.join(outdir, name + ".ome.zarr")
    root = zarr.open_group(path, mode="w", zarr_format=fmt.zarr_format)
    write_multiscale(levels, root, fmt=fmt, axes=axes_for(names), storage_options=options)
    if omero is not None:
        if fmt.zarr_format == 3:
            attrs = dict(root.attrs["ome"])
            attrs["omero"] = omero
            root.attrs["ome"] = attrs
        else:
            root.attrs["omero"] = omero
    return {"name": name, "path": name + ".ome.zarr", "t": t, "c": c,
            "levels": dump(outdir, name, levels, names, t, c)}


def bioformats2raw(outdir):
    """A bioformats2raw-like root: two series of tczyx images in 1 x Y x X tiles, gzip."""
    path = os.path.join(outdir, "b2r.ome.zarr")
    root = zarr.open_group(path, mode="w", zarr_format=2)
    root.attrs["bioformats2raw.layout"] = 3
    ome = root.create_group("OME")
    ome.attrs["series"] = ["0", "1"]
    entry = None
    for s in range(2):
        a = field((1, 1, 6, 40, 48), np.uint16, 10 + s)
        levels = pyramid(a, 2)
        g = root.create_group(str(s))
        opts = [{"chunks": (1, 1, 1, l.shape[3], l.shape[4]), "compressor": GZip(level=4)} for l in levels]
        write_multiscale(levels, g, fmt=FormatV04(), axes=axes_for("tczyx"), storage_options=opts)
        if s == 1:
            entry = {"name": "b2r", "path": "b2r.ome.zarr", "series": "1", "t": 0, "c": 0,
                     "levels": dump(outdir, "b2r", levels, "tczyx", 0, 0)}
    return entry


def make(outdir):
    os.makedirs(outdir, exist_ok=True)
    v4, v5 = FormatV04(), FormatV05()
    fixtures = [
        image(outdir, "v04_blosc_lz4_czyx", (1, 20, 24, 30), "czyx", np.uint16, v4,
              {"chunks": (1, 8, 8, 8), "compressor": Blosc(cname="lz4", clevel=5, shuffle=Blosc.SHUFFLE)}, 3,
              omero={"channels": [{"label": "dapi", "color": "0000FF",
                                   "window": {"start": 100, "end": 2000, "min": 0, "max": 65535}}]}),
        image(outdir, "v05_zstd_tczyx", (2, 3, 16, 18, 20), "tczyx", np.uint8, v5,
              {"chunks": (1, 1, 8, 8, 8), "compressors": [ZstdCodec(level=3)]}, 2, t=1, c=2,
              omero={"channels": [{"label": f"ch{i}", "color": "FF0000",
                                   "window": {"start": i, "end": 200 + i}} for i in range(3)]}),
        image(outdir, "v05_sharded_blosc_i16", (24, 20, 36), "zyx", np.int16, v5,
              {"chunks": (8, 8, 8), "shards": (16, 16, 16),
               "compressors": [BloscCodec(cname="zstd", clevel=3, shuffle="bitshuffle")]}, 3),
        image(outdir, "v04_zstd_f32", (12, 16, 20), "zyx", np.float32, v4,
              {"chunks": (4, 8, 8), "compressor": Zstd(level=2)}, 2),
        image(outdir, "v05_sharded_zstd_u16", (40, 36, 33), "zyx", np.uint16, v5,
              {"chunks": (8, 8, 8), "shards": (16, 16, 16), "compressors": [ZstdCodec(level=1)]}, 2),
        image(outdir, "v04_blosc_bitshuffle_u32", (10, 12, 14), "zyx", np.uint32, v4,
              {"chunks": (5, 6, 7), "compressor": Blosc(cname="zstd", clevel=1, shuffle=Blosc.BITSHUFFLE)}, 1),
        bioformats2raw(outdir),
    ]
    with open(os.path.join(outdir, "manifest.json"), "w") as f:
        json.dump({"zarr": zarr.__version__, "fixtures": fixtures}, f, indent=1)


def check(path):
    """Each level of the image at PATH through ome-zarr-py's reader, as zarr reads it."""
    from ome_zarr.io import parse_url
    from ome_zarr.reader import Reader

    nodes = list(Reader(parse_url(path))())
    levels = []
    for data in nodes[0].data:
        a = np.ascontiguousarray(np.asarray(data))
        levels.append({"shape": list(a.shape), "dtype": str(a.dtype),
                       "sha256": hashlib.sha256(a.astype(a.dtype.newbyteorder("<")).tobytes()).hexdigest()})
    print(json.dumps({"levels": levels}))


if __name__ == "__main__":
    if sys.argv[1] == "make":
        make(sys.argv[2])
    elif sys.argv[1] == "check":
        check(sys.argv[2])
    else:
        sys.exit("usage: zarr_fixtures.py make OUTDIR | check PATH")
