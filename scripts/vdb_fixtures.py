#!/usr/bin/python3
"""Write the VDB test fixtures of tests/data/vdb/ with the real OpenVDB and NanoVDB.

Run through scripts/vdb_fixtures.sh, which builds the recompression helper first:

    sh scripts/vdb_fixtures.sh                   # every fixture and expected.txt
    sh scripts/vdb_fixtures.sh --expected-only   # expected.txt from the committed fixtures

Needs Debian's python3-openvdb, libnanovdb-tools and, for the helper that rewrites a file
with other compression flags (pyopenvdb always writes Blosc + active mask), libopenvdb-dev,
libboost-dev and g++ (--expected-only needs python3-openvdb alone).

Writes the fixtures and expected.txt (float grids) and expected_vec3.txt (Vec3 grids, read as
three density channels): per grid its type, background, leaf and tile counts
and transform, every tile, every leaf with a hash of its 512 values, voxel values that
OpenVDB's accessor reads back from the written file, and trilinear values computed from the
8 stored neighbours (OpenVDB's index convention: voxel (i, j, k) at index coordinate
(i, j, k)). The larger files are stored zlib-compressed as NAME.zlib (see PACKED).
"""

import math
import os
import random
import struct
import subprocess
import sys
import tempfile
import zlib

import pyopenvdb as vdb

OUT = sys.argv[1]
RECOMPRESS = sys.argv[2]
TMP = tempfile.mkdtemp()

NONE, ZIP, MASK, BLOSC = 0, 1, 2, 4


def path(name):
    return os.path.join(OUT, name)


def bits(x):
    return struct.unpack("<I", struct.pack("<f", x))[0]


# The transforms, as the matrices handed to OpenVDB (row-vector convention: the last row is
# the translation). Their exact scale and translation go into expected.txt.
TRANSFORMS = {
    "unit": ((1.0, 1.0, 1.0), (0.0, 0.0, 0.0)),
    "uniform": ((0.5, 0.5, 0.5), (0.0, 0.0, 0.0)),
    "uniform_translate": ((0.25, 0.25, 0.25), (1.5, -2.0, 3.125)),
    "scale": ((0.5, 0.25, 2.0), (0.0, 0.0, 0.0)),
    "scale_translate": ((0.5, 0.25, 2.0), (1.5, -2.0, 3.25)),
    "instance": ((2.0, 2.0, 2.0), (0.0, 0.0, 0.0)),
}


def linear(kind):
    (sx, sy, sz), (tx, ty, tz) = TRANSFORMS[kind]
    return vdb.createLinearTransform(
        [[sx, 0, 0, 0], [0, sy, 0, 0], [0, 0, sz, 0], [tx, ty, tz, 1]]
    )


def blob(acc, centre, radius, peak):
    cx, cy, cz = centre
    r = int(math.ceil(radius))
    for i in range(cx - r, cx + r + 1):
        for j in range(cy - r, cy + r + 1):
            for k in range(cz - r, cz + r + 1):
                d = math.sqrt((i - cx) ** 2 + (j - cy) ** 2 + (k - cz) ** 2)
                if d < radius:
                    acc.setValueOn((i, j, k), peak * (1.0 - d / radius) ** 0.5)


def density_grid():
    """A cloud of two blobs with empty space between them, constant tiles at the lower, upper
    and root levels (active and inactive), and leaves whose inactive voxels hold values that
    exercise every mask-compression code."""
    g = vdb.FloatGrid(0.0)
    g.name = "density"
    g.transform = linear("unit")
    acc = g.getAccessor()
    blob(acc, (10, 12, 9), 6.0, 1.0)
    blob(acc, (-30, 5, -20), 4.0, 2.5)
    # Leaves along x = 64.. whose inactive voxels hold other values than the background.
    for n, inactive in enumerate(
        [[0.5], [0.0, 0.5], [0.25, 0.5], [0.25, 0.5, 0.75], [-0.0]]
    ):
        ox = 64 + 8 * n
        for x in range(8):
            for y in range(8):
                for z in range(8):
                    ijk = (ox + x, y, z)
                    if (x + 2 * y + 3 * z) % 5 == 0:
                        acc.setValueOn(ijk, 0.1 * (x + 1) + 0.01 * y + 0.001 * z)
                    else:
                        acc.setValueOff(ijk, inactive[(x + y + z) % len(inactive)])
    # A leaf with no active voxel at all, holding one inactive value.
    for x in range(8):
        for y in range(8):
            for z in range(8):
                acc.setValueOff((104 + x, y, z), 0.375)
    # Tiles: an active 8^3 tile and an inactive one of a lower node, a 128^3 tile of an upper
    # node, a 4096^3 tile of the root, and a fill over a box that is not aligned (tiles and
    # leaves).
    g.fill((0, 64, 0), (7, 71, 7), 0.75, True)
    g.fill((8, 64, 0), (15, 71, 7), 0.3, False)
    g.fill((128, 0, 0), (255, 127, 127), 0.625, True)
    g.fill((-4096, -4096, -4096), (-1, -1, -1), 0.125, True)
    g.fill((20, 64, 0), (35, 75, 11), 0.4, True)
    return g


