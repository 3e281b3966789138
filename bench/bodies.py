#!/usr/bin/env python3
"""Which bodies of a fine mesh a coarse mesh of the same scene misses, joins or splits
(standard library only; binary little-endian PLY as `blobby mesh` writes it):

    blobby mesh crates/blobby/tests/data/blender/many.toml --cell-size 0.025 -o fine.ply
    blobby mesh crates/blobby/tests/data/blender/many.toml --cell-size 0.1 -o coarse.ply
    python3 bench/bodies.py fine.ply coarse.ply

Labels the components of each mesh, maps every coarse vertex to the body of its nearest fine
vertex, and prints the fine bodies no coarse vertex maps to (missed), the coarse components
that map to several fine bodies (joined) and the fine bodies several coarse components map
to (split). For bodies joined, it prints the width of the gap between them on the fine
mesh (the least distance between their vertices; between consecutive bodies of a group),
and for bodies split, an estimate of the neck's width where the coarse mesh cut it.
"""
import collections
import re
import struct
import sys


def load(path):
    d = open(path, "rb").read()
    h = d.index(b"end_header\n") + 11
    head = d[:h].decode()
    n = int(re.search(r"element vertex (\d+)", head).group(1))
    nf = int(re.search(r"element face (\d+)", head).group(1))
    stride = 4 * head.count("property float")
    vs = [struct.unpack_from("<3f", d, h + i * stride) for i in range(n)]
    parent = list(range(n))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    o = h + n * stride
    for _ in range(nf):
        a, b, c = struct.unpack_from("<3i", d, o + 1)
        o += 13
        ra = find(a)
        parent[find(b)] = ra
        parent[find(c)] = ra
    roots = [find(i) for i in range(n)]
    ids = {r: i for i, r in enumerate(sorted(set(roots)))}
    return vs, [ids[r] for r in roots], len(ids)


def main():
    fv, fl, fn = load(sys.argv[1])
    cv, cl, cn = load(sys.argv[2])
    h = 0.1
    grid = collections.defaultdict(list)
    for i, p in enumerate(fv):
        grid[tuple(int(p[k] // h) for k in range(3))].append(i)
    to_fine = collections.defaultdict(set)
    for i, p in enumerate(cv):
        key = tuple(int(p[k] // h) for k in range(3))
        best, bd = None, float("inf")
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    for j in grid.get((key[0] + dx, key[1] + dy, key[2] + dz), ()):
                        q = fv[j]
                        dd = sum((p[k] - q[k]) ** 2 for k in range(3))
                        if dd < bd:
                            best, bd = j, dd
        if best is not None:
            to_fine[cl[i]].add(fl[best])
    to_coarse = collections.defaultdict(set)
    for c, fs in to_fine.items():
        for f in fs:
            to_coarse[f].add(c)
    print(f"fine bodies {fn}, coarse components {cn}")
    print("missed:", [f for f in range(fn) if f not in to_coarse])
    joined = [sorted(fs) for fs in to_fine.values() if len(fs) > 1]
    print("joined:", joined)
    # The gap between joined bodies: the least distance between their fine vertices.
    for fs in joined:
        gaps = []
        for a, b in zip(fs, fs[1:]):
            near = {}
            for j, p in enumerate(fv):
                if fl[j] == a:
                    near.setdefault(tuple(int(p[k] // h) for k in range(3)), []).append(p)
            best = float("inf")
            for j, p in enumerate(fv):
                if fl[j] != b:
                    continue
                key = tuple(int(p[k] // h) for k in range(3))
                for dx in (-1, 0, 1):
                    for dy in (-1, 0, 1):
                        for dz in (-1, 0, 1):
                            for q in near.get((key[0] + dx, key[1] + dy, key[2] + dz), ()):
                                best = min(best, sum((p[k] - q[k]) ** 2 for k in range(3)))
            gaps.append(f"{a}-{b}: {best ** 0.5:.4f}")
        print("  gap", ", ".join(gaps))
    split = [f for f, cs in to_coarse.items() if len(cs) > 1]
    print("split:", split)
    # The neck where a body is cut: between the nearest vertices of two of its coarse
    # pieces, twice the distance from their midpoint to the fine surface (the midpoint lies
    # in the neck, which the coarse lattice cut).
    pieces = collections.defaultdict(list)
    for i, c in enumerate(cl):
        pieces[c].append(cv[i])
    for f in split:
        cs = sorted(to_coarse[f])
        body = [fv[j] for j in range(len(fv)) if fl[j] == f]
        necks = []
        for a, b in zip(cs, cs[1:]):
            near = {}
            for p in pieces[a]:
                near.setdefault(tuple(int(p[k] // h) for k in range(3)), []).append(p)
            best, pair = float("inf"), None
            for p in pieces[b]:
                key = tuple(int(p[k] // h) for k in range(3))
                for dx in (-1, 0, 1):
                    for dy in (-1, 0, 1):
                        for dz in (-1, 0, 1):
                            for q in near.get((key[0] + dx, key[1] + dy, key[2] + dz), ()):
                                dd = sum((p[k] - q[k]) ** 2 for k in range(3))
                                if dd < best:
                                    best, pair = dd, (p, q)
            if pair is None:
                necks.append(f"{a}/{b}: far apart")
                continue
            m = [(pair[0][k] + pair[1][k]) / 2 for k in range(3)]
            r = min(sum((p[k] - m[k]) ** 2 for k in range(3)) for p in body) ** 0.5
            necks.append(f"{a}/{b}: {2 * r:.4f}")
        print(f"  neck of {f}", ", ".join(necks))


if __name__ == "__main__":
    main()
