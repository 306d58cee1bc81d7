"""Writes the reader fixtures of tests/io_readers.rs, independently of the Rust code.

Run from this directory: python3 make_fixtures.py  (needs numpy). The expected geometry is computed here,
in Python, and stored in expected.json; the files encode the same geometry in every format the readers
accept. Coordinates are multiples of 1/8 so that float32 (PC2, float PLY) holds them exactly.
"""
import json
import struct

import numpy as np

# A unit cube: 8 vertices, 6 quads (one given as two triangles to mix face sizes).
V = [[x / 2.0, y / 4.0, z / 8.0] for x in (0, 1) for y in (0, 1) for z in (0, 1)]
QUADS = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4]]
TRIS = [[1, 5, 7], [1, 7, 3]]
POLYS = QUADS + TRIS


def fan(poly):
    return [[poly[0], poly[i], poly[i + 1]] for i in range(1, len(poly) - 1)]


FACES = [t for p in POLYS for t in fan(p)]

# Three frames of a PC2 cache: the cube translated by k/8 in x and scaled by (1 + k/4) in z.
FRAMES = [[[v[0] + k / 8.0, v[1], v[2] * (1 + k / 4.0)] for v in V] for k in range(3)]

with open("expected.json", "w") as f:
    json.dump({"positions": V, "faces": FACES, "pc2_frames": FRAMES, "pc2_start": 0.5, "pc2_rate": 4.0}, f)

# OBJ in every face form, with negative indices, comments and ignored lines.
forms = ["{}", "{}/1", "{}//1", "{}/1/1"]
with open("cube.obj", "w") as f:
    f.write("# cube\nmtllib cube.mtl\no cube\n")
    for v in V:
        f.write("v %r %r %r\n" % tuple(v))
    f.write("vt 0 0\nvn 0 0 1\ns off\nusemtl grey\n")
    for i, p in enumerate(POLYS):
        if i == 1:  # negative (relative) indices: -8 is vertex 0
            toks = [str(x - len(V)) for x in p]
        else:
            toks = [forms[i % 4].format(x + 1) for x in p]
        f.write("f " + " ".join(toks) + "\n")

def ply_header(fmt, vtype, ctype, itype, extra_vertex="", extra_elements=""):
    return (
        "ply\nformat %s 1.0\ncomment fixture\nelement vertex %d\n"
        "property %s x\nproperty %s y\nproperty %s z\n%s"
        "element face %d\nproperty list %s %s vertex_indices\nproperty uchar flags\n%s"
        "end_header\n" % (fmt, len(V), vtype, vtype, vtype, extra_vertex, len(POLYS), ctype, itype, extra_elements)
    ).encode()

# Ascii with an extra vertex property (nx) and a face property.
with open("cube_ascii.ply", "wb") as f:
    f.write(ply_header("ascii", "float", "uchar", "int", "property float nx\n"))
    for v in V:
        f.write(("%r %r %r 0.5\n" % tuple(v)).encode())
    for p in POLYS:
        f.write(("%d %s 7\n" % (len(p), " ".join(map(str, p)))).encode())

# Binary little-endian: float coordinates, uchar/int lists, then an extra element to skip.
with open("cube_le.ply", "wb") as f:
    f.write(ply_header("binary_little_endian", "float", "uchar", "int", "property uchar red\n",
                       "element edge 2\nproperty int vertex1\nproperty list uint16 float32 weights\n"))
    for v in V:
        f.write(struct.pack("<fffB", *v, 200))
    for p in POLYS:
        f.write(struct.pack("<B%diB" % len(p), len(p), *p, 1))
    for e in range(2):
        f.write(struct.pack("<iHff", e, 2, 0.5, 0.25))

# Binary big-endian: double coordinates, ushort/uint lists.
with open("cube_be.ply", "wb") as f:
    f.write(ply_header("binary_big_endian", "double", "ushort", "uint"))
    for v in V:
        f.write(struct.pack(">ddd", *v))
    for p in POLYS:
        f.write(struct.pack(">H%dIB" % len(p), len(p), *p, 1))

with open("cube.pc2", "wb") as f:
    f.write(b"POINTCACHE2\0" + struct.pack("<iiffi", 1, len(V), 0.5, 4.0, len(FRAMES)))
    for fr in FRAMES:
        for v in fr:
            f.write(struct.pack("<fff", *v))

# NPY files as numpy writes them, to compare byte for byte with the Rust writer.
np.save("f64_2x3.npy", np.array([[0.5, -1.0, 2.0], [1e300, 0.0, -0.25]], dtype="<f8"))
np.save("u8_3x2.npy", np.array([[0, 1], [2, 255], [7, 8]], dtype="u1"))