def temperature_grid():
    """A second grid with a background of 20 (so that -background and two-value masks
    occur) and a scale-translate transform."""
    g = vdb.FloatGrid(20.0)
    g.name = "temperature"
    g.transform = linear("scale_translate")
    acc = g.getAccessor()
    for i in range(-4, 12):
        for j in range(0, 10):
            for k in range(-3, 6):
                v = 20.0 + 10.0 * math.sin(0.3 * i) * math.cos(0.2 * j) + 0.5 * k
                if (i * 7 + j * 3 + k) % 4 == 0:
                    acc.setValueOff((i, j, k), -20.0 if i < 4 else 20.0)
                else:
                    acc.setValueOn((i, j, k), v)
    g.fill((16, 16, 16), (23, 23, 23), 35.0, True)
    return g


def small_grid(name, kind, seed):
    g = vdb.FloatGrid(0.0)
    g.name = name
    g.transform = linear(kind)
    acc = g.getAccessor()
    rng = random.Random(seed)
    for _ in range(60):
        ijk = (rng.randrange(0, 14), rng.randrange(0, 14), rng.randrange(0, 14))
        acc.setValueOn(ijk, rng.uniform(0.0, 2.0))
    g.fill((16, 0, 0), (23, 7, 7), 0.5, True)
    return g


def write(name, grids, flags=None):
    """Write with pyopenvdb (Blosc + active mask), then rewrite with other flags."""
    if flags is None:
        vdb.write(path(name), grids=grids)
    else:
        tmp = path(name + ".tmp")
        vdb.write(tmp, grids=grids)
        subprocess.run([RECOMPRESS, tmp, path(name), str(flags)], check=True)
        os.remove(tmp)


def nano(src, dst, *options):
    subprocess.run(
        ["nanovdb_convert", "-f", *options, path(src), path(dst)],
        check=True,
        stdout=subprocess.DEVNULL,
    )


def fnv1a(values):
    """FNV-1a (64 bits) of the values' f32 bits, little-endian (tests/vdb_files.rs computes the
    same)."""
    h = 0xCBF29CE484222325
    for b in struct.pack("<%df" % len(values), *values):
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


LOG2 = {0: 12, 1: 7, 2: 3}  # iterator depth -> log2 of a tile's edge


def nodes(grid):
    """The grid's leaves (origins) and its tiles that are active or hold another value than
    the background (origin, log2 edge, value, active), as OpenVDB's iterator visits them."""
    bg = bits(grid.background)
    leaves, tiles = set(), []
    for it in grid.iterAllValues():
        if it.count == 1:
            leaves.add(tuple(c & ~7 for c in it.min))
        elif it.active or bits(it.value) != bg:
            tiles.append((tuple(it.min), LOG2[it.depth], it.value, it.active))
    return sorted(leaves), sorted(tiles)


