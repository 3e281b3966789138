#!/usr/bin/env python3
"""Writes the large scenes of docs/PERFORMANCE.md ("Large scenes and hostile input") into a
folder (standard library only):

    python3 bench/big_scenes.py ~/.cache/blobby-bench/scenes

groups.toml      10,000 metaball groups of two balls (resolution 200)
spheres10k.toml  a union of 10,000 SDF spheres (resolution 128)
spheres100k.toml a union of 100,000 SDF spheres (resolution 128)
toml200k.toml    200,000 balls as TOML inline tables
tables200k.toml  200,000 balls as [[group.element]] tables
csv1m.toml       1,000,000 balls from balls1m.csv
npy1m.toml       1,000,000 balls from balls1m.npy (float32, shape (1000000, 4))
"""
import os
import random
import struct
import sys


def spheres(path, n, seed, rmin, rmax):
    rnd = random.Random(seed)
    with open(path, "w") as f:
        f.write('[mesh]\nresolution = 128\n\n[[shape]]\ntype = "union"\nchildren = [\n')
        for _ in range(n):
            c = [rnd.uniform(-50, 50) for _ in range(3)]
            f.write('  { type = "sphere", radius = %.3f, translate = [%.3f, %.3f, %.3f] },\n'
                    % (rnd.uniform(rmin, rmax), *c))
        f.write("]\n")


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else "."
    os.makedirs(out, exist_ok=True)
    rnd = random.Random(3)
    with open(os.path.join(out, "groups.toml"), "w") as f:
        f.write("[mesh]\nresolution = 200\n")
        for _ in range(10000):
            x, y, z = (rnd.uniform(-50, 50) for _ in range(3))
            f.write("[[group]]\nelement = [{ center = [%.3f, %.3f, %.3f], radius = 1.0 }, "
                    "{ center = [%.3f, %.3f, %.3f], radius = 0.8 }]\n" % (x, y, z, x + 0.6, y, z))
    spheres(os.path.join(out, "spheres10k.toml"), 10000, 2, 1.5, 3.0)
    spheres(os.path.join(out, "spheres100k.toml"), 100000, 5, 0.8, 1.5)
    rnd = random.Random(1)
    with open(os.path.join(out, "toml200k.toml"), "w") as f:
        f.write('[mesh]\nresolution = 64\n\n[[group]]\nname = "g"\nkernel = "blender"\n'
                "threshold = 0.6\nelement = [\n")
        for _ in range(200000):
            f.write("  { center = [%.3f, %.3f, %.3f], radius = %.3f },\n"
                    % (*(rnd.uniform(-50, 50) for _ in range(3)), rnd.uniform(0.3, 1)))
        f.write("]\n")
    rnd = random.Random(5)
    with open(os.path.join(out, "tables200k.toml"), "w") as f:
        f.write('[mesh]\nresolution = 64\n\n[[group]]\nname = "g"\n')
        for _ in range(200000):
            f.write("[[group.element]]\ncenter = [%.3f, %.3f, %.3f]\nradius = %.3f\n"
                    % (*(rnd.uniform(-50, 50) for _ in range(3)), rnd.uniform(0.3, 0.9)))
    n = 1000000
    rnd = random.Random(4)
    balls = [(rnd.uniform(-100, 100), rnd.uniform(-100, 100), rnd.uniform(-100, 100),
              rnd.uniform(0.3, 0.6)) for _ in range(n)]
    with open(os.path.join(out, "balls1m.csv"), "w") as f:
        f.write("x,y,z,radius\n")
        f.writelines("%.4f,%.4f,%.4f,%.3f\n" % b for b in balls)
    header = "{'descr': '<f4', 'fortran_order': False, 'shape': (%d, 4), }" % n
    header += " " * (64 - (10 + len(header) + 1) % 64) + "\n"
    with open(os.path.join(out, "balls1m.npy"), "wb") as f:
        f.write(b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode())
        f.write(b"".join(struct.pack("<4f", *b) for b in balls))
    for name, data in [("csv1m.toml", "balls1m.csv"), ("npy1m.toml", "balls1m.npy")]:
        with open(os.path.join(out, name), "w") as f:
            f.write('[[group]]\nelement_file = "%s"\n' % data)


if __name__ == "__main__":
    main()
