#!/usr/bin/env python3
"""Writes the small hostile input files of tests/data/hostile/ (run from the repository root).

Each file reproduces one case of issue 11 (or a neighbour of it); tests/regressions.rs runs every command
on each of them under a memory cap and a timeout. Large cases (a 200k-vertex polygon, a resample gap,
damaged libraries) are made by the test itself at run time, so that the repository stays small.
"""
import struct
from pathlib import Path

out = Path("tests/data/hostile")
out.mkdir(parents=True, exist_ok=True)
tri = "v 0 0 0\nv 1 0 0\nv 0 1 0\n"


def write(name, data):
    (out / name).write_bytes(data if isinstance(data, bytes) else data.encode())


# Item 2: every face on one edge (a non-manifold fan of 10,000 faces).
write("dup_faces_10k.obj", tri + "f 1 2 3\n" * 10_000)
# Item 7: cut inside the last z coordinate, before the faces; a UTF-8 BOM; a first frame without faces.
write("truncated_z.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0.12")
write("bom.obj", b"\xef\xbb\xbf" + (tri + "f 1 2 3\n").encode())
write("no_faces.obj", tri)
# Neighbours: huge and negative indices, non-finite numbers, a NUL byte, a line of 64 KiB.
write("index_overflow.obj", tri + "f 1 2 99999999999999999999\n")
write("negative_index.obj", tri + "f -1 -2 -4\n")
write("nan.obj", "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
write("nul.obj", b"v 0 0 0\nv 1 \x00 0\nv 0 1 0\nf 1 2 3\n")
write("long_line.obj", tri + "f 1 2 3 " + "1 " * 32_768 + "\n")
# PLY: counts far beyond the file size, ascii and binary; a body cut short.
write("ply_huge_count.ply", "ply\nformat ascii 1.0\nelement vertex 4000000000\nproperty float x\n"
      "property float y\nproperty float z\nend_header\n0 0 0\n")
write("ply_binary_huge_faces.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"
      b"property float y\nproperty float z\nelement face 2000000000\nproperty list uchar int vertex_indices\n"
      b"end_header\n" + struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0) + b"\x03" + struct.pack("<3i", 0, 1, 2))
write("ply_bom.ply", b"\xef\xbb\xbfply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
      b"property float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n")
# PC2: a header promising 2^31-1 points and samples in a 32-byte file.
write("huge_header.pc2", b"POINTCACHE2\x00" + struct.pack("<iiffi", 1, 2**31 - 1, 0.0, 1.0, 2**31 - 1))
# BVH: an absurd offset; a channel count of 99.
bvh = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Knee
  {
    OFFSET %s
    CHANNELS %s
    End Site
    {
      OFFSET 0 -10 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.033333
0 0 0 0 0 0 0 0 0
0 0 0 0 0 10 0 0 0
"""
write("bvh_offset_1e300.bvh", bvh % ("1e300 0 0", "3 Zrotation Xrotation Yrotation"))
write("bvh_channels_99.bvh", bvh % ("0 -10 0", "99 Zrotation Xrotation Yrotation"))