def expected(out, files):
    """Per grid: its header line, every tile and every leaf (with a hash of its 512 values as
    the accessor reads them), voxel values at chosen points and index-space trilinear samples
    from the 8 stored neighbours (voxel (i, j, k) at index coordinate (i, j, k))."""
    rng = random.Random(20261218)
    out.write(
        "# Written by scripts/vdb_fixtures.py from what OpenVDB reads back.\n"
        "# grid FILE NAME type=T background=BITS leaves=N tiles=N active=N"
        " scale=X,Y,Z translation=X,Y,Z\n"
        "# tile FILE NAME X Y Z LOG2 BITS ACTIVE   (active, or not the background)\n"
        "# leaf FILE NAME X Y Z FNV1A64            (of the 512 values' f32 bits, x<<6|y<<3|z)\n"
        "# voxel FILE NAME I J K BITS              (the accessor's value, f32 bits in hex)\n"
        "# trilinear FILE NAME X Y Z VALUE         (index space)\n"
    )
    for fname, kinds in files:
        grids, _ = vdb.readAll(open_fixture(fname))
        for g in sorted(grids, key=lambda g: g.name):
            if g.name not in kinds:
                continue
            (sx, sy, sz), (tx, ty, tz) = TRANSFORMS[kinds[g.name]]
            # OpenVDB's own transform agrees with the intended one.
            w = g.transform.indexToWorld((2, 3, 5))
            assert all(
                abs(a - b) < 1e-12 for a, b in zip(w, (2 * sx + tx, 3 * sy + ty, 5 * sz + tz)))
            leaves, tiles = nodes(g)
            assert len(leaves) == g.leafCount()
            out.write(
                f"grid {fname} {g.name} type={g.valueTypeName} background={bits(g.background):08x}"
                f" leaves={len(leaves)} tiles={len(tiles)} active={g.activeVoxelCount()}"
                f" scale={sx!r},{sy!r},{sz!r} translation={tx!r},{ty!r},{tz!r}\n"
            )
            acc = g.getConstAccessor()
            for (x, y, z), log2, v, active in tiles:
                out.write(f"tile {fname} {g.name} {x} {y} {z} {log2} {bits(v):08x} {int(active)}\n")
            for x, y, z in leaves:
                vals = [acc.getValue((x + i, y + j, z + k))
                        for i in range(8) for j in range(8) for k in range(8)]
                out.write(f"leaf {fname} {g.name} {x} {y} {z} {fnv1a(vals):016x}\n")
            lo = [min(l[a] for l in leaves) for a in range(3)]
            hi = [max(l[a] for l in leaves) + 7 for a in range(3)]
            pts = {tuple(rng.randint(lo[a] - 2, hi[a] + 2) for a in range(3)) for _ in range(100)}
            for (x, y, z), log2, v, active in tiles:
                e = (1 << log2) - 1
                pts |= {(x, y, z), (x + e, y + e, z + e)}
            pts |= {(5000, 0, 0), (-5000, -5000, -5000), (0, 0, 0), (-1, -1, -1)}
            for ijk in sorted(pts):
                out.write(f"voxel {fname} {g.name} {ijk[0]} {ijk[1]} {ijk[2]}"
                          f" {bits(acc.getValue(ijk)):08x}\n")
            for _ in range(30):
                p = [rng.uniform(lo[a] - 2, hi[a] + 2) for a in range(3)]
                b = [math.floor(c) for c in p]
                f = [c - fl for c, fl in zip(p, b)]
                v = 0.0
                for dx in (0, 1):
                    for dy in (0, 1):
                        for dz in (0, 1):
                            wgt = ((f[0] if dx else 1 - f[0]) * (f[1] if dy else 1 - f[1])
                                   * (f[2] if dz else 1 - f[2]))
                            v += wgt * acc.getValue((b[0] + dx, b[1] + dy, b[2] + dz))
                out.write(f"trilinear {fname} {g.name} {p[0]!r} {p[1]!r} {p[2]!r} {v!r}\n")


# Uncompressed fixtures are mostly zeros (an upper node's tables): they are committed as zlib
# streams (NAME.zlib), which the tests inflate.
# The larger .vdb variants are packed too (cloud_blosc.vdb stays a plain file for examples).
PACKED = ["small_none.vdb", "small_half_none.vdb", "small.nvdb", "cloud_blosc_nomask.vdb",
          "cloud_zip.vdb", "cloud_zip_nomask.vdb", "cloud_mask.vdb", "cloud_half.vdb",
          "cloud_half_zip.vdb", "transforms.vdb"]
PACKED_VEC3 = ["rgb_zip.vdb", "rgb_none.vdb", "rgb_blosc_nomask.vdb", "rgb_half_zip.vdb",
               "rgb_zip.nvdb", "two_vec3.vdb"]


def pack(name):
    with open(path(name), "rb") as f:
        data = f.read()
    with open(path(name + ".zlib"), "wb") as f:
        f.write(zlib.compress(data, 9))
    os.remove(path(name))


