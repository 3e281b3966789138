#!/usr/bin/env python3
"""Paired A/B of two blobby command lines in new processes: in every round, each volume and
thread count runs once with A and once with B, back to back in random order; prints the
medians and the median of the pairs' ratios B/A (with quartiles). On a machine whose speed
drifts, the pairs' ratios resolve differences of a few percent that unpaired medians do not.

    python3 bench/ab.py OLD_BLOBBY NEW_BLOBBY [--volumes blobs256,gyroid256] [--threads 1,2]
        (a volume may also be a scene, SCENE.toml or SCENE.toml@RESOLUTION: meshed brick by brick)
        [--rounds 12] [--method mc33] [--env-b NAME=VALUE] [--normals none] [--sampling bricks]
    python3 bench/ab.py OLD_EXTRACT_LOOP NEW_EXTRACT_LOOP --library [--reps 10] [--reuse] ...

The volumes are those `bench/compare.py` writes (run it once first), under
~/.cache/blobby-bench/data. The extract stage of `--timings` is compared; with `--library`, A
and B are builds of `examples/extract_loop` (`target/release/examples/extract_loop`, copied
aside), each run repeating the extraction `--reps` times in one process (with `--reuse`, into
the mesh of the run before), and the median of the repeats after the first is compared.
Normals are off unless `--normals` names a mode (the extract stage then includes them).
"""
import argparse
import json
import os
import random
import statistics
import subprocess
import time

DATA = os.path.expanduser("~/.cache/blobby-bench/data")
VOLUMES = {"blobs256": ("blobs256.npy", 0.5), "blobs512": ("blobs512.npy", 0.5),
           "gyroid256": ("gyroid256.npy", 0.0), "ct": ("ct512x512x600.npy", 300.0)}


def run(exe, volume, threads, method, env, library=None, normals="none", sampling="bricks"):
    if volume.partition("@")[0].endswith(".toml"):
        # A scene, brick by brick (the sparse field path): SCENE.toml or SCENE.toml@RESOLUTION.
        scene, _, res = volume.partition("@")
        out = os.path.join(DATA, "ab-out.ply")
        p = subprocess.run([exe, "mesh", scene, "--sampling", sampling, "--method", method,
                            "--normals", normals, "--threads", str(threads), "--timings",
                            "--quiet", "-o", out] + (["--resolution", res] if res else []),
                           capture_output=True, text=True, env=env, check=True)
        return json.loads([l for l in p.stderr.splitlines() if l.startswith("{")][-1])["extract"]
    name, iso = VOLUMES[volume]
    if library is not None:
        reps, reuse = library
        args = [exe, os.path.join(DATA, name), str(iso), "mc" if method == "mc" else "mc33",
                str(threads), str(reps)] + (["reuse"] if reuse else [])
        p = subprocess.run(args, capture_output=True, text=True, env=env, check=True)
        return json.loads(p.stdout.strip().splitlines()[-1])["rest_median"]
    out = os.path.join(DATA, "ab-out.ply")
    p = subprocess.run([exe, "mesh", "--volume", os.path.join(DATA, name), "--iso", str(iso),
                        "--method", method, "--normals", normals, "--threads", str(threads),
                        "--timings", "--quiet", "-o", out],
                       capture_output=True, text=True, env=env, check=True)
    return json.loads([l for l in p.stderr.splitlines() if l.startswith("{")][-1])["extract"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--volumes", default="blobs256,gyroid256")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--rounds", type=int, default=12)
    ap.add_argument("--method", default="mc33")
    ap.add_argument("--env-b", action="append", default=[],
                    help="NAME=VALUE set for B's runs only (the same binary with a switch)")
    ap.add_argument("--library", action="store_true",
                    help="A and B are extract_loop builds: repeated extractions in one process")
    ap.add_argument("--reps", type=int, default=10, help="with --library: extractions a run")
    ap.add_argument("--reuse", action="store_true", help="with --library: into the same mesh")
    ap.add_argument("--normals", default="none",
                    help="normals of the timed meshes (none, the default; gradient, grid, faces)")
    ap.add_argument("--sampling", default="bricks",
                    help="how scenes are sampled (bricks, the default; auto, dense)")
    a = ap.parse_args()
    library = (max(a.reps, 2), a.reuse) if a.library else None
    env_a = dict(os.environ)
    env_b = dict(os.environ, **dict(kv.split("=", 1) for kv in a.env_b))
    cases = [(v, int(t)) for v in a.volumes.split(",") for t in a.threads.split(",")]
    rng = random.Random(1)
    pairs = {c: [] for c in cases}
    for _ in range(a.rounds):
        rng.shuffle(cases)
        for v, t in cases:
            order = [("a", a.a, env_a), ("b", a.b, env_b)]
            rng.shuffle(order)
            got = {}
            for key, exe, env in order:
                time.sleep(0.15)
                got[key] = run(exe, v, t, a.method, env, library, a.normals, a.sampling)
            pairs[(v, t)].append((got["a"], got["b"]))
    for (v, t), ps in sorted(pairs.items()):
        r = sorted(b / x for x, b in ps)
        print(f"{v:10s} {t} thread(s): A {statistics.median(x for x, _ in ps) * 1e3:8.2f} ms  "
              f"B {statistics.median(b for _, b in ps) * 1e3:8.2f} ms  B/A {statistics.median(r):.3f} "
              f"(quartiles {r[len(r) // 4]:.3f} to {r[3 * len(r) // 4]:.3f})")


if __name__ == "__main__":
    main()
