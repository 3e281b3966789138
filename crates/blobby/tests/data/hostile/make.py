#!/usr/bin/env python3
"""Writes the hostile-input corpus of this folder (standard library only).

Each file is one attack or one careless input of issue 21 (`dicom_huge_length.dcm`, a
fuzzer's find, is kept as it was found, not written here); `crates/blobby-cli/tests/hostile.rs`
says what blobby must do with each (exit status and message), and `fuzz/run.sh` seeds its
corpora with them. Run from anywhere: `python3 crates/blobby/tests/data/hostile/make.py`.
"""
import bz2, gzip, json, math, os, struct

here = os.path.dirname(os.path.abspath(__file__))


def put(name, data):
    with open(os.path.join(here, name), "wb") as f:
        f.write(data)


def nrrd(fields, data=b"", kind="uint8", sizes="4 4 4", encoding="raw"):
    head = f"NRRD0004\ntype: {kind}\ndimension: 3\nsizes: {sizes}\nencoding: {encoding}\n"
    if kind not in ("uint8", "int8"):
        head += "endian: little\n"
    return (head + "".join(f + "\n" for f in fields) + "\n").encode() + data


# Memory: 3 KB of bzip2 that inflate to 4 GiB of zeros (no ratio bound holds for bzip2).
c = bz2.BZ2Compressor(9)
body = b"".join(c.compress(bytes(1 << 24)) for _ in range(256)) + c.flush()
put("bzip2_bomb.nrrd", nrrd([], body, sizes="2048 2048 1024", encoding="bzip2"))

# 1 MB of gzip that inflates to 1 GiB, as NIfTI-1 (u8, 1024^3).
hdr = bytearray(352)
struct.pack_into("<i", hdr, 0, 348)
struct.pack_into("<8h", hdr, 40, 3, 1024, 1024, 1024, 1, 1, 1, 1)
struct.pack_into("<hh", hdr, 70, 2, 8)  # datatype uint8, bitpix 8
struct.pack_into("<8f", hdr, 76, 1, 1, 1, 1, 1, 1, 1, 1)
struct.pack_into("<f", hdr, 108, 352.0)  # vox_offset
hdr[344:348] = b"n+1\0"
z = gzip.compress(bytes(hdr) + bytes(1 << 30), compresslevel=9, mtime=0)
put("gzip_bomb.nii.gz", z)

# Files a header names outside its folder.
put("data_file_absolute.nhdr", nrrd(["data file: /etc/passwd", "byte skip: 0"]))
put("data_file_parent.nhdr", nrrd(["data file: ../../../../../../etc/hostname"]))
put("data_file_proc.nhdr", nrrd(["data file: /proc/self/environ"]))

# Geometry: NaN spacing, both spacing fields, a flat frame, an origin far away.
put("nan_spacing.nrrd", nrrd(["spacings: nan 1 1"], bytes(64)))
put("spacings_and_directions.nrrd",
    nrrd(["spacings: 1 1 1", "space: RAS", "space directions: (1,0,0) (0,1,0) (0,0,1)"], bytes(64)))
put("flat_frame.nrrd",
    nrrd(["space: RAS", "space directions: (1,0,0) (0,1,0) (1,1,1e-300)"], bytes(64)))


def ball(n, f):
    c = (n - 1) / 2
    return [f(math.dist((i, j, k), (c, c, c))) for k in range(n) for j in range(n) for i in range(n)]


vals = ball(8, lambda d: 3.5 - d)
put("far_origin.nrrd", nrrd(["space: RAS", "space directions: (1,0,0) (0,1,0) (0,0,1)",
                              "space origin: (1e8,0,0)"],
                             struct.pack("<512f", *vals), kind="float", sizes="8 8 8"))
# float32 values at the ends of the type's range (valid data).
put("huge_values.nrrd", nrrd([], struct.pack("<512f", *[3e38 if v > 0 else -3e38 for v in vals]),
                             kind="float", sizes="8 8 8"))
# float64 values that differ from the level 1 only in their last bits.
put("float64_last_bits.nrrd", nrrd([], struct.pack("<512d", *[1.0 + v * 1e-14 for v in vals]),
                                   kind="double", sizes="8 8 8"))