def open_fixture(name):
    """A path pyopenvdb can open: the fixture, or its inflated copy."""
    if name not in PACKED + PACKED_VEC3:
        return path(name)
    with open(path(name + ".zlib"), "rb") as f:
        data = zlib.decompress(f.read())
    tmp = os.path.join(TMP, name)
    with open(tmp, "wb") as f:
        f.write(data)
    return tmp


EXPECTED_FILES = [
    ("cloud_blosc.vdb", {"density": "unit", "temperature": "scale_translate",
                         "density_instance": "instance"}),
    ("cloud_half.vdb", {"density": "unit", "temperature": "scale_translate"}),
    ("small_none.vdb", {"density": "uniform_translate"}),
    ("small_half_none.vdb", {"density": "uniform_translate"}),
    ("transforms.vdb", {k: k for k in ["uniform", "uniform_translate", "scale",
                                       "scale_translate"]}),
    ("mixed.vdb", {"smoke": "uniform"}),
    ("two_floats.vdb", {"a": "uniform", "b": "scale"}),
    ("minus_background.vdb", {"density": "uniform"}),
]


# Files holding the same grids as another, written with other compression flags: OpenVDB
# reads the same values from both (checked here), so tests/vdb_files.rs compares them with
# the other's expectations.
VARIANTS = {
    "cloud_blosc_nomask.vdb": "cloud_blosc.vdb",
    "cloud_zip.vdb": "cloud_blosc.vdb",
    "cloud_zip_nomask.vdb": "cloud_blosc.vdb",
    "cloud_mask.vdb": "cloud_blosc.vdb",
    "cloud_half_zip.vdb": "cloud_half.vdb",
}


# The Vec3 grids' expectations and variants (the .nvdb files are compared with their .vdb by
# tests/vdb_files.rs).
EXPECTED_VEC3_FILES = [
    ("rgb_blosc.vdb", {"density": "uniform_translate", "albedo": "uniform"}),
    ("rgb_half.vdb", {"density": "uniform_translate"}),
    ("two_vec3.vdb", {"a": "uniform", "b": "uniform"}),
]
VARIANTS_VEC3 = {
    "rgb_zip.vdb": "rgb_blosc.vdb",
    "rgb_none.vdb": "rgb_blosc.vdb",
    "rgb_blosc_nomask.vdb": "rgb_blosc.vdb",
    "rgb_half_zip.vdb": "rgb_half.vdb",
}


def signature(fname):
    out = {}
    for g in vdb.readAll(open_fixture(fname))[0]:
        vec3 = g.valueTypeName == "vec3s"
        leaves, tiles = vec3_nodes(g) if vec3 else nodes(g)
        acc = g.getConstAccessor()
        hashes = [fnv1a([c for i in range(8) for j in range(8) for k in range(8)
                         for c in components(acc.getValue((x + i, y + j, z + k)))])
                  for x, y, z in leaves]
        out[g.name] = (vbits(g.background), leaves, hashes,
                       [(o, l, vbits(v), a) for o, l, v, a in tiles])
    return out


def write_expected():
    for variant, base in list(VARIANTS.items()) + list(VARIANTS_VEC3.items()):
        assert signature(variant) == signature(base), (variant, base)
    with open(path("expected.txt"), "w") as out:
        expected(out, EXPECTED_FILES)
    with open(path("expected_vec3.txt"), "w") as out:
        expected_vec3(out, EXPECTED_VEC3_FILES)


def vbits(v):
    """A float's or a vector's f32 bits, as hex (components joined by commas)."""
    if isinstance(v, (tuple, list)):
        return ",".join(f"{bits(c):08x}" for c in v)
    return f"{bits(v):08x}"


def components(v):
    return list(v) if isinstance(v, (tuple, list)) else [v]


def vec3_nodes(grid):
    """nodes() of a Vec3 grid: tiles compared with the background component by component."""
    bg = vbits(grid.background)
    leaves, tiles = set(), []
    for it in grid.iterAllValues():
        if it.count == 1:
            leaves.add(tuple(c & ~7 for c in it.min))
        elif it.active or vbits(it.value) != bg:
            tiles.append((tuple(it.min), LOG2[it.depth], tuple(it.value), it.active))
    return sorted(leaves), sorted(tiles)


def rgb_grid():
    """A Vec3 cloud whose three components are three different fields (red a blob, green a
    wider blob beside it, blue a ramp along x over a box), leaves whose inactive voxels hold
    vectors that exercise the mask-compression codes, an active and an inactive tile of a
    lower node and a tile of an upper node, each of three different components."""
    g = vdb.Vec3SGrid((0.0, 0.0, 0.0))
    g.name = "density"
    g.transform = linear("uniform_translate")
    acc = g.getAccessor()
    field = {}

    def add(ijk, c, v):
        field.setdefault(ijk, [0.0, 0.0, 0.0])[c] += v

    for c, (centre, radius, peak) in enumerate([((6, 7, 5), 4.0, 1.5), ((11, 5, 9), 5.0, 3.0)]):
        cx, cy, cz = centre
        r = int(math.ceil(radius))
        for i in range(cx - r, cx + r + 1):
            for j in range(cy - r, cy + r + 1):
                for k in range(cz - r, cz + r + 1):
                    d = math.sqrt((i - cx) ** 2 + (j - cy) ** 2 + (k - cz) ** 2)
                    if d < radius:
                        add((i, j, k), c, peak * (1.0 - d / radius) ** 0.5)
    for i in range(0, 14):
        for j in range(2, 10):
            for k in range(3, 11):
                add((i, j, k), 2, 0.25 + 0.125 * i)
    for ijk, v in sorted(field.items()):
        acc.setValueOn(ijk, tuple(v))
    # Leaves along x = 32.. whose inactive voxels hold one, two or three other vectors.
    for n, inactive in enumerate(
        [[(0.5, 0.25, 0.0)], [(0.0, 0.0, 0.0), (0.5, 1.0, 0.25)],
         [(0.25, 0.0, 0.5), (0.5, 0.5, 0.5), (0.75, 0.0, 0.0)]]
    ):
        ox = 32 + 8 * n
        for x in range(8):
            for y in range(8):
                for z in range(8):
                    ijk = (ox + x, y, z)
                    if (x + 2 * y + 3 * z) % 5 == 0:
                        acc.setValueOn(ijk, (0.1 * (x + 1), 0.01 * y + 0.5, 0.001 * z))
                    else:
                        acc.setValueOff(ijk, inactive[(x + y + z) % len(inactive)])
    g.fill((0, 64, 0), (7, 71, 7), (0.75, 0.25, 1.5), True)
    g.fill((8, 64, 0), (15, 71, 7), (0.3, 0.0, 0.1), False)
    g.fill((128, 0, 0), (255, 127, 127), (0.625, 0.125, 0.25), True)
    return g


def tiny_vec3(name, value):
    g = vdb.Vec3SGrid((0.0, 0.0, 0.0))
    g.name = name
    g.transform = linear("uniform")
    g.fill((0, 0, 0), (3, 5, 7), value, True)
    return g


def vec3_fnv1a(acc, x, y, z):
    """FNV-1a of a leaf's 512 vectors as the accessor reads them, components fastest."""
    vals = []
    for i in range(8):
        for j in range(8):
            for k in range(8):
                vals.extend(acc.getValue((x + i, y + j, z + k)))
    return fnv1a(vals)