# NIfTI with a NaN pixdim (no sform or qform: pixdim is the frame).
h = bytearray(352)
struct.pack_into("<i", h, 0, 348)
struct.pack_into("<8h", h, 40, 3, 4, 4, 4, 1, 1, 1, 1)
struct.pack_into("<hh", h, 70, 2, 8)
struct.pack_into("<8f", h, 76, 1, float("nan"), 1, 1, 1, 1, 1, 1)
struct.pack_into("<f", h, 108, 352.0)
h[344:348] = b"n+1\0"
put("nan_pixdim.nii", bytes(h) + bytes(64))


# glTF: a strip, a fan, a list cut short, and one mesh instanced from many nodes.
def glb(positions, indices, mode=4, nodes=1, index_count=None):
    pos = b"".join(struct.pack("<3f", *p) for p in positions)
    idx = struct.pack(f"<{len(indices)}I", *indices)
    binc = pos + idx
    lo = [min(p[a] for p in positions) for a in range(3)]
    hi = [max(p[a] for p in positions) for a in range(3)]
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": list(range(nodes))}],
        "nodes": [{"mesh": 0, "translation": [3.0 * i, 0, 0]} for i in range(nodes)],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "mode": mode}]}],
        "buffers": [{"byteLength": len(binc)}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": len(pos)},
                        {"buffer": 0, "byteOffset": len(pos), "byteLength": len(idx)}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": len(positions),
                       "type": "VEC3", "min": lo, "max": hi},
                      {"bufferView": 1, "componentType": 5125,
                       "count": index_count if index_count is not None else len(indices),
                       "type": "SCALAR"}],
    }
    j = json.dumps(doc).encode()
    j += b" " * (-len(j) % 4)
    binc += b"\0" * (-len(binc) % 4)
    body = struct.pack("<II", len(j), 0x4E4F534A) + j + struct.pack("<II", len(binc), 0x004E4942) + binc
    return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body


# A closed tetrahedron as one strip of 4 triangles (0 1 2 3 0 1: the winding glTF specifies).
tet = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)]
put("gltf_strip.glb", glb(tet, [0, 1, 2, 3, 0, 1], mode=5))
# A closed square pyramid as a fan around the apex plus the base as a fan.
put("gltf_fan.glb", glb(tet, [3, 0, 1, 2, 0], mode=6))
put("gltf_indices_not_3.glb", glb(tet, [0, 2, 1, 0, 1, 3, 0], mode=4))
put("gltf_instances.glb",
    glb([(i % 100 * 0.01, i // 100 * 0.01, 0) for i in range(20000)],
        [t for i in range(0, 19998, 3) for t in (i, i + 1, i + 2)], nodes=400))

# A binary STL whose 80-byte header starts with "solid" (as many exporters write).
tris = [((0, 0, 0), (1, 0, 0), (0, 1, 0)), ((0, 0, 0), (0, 0, 1), (1, 0, 0)),
        ((0, 0, 0), (0, 1, 0), (0, 0, 1)), ((1, 0, 0), (0, 0, 1), (0, 1, 0))]
stl = b"solid exported by a CAD tool".ljust(80, b" ") + struct.pack("<I", len(tris))
for t in tris:
    stl += struct.pack("<3f", 0, 0, 0) + b"".join(struct.pack("<3f", *v) for v in t) + b"\0\0"
put("stl_binary_solid_header.stl", stl)

# A PLY with no faces, and one whose unknown keyword holds a terminal escape.
put("ply_no_faces.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
    b"property float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n")
put("ply_escape.ply", b"ply\nformat ascii 1.0\n\x1b[2J\x1b]0;pwned\x07 1 2\nend_header\n")

# Scenes: a radius whose square overflows f32, a scene far from the origin, a group name
# with escapes.
put("radius_1e20.toml", b'[[group]]\nelement = [{ center = [0, 0, 0], radius = 1e20 }]\n')
put("far_scene.toml", b'[[shape]]\ntype = "sphere"\nradius = 1.0\ntranslate = [1e7, 0, 0]\n')
put("escape_name.toml",
    b'[[group]]\nname = "a\\u001b[31mred"\nelement = [{ center = [0, 0, 0], radius = 1 }]\n'
    b'[[shape]]\ntype = "group"\ngroup = "b\\u001b[2Jclear"\n')