def expected_vec3(out, files):
    """expected() for the Vec3 grids: every value a vector of three components."""
    rng = random.Random(20261219)
    out.write(
        "# Written by scripts/vdb_fixtures.py from what OpenVDB reads back (Vec3 grids).\n"
        "# grid FILE NAME type=T background=B0,B1,B2 leaves=N tiles=N active=N"
        " scale=X,Y,Z translation=X,Y,Z\n"
        "# tile FILE NAME X Y Z LOG2 B0,B1,B2 ACTIVE   (active, or not the background)\n"
        "# leaf FILE NAME X Y Z FNV1A64   (of the 512 vectors' f32 bits, x<<6|y<<3|z, component"
        " fastest)\n"
        "# voxel FILE NAME I J K B0,B1,B2              (the accessor's value, f32 bits in hex)\n"
        "# trilinear FILE NAME X Y Z V0,V1,V2         (index space, per component)\n"
    )
    for fname, kinds in files:
        grids, _ = vdb.readAll(open_fixture(fname))
        for g in sorted(grids, key=lambda g: g.name):
            if g.name not in kinds:
                continue
            assert g.valueTypeName == "vec3s", g.valueTypeName
            (sx, sy, sz), (tx, ty, tz) = TRANSFORMS[kinds[g.name]]
            w = g.transform.indexToWorld((2, 3, 5))
            assert all(
                abs(a - b) < 1e-12 for a, b in zip(w, (2 * sx + tx, 3 * sy + ty, 5 * sz + tz)))
            leaves, tiles = vec3_nodes(g)
            assert len(leaves) == g.leafCount()
            out.write(
                f"grid {fname} {g.name} type={g.valueTypeName} background={vbits(g.background)}"
                f" leaves={len(leaves)} tiles={len(tiles)} active={g.activeVoxelCount()}"
                f" scale={sx!r},{sy!r},{sz!r} translation={tx!r},{ty!r},{tz!r}\n"
            )
            acc = g.getConstAccessor()
            for (x, y, z), log2, v, active in tiles:
                out.write(f"tile {fname} {g.name} {x} {y} {z} {log2} {vbits(v)} {int(active)}\n")
            for x, y, z in leaves:
                out.write(f"leaf {fname} {g.name} {x} {y} {z} {vec3_fnv1a(acc, x, y, z):016x}\n")
            # Points over the leaves and the tiles' corners (capped at 80), and as many over
            # the box of the voxels of which a component exceeds 1 (the cloud's core).
            corners = leaves + [t[0] for t in tiles]
            lo = [min(c[a] for c in corners) for a in range(3)]
            hi = [min(max(c[a] for c in corners) + 7, 80) for a in range(3)]
            mixed = [it.min for it in g.iterOnValues()
                     if it.count == 1 and max(it.value) > 1.0] or leaves
            flo = [min(c[a] for c in mixed) for a in range(3)]
            fhi = [max(c[a] for c in mixed) for a in range(3)]
            boxes = [(lo, hi), (flo, fhi)]
            pts = {tuple(rng.randint(b0[a] - 2, b1[a] + 2) for a in range(3))
                   for b0, b1 in boxes for _ in range(100)}
            for (x, y, z), log2, v, active in tiles:
                e = (1 << log2) - 1
                pts |= {(x, y, z), (x + e, y + e, z + e)}
            pts |= {(5000, 0, 0), (-5000, -5000, -5000), (0, 0, 0), (-1, -1, -1)}
            for ijk in sorted(pts):
                out.write(f"voxel {fname} {g.name} {ijk[0]} {ijk[1]} {ijk[2]}"
                          f" {vbits(acc.getValue(ijk))}\n")
            for n in range(60):
                b0, b1 = boxes[n % 2]
                p = [rng.uniform(b0[a] - 2, b1[a] + 2) for a in range(3)]
                b = [math.floor(c) for c in p]
                f = [c - fl for c, fl in zip(p, b)]
                v = [0.0, 0.0, 0.0]
                for dx in (0, 1):
                    for dy in (0, 1):
                        for dz in (0, 1):
                            wgt = ((f[0] if dx else 1 - f[0]) * (f[1] if dy else 1 - f[1])
                                   * (f[2] if dz else 1 - f[2]))
                            val = acc.getValue((b[0] + dx, b[1] + dy, b[2] + dz))
                            for c in range(3):
                                v[c] += wgt * val[c]
                out.write(f"trilinear {fname} {g.name} {p[0]!r} {p[1]!r} {p[2]!r}"
                          f" {v[0]!r},{v[1]!r},{v[2]!r}\n")


def write_rgb():
    """The Vec3 fixtures: one cloud with every codec, half floats and NanoVDB."""
    rgb = rgb_grid()
    albedo = tiny_vec3("albedo", (0.9, 0.5, 0.25))
    cloud = [rgb, albedo]
    write("rgb_blosc.vdb", cloud)
    write("rgb_zip.vdb", cloud, ZIP | MASK)
    write("rgb_none.vdb", cloud, NONE)
    write("rgb_blosc_nomask.vdb", cloud, BLOSC)
    half = rgb.deepCopy()
    half.saveFloatAsHalf = True
    write("rgb_half.vdb", [half])
    write("rgb_half_zip.vdb", [half], ZIP | MASK)
    write("two_vec3.vdb", [tiny_vec3("a", (1.0, 2.0, 3.0)), tiny_vec3("b", (0.5, 0.5, 0.5))])
    nano("rgb_blosc.vdb", "rgb_zip.nvdb", "-z")
    nano("rgb_blosc.vdb", "rgb_blosc.nvdb", "-b")


def write_minus_background():
    """A grid with background 1 whose leaves' inactive voxels all hold -1 (mask-compression
    code NO_MASK_AND_MINUS_BG), as a level set's inside does."""
    g = vdb.FloatGrid(1.0)
    g.name = "density"
    g.transform = linear("uniform")
    acc = g.getAccessor()
    for x in range(16):
        for y in range(8):
            for z in range(8):
                if (x * 3 + y + 2 * z) % 7 == 0:
                    acc.setValueOn((x, y, z), 0.01 * (x + y + z))
                else:
                    acc.setValueOff((x, y, z), -1.0)
    write("minus_background.vdb", [g])


def main():
    os.makedirs(OUT, exist_ok=True)
    density = density_grid()
    temperature = temperature_grid()
    # An instance: a grid sharing density's tree, with its own transform.
    instance = density.copy()
    instance.name = "density_instance"
    instance.transform = linear("instance")
    cloud = [density, temperature, instance]
    cloud_kinds = {"density": "unit", "temperature": "scale_translate",
                   "density_instance": "instance"}

    write("cloud_blosc.vdb", cloud)
    write("cloud_blosc_nomask.vdb", cloud, BLOSC)
    write("cloud_zip.vdb", cloud, ZIP | MASK)
    write("cloud_zip_nomask.vdb", cloud, ZIP)
    write("cloud_mask.vdb", cloud, MASK)
    # Uncompressed, an upper node's topology alone is 139 KB: a small grid goes uncompressed.
    small = small_grid("density", "uniform_translate", 12)
    acc = small.getAccessor()
    for n in range(8):
        acc.setValueOff((n, 7, 7), 0.25 * n)
    write("small_none.vdb", [small], NONE)
    small_half = small.deepCopy()
    small_half.saveFloatAsHalf = True
    write("small_half_none.vdb", [small_half], NONE)

    half = [density.deepCopy(), temperature.deepCopy()]
    for g in half:
        g.saveFloatAsHalf = True
    write("cloud_half.vdb", half)
    write("cloud_half_zip.vdb", half, ZIP | MASK)

    kinds = ["uniform", "uniform_translate", "scale", "scale_translate"]
    transforms = [small_grid(k, k, n) for n, k in enumerate(kinds)]
    write("transforms.vdb", transforms)

    # Files that the reader refuses, each for a named reason.
    rotated = small_grid("density", "uniform", 7)
    rotated.transform = linear("uniform")
    rotated.transform.rotate(0.3, vdb.Axis.Z)
    write("rotated.vdb", [rotated])
    frustum = small_grid("density", "uniform", 8)
    frustum.transform = vdb.createFrustumTransform((0, 0, 0), (16, 16, 16), 0.5, 2.0, 0.1)
    write("frustum.vdb", [frustum])
    vel = vdb.Vec3SGrid()
    vel.name = "velocity"
    vel.fill((0, 0, 0), (3, 3, 3), (1.0, 2.0, 3.0))
    mask = vdb.BoolGrid()
    mask.name = "mask"
    mask.fill((0, 0, 0), (3, 3, 3), True)
    write("vec3.vdb", [vel, mask])
    smoke = small_grid("smoke", "uniform", 9)
    write("mixed.vdb", [smoke, vel])
    write("two_floats.vdb", [small_grid("a", "uniform", 10), small_grid("b", "scale", 11)])
    write_minus_background()

    # NanoVDB conversions of the same grids. An uncompressed NanoVDB grid holds at least one
    # upper node (270 KB): only the small grid goes uncompressed.
    nano("small_none.vdb", "small.nvdb")
    nano("cloud_blosc.vdb", "cloud_zip.nvdb", "-z")
    nano("cloud_blosc.vdb", "cloud_blosc.nvdb", "-b")
    nano("transforms.vdb", "transforms_zip.nvdb", "-z")
    nano("mixed.vdb", "mixed_zip.nvdb", "-z")
    nano("mixed.vdb", "fp16_zip.nvdb", "-z", "--fp16", "-g", "smoke")
    write_rgb()

    for name in PACKED + PACKED_VEC3:
        pack(name)
    write_expected()


if __name__ == "__main__":
    if sys.argv[2] == "--expected-only":
        write_expected()
    elif sys.argv[3:] == ["--vec3-only"]:
        # The Vec3 fixtures alone, the float ones left as committed (for adding them without
        # rewriting every file: OpenVDB writes a new UUID each time).
        write_rgb()
        for name in PACKED_VEC3:
            pack(name)
        write_expected()
    else:
        main()
