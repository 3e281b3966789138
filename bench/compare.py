#!/usr/bin/env python3
"""blobby side by side with VTK, scikit-image and PyMCubes, on the same data, machine and threads.

    python3 bench/compare.py                      # everything (about 10 minutes, 3 GiB of data)
    python3 bench/compare.py --quick              # blobs256 and the 256-ball scene only
    python3 bench/compare.py --reps 5 --volumes blobs512,ct --threads 1,2

On first use it makes a virtual environment under $BLOBBY_BENCH (default ~/.cache/blobby-bench),
installs the peers there from PyPI (pinned below) and runs itself again inside it. It builds
blobby (release), writes the volumes and scenes into $BLOBBY_BENCH/data, runs every tool --reps
times and prints one markdown table: tool, data, threads, median seconds, voxels per second,
triangles, and the ratio of the tool's time to blobby's (Marching Cubes 33, same threads).

Two protocols (--protocol). `process`, the default: every timed run of every tool is a new
process, blobby's command line or a new Python for a peer (which first runs the peer on a small
ball to load and initialise it), in rounds over every tool, each round in its own seeded order,
with a short rest before each run. `library`:
every tool extracts again and again in one process (blobby through examples/extract_loop), the
first run left out; the application that embeds an extractor. The two differ on this machine
because memory that a process touches for the first time costs more than memory it reuses.

What is timed: extraction alone. For blobby, the `extract` stage of `blobby mesh --timings`
(classification, counting, vertices, triangles: everything between the volume in memory and the
mesh in memory; normals off, as for the peers). For the peers, the call of their extraction
function on an array already in memory (VTK's filter Update with normals, gradients and scalars
off, its SMP backend set to STDThread with the thread count). Freeing a mesh is timed for no
tool: a peer's output is let go after its clock stops, blobby's last mesh before its clock
starts (examples/extract_loop). The read-once bound is a parallel
sum over the volume in memory (`examples/read_bound.rs`). Metaball scenes are timed from the scene
in memory to the mesh (field sampling included); Blender's figure is the one recorded in
../shared/bench/blender/ when that file is there (Blender is not installed by this script).
"""
import argparse
import json
import math
import os
import platform
import random
import statistics
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CACHE = os.path.expanduser(os.environ.get("BLOBBY_BENCH", "~/.cache/blobby-bench"))
VENV = os.path.join(CACHE, "venv")
DATA = os.path.join(CACHE, "data")
PEERS = ["numpy==2.4.6", "scikit-image==0.26.0", "vtk==9.7.2", "PyMCubes==0.1.6"]
BLOBBY = os.path.join(ROOT, "target", "release", "blobby")
BLENDER_JSON = os.path.join(ROOT, "..", "shared", "bench", "blender", "many_res0.025.json")


# Seconds of rest before each timed run. Without it, a run that starts right after VTK's
# extraction takes up to twice as long (measured: blobby on the gyroid 0.18 s median against
# 0.089 s with 0.1 s of rest; VTK's worker threads seem to stay busy for a moment after their
# work is done), so the order of the round-robin would decide the table.
PAUSE = 0.2


def ensure_venv():
    """Re-runs this script inside the virtual environment, making it first if need be."""
    py = os.path.join(VENV, "bin", "python")
    if os.path.realpath(sys.prefix) == os.path.realpath(VENV):
        return
    if not os.path.exists(py):
        print(f"making {VENV} and installing {' '.join(PEERS)}", file=sys.stderr)
        subprocess.check_call([sys.executable, "-m", "venv", VENV])
        subprocess.check_call([py, "-m", "pip", "install", "--quiet", *PEERS])
    os.execv(py, [py, os.path.abspath(__file__), *sys.argv[1:]])


# ------------------------------------------------------------------------------------------
# data


def blobs(n):
    """64 soft-object blobs on [-1, 1]^3 sampled at n^3 nodes (both ends), f32, x fastest:
    f = sum (1 - (r/R)^2)^3 inside each ball's support; inside where f > 0.5."""
    import numpy as np

    rng = np.random.default_rng(20261214)
    centres = rng.uniform(-0.65, 0.65, size=(64, 3))
    radii = rng.uniform(0.15, 0.35, size=64)
    x = np.linspace(-1.0, 1.0, n)
    h = x[1] - x[0]
    f = np.zeros((n, n, n), dtype=np.float32)  # [k, j, i]
    for c, r in zip(centres, radii):
        lo = [max(0, int(math.floor((c[a] - r + 1.0) / h))) for a in range(3)]
        hi = [min(n, int(math.ceil((c[a] + r + 1.0) / h)) + 1) for a in range(3)]
        zz, yy, xx = np.meshgrid(x[lo[2]:hi[2]], x[lo[1]:hi[1]], x[lo[0]:hi[0]], indexing="ij")
        t = ((xx - c[0]) ** 2 + (yy - c[1]) ** 2 + (zz - c[2]) ** 2) / (r * r)
        w = np.where(t < 1.0, (1.0 - t) ** 3, 0.0)
        f[lo[2]:hi[2], lo[1]:hi[1], lo[0]:hi[0]] += w.astype(np.float32)
    return f


def gyroid(n):
    """sin X cos Y + sin Y cos Z + sin Z cos X, X = 8 pi x on [-1, 1]: open at the box."""
    import numpy as np

    x = (np.linspace(-1.0, 1.0, n) * 8.0 * math.pi).astype(np.float64)
    zz, yy, xx = np.meshgrid(x, x, x, indexing="ij")
    g = np.sin(xx) * np.cos(yy) + np.sin(yy) * np.cos(zz) + np.sin(zz) * np.cos(xx)
    return g.astype(np.float32)


def make_volumes(names, ct_slices):
    """Writes NAME.npy (numpy C order [k, j, i] = x fastest) unless present; returns
    {name: (path, iso, voxels)}."""
    import numpy as np

    os.makedirs(DATA, exist_ok=True)
    out = {}
    for name in names:
        if name == "ct":
            path = os.path.join(DATA, f"ct512x512x{ct_slices}.npy")
            if not os.path.exists(path):
                subprocess.check_call(
                    ["cargo", "run", "--quiet", "--release", "-p", "blobby", "--example",
                     "phantom", "--", path, "512", "512", str(ct_slices), "0.5"], cwd=ROOT)
            out[name] = (path, 300.0, 512 * 512 * ct_slices)
            continue
        n = int(name[-3:])
        path = os.path.join(DATA, f"{name}.npy")
        if not os.path.exists(path):
            print(f"writing {path}", file=sys.stderr)
            v = blobs(n) if name.startswith("blobs") else gyroid(n)
            np.save(path, v)
        out[name] = (path, 0.5 if name.startswith("blobs") else 0.0, n ** 3)
    return out


def ball_scene(path, balls):
    """Blender balls: random.Random(1234), per ball uniform(-2, 2) x3 then uniform(0.2, 0.5)
    radius (the 256-ball scene of ../shared/bench/blender), stiffness 2, threshold 0.6.
    Larger counts shrink the radii so that the surface stays about as busy."""
    rnd = random.Random(1234)
    scale = (256.0 / balls) ** (1.0 / 3.0)
    with open(path, "w") as f:
        f.write('[[group]]\nname = "balls"\nkernel = "blender"\nthreshold = 0.6\n\n')
        for _ in range(balls):
            c = [rnd.uniform(-2, 2) for _ in range(3)]
            r = rnd.uniform(0.2, 0.5) * (scale if balls > 256 else 1.0)
            f.write("[[group.element]]\ntype = \"ball\"\n")
            f.write(f"center = [{c[0]!r}, {c[1]!r}, {c[2]!r}]\nradius = {r!r}\nstiffness = 2.0\n\n")
        f.write('[[shape]]\ntype = "group"\ngroup = "balls"\n')


# ------------------------------------------------------------------------------------------
# tools


def run_blobby(args, threads):
    """Runs blobby; returns (extract seconds, triangles, peak RSS bytes, vertices)."""
    out = os.path.join(CACHE, "out.ply")
    cmd = [BLOBBY, "mesh", *args, "--normals", "none", "--threads", str(threads), "--timings",
           "--quiet", "-o", out]
    p = subprocess.run(cmd, stderr=subprocess.PIPE, text=True)
    err = p.stderr
    if p.returncode != 0:
        sys.exit(f"blobby failed: {' '.join(cmd)}\n{err}")
    timings = json.loads([line for line in err.splitlines() if line.startswith("{")][-1])
    with open(out, "rb") as f:
        head = f.read(4096).split(b"end_header")[0].decode("ascii", "replace")
    counts = {line.split()[1]: int(line.split()[2]) for line in head.splitlines()
              if line.startswith("element ")}
    tris, verts = counts["face"], counts["vertex"]
    # Peak resident memory as blobby itself reads it (VmHWM: since its exec, unlike the
    # rusage of a child forked from this Python process).
    return timings["extract"], tris, timings.get("peak_memory_bytes", 0), verts


def read_bound(path, threads):
    exe = os.path.join(ROOT, "target", "release", "examples", "read_bound")
    r = subprocess.run([exe, path, str(threads), "7"], capture_output=True, text=True, check=True)
    return json.loads(r.stdout)["seconds"]


def peer_runners(vol, iso):
    """{tool: (threads, run)}: run() extracts and returns (triangle count, output); the caller
    stops its clock before it lets the output go, so that freeing the mesh is not timed (as
    blobby's extract stage does not free its mesh)."""
    import numpy as np

    runners = {}

    def skimage_run():
        from skimage import measure

        out = measure.marching_cubes(vol, level=iso)
        return len(out[1]), out

    runners["scikit-image marching_cubes"] = (1, skimage_run)

    def mcubes_run():
        import mcubes

        out = mcubes.marching_cubes(vol, iso)
        return len(out[1]), out

    runners["PyMCubes"] = (1, mcubes_run)

    import vtk
    from vtk.util import numpy_support

    if vtk.vtkSMPTools.GetBackend() != "STDThread":
        vtk.vtkSMPTools.SetBackend("STDThread")
    nz, ny, nx = vol.shape
    img = vtk.vtkImageData()
    img.SetDimensions(nx, ny, nz)
    flat = np.ascontiguousarray(vol).reshape(-1)
    arr = numpy_support.numpy_to_vtk(flat, deep=False)
    img.GetPointData().SetScalars(arr)
    img._keep = (flat, arr)

    def vtk_run(threads):
        def run():
            vtk.vtkSMPTools.Initialize(threads)
            f = vtk.vtkFlyingEdges3D()
            f.SetInputData(img)
            f.SetValue(0, iso)
            f.SetComputeNormals(0)
            f.SetComputeGradients(0)
            f.SetComputeScalars(0)
            f.Update()
            return f.GetOutput().GetNumberOfPolys(), f

        return run

    for t in (1, 2):
        runners[f"vtkFlyingEdges3D t{t}"] = (t, vtk_run(t))
    return runners


def worker(tool, path, iso, threads):
    """One timed extraction by a peer in this (new) process: prints {seconds, triangles}.
    The peer is first run on a small ball (16^3 samples of the volume's type), which loads
    and initialises the library without warming the memory that the full extraction uses."""
    import numpy as np

    vol = np.load(path)
    iso, threads = float(iso), int(threads)
    r = np.linalg.norm(np.indices((16, 16, 16)) - 7.5, axis=0)
    step = 10.0 if np.issubdtype(vol.dtype, np.integer) else 0.1
    small = (iso + (r - 5.0) * step).astype(vol.dtype)
    peer_runners(small, iso)[tool][1]()
    t, run = peer_runners(vol, iso)[tool]
    assert t == threads, (tool, t, threads)
    t0 = time.perf_counter()
    tris, out = run()
    seconds = time.perf_counter() - t0
    del out
    print(json.dumps({"seconds": seconds, "triangles": tris}))


def run_peer_process(tool, path, iso, threads):
    """(seconds, triangles) of one run of `tool` in a new Python process."""
    out = subprocess.run([sys.executable, os.path.abspath(__file__), "--worker", tool, path,
                          str(iso), str(threads)], capture_output=True, text=True, check=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    return r["seconds"], r["triangles"]


def run_blobby_library(path, iso, method, threads, reps, reuse=False):
    """(median seconds of the runs after the first, triangles) of `reps` + 1 extractions in
    one process (examples/extract_loop); with `reuse`, each into the mesh of the one before
    (extract_volume_into)."""
    exe = os.path.join(ROOT, "target", "release", "examples", "extract_loop")
    out = subprocess.run([exe, path, str(iso), method, str(threads), str(reps + 1)]
                         + (["reuse"] if reuse else []),
                         capture_output=True, text=True, check=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    return r["rest_median"], r["triangles"]


# ------------------------------------------------------------------------------------------


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--volumes", default="blobs256,blobs512,gyroid256,ct")
    ap.add_argument("--ct-slices", type=int, default=600)
    ap.add_argument("--scenes", default="256,1000,10000")
    ap.add_argument("--peers", default="vtk,skimage,pymcubes",
                    help="which peers to run (skimage and PyMCubes are slow on big volumes)")
    ap.add_argument("--quick", action="store_true", help="blobs256 and the 256-ball scene only")
    ap.add_argument("--protocol", choices=("process", "library"), default="process",
                    help="process: every timed run of every tool in a new process (blobby's "
                         "command line; each peer in a new Python); library: every tool "
                         "extracts again and again in one process (blobby through "
                         "examples/extract_loop), the first run left out")
    ap.add_argument("--worker", nargs=4, metavar=("TOOL", "VOLUME", "ISO", "THREADS"),
                    help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker:
        return worker(*a.worker)
    if a.quick:
        a.volumes, a.scenes = "blobs256", "256"
    ensure_venv()
    import numpy as np

    threads = [int(t) for t in a.threads.split(",")]
    subprocess.check_call(["cargo", "build", "--quiet", "--release", "-p", "blobby", "--example",
                           "read_bound", "--example", "phantom", "--example", "extract_loop"],
                          cwd=ROOT)
    subprocess.check_call(["cargo", "build", "--quiet", "--release", "-p", "blobby-cli"], cwd=ROOT)
    names = [v for v in a.volumes.split(",") if v]
    vols = make_volumes(names, a.ct_slices)
    rows = []  # (tool, data, threads, seconds, voxels, triangles, blobby key)
    notes = []
    for name in names:
        path, iso, voxels = vols[name]
        best = {}
        configs = [(m, label, t) for m, label in (("mc33", "blobby MC33"), ("mc", "blobby classic"))
                   for t in threads]
        vol = np.load(path)
        want = set(a.peers.split(","))
        peers = []
        for tool, (t, run) in peer_runners(vol, iso).items():
            key = "vtk" if tool.startswith("vtk") else tool.split()[0].lower().replace("-", "")
            if key not in want and not (key == "scikitimage" and "skimage" in want):
                continue
            if t in threads:
                peers.append((tool, t, run))
        all_runs = {c: [] for c in configs}
        reused = []
        peer_runs = {tool: [] for tool, _, _ in peers}
        peer_tris = {}
        if a.protocol == "process":
            # Rounds over every configuration, blobby's and the peers', so that a burst of load
            # on this shared machine does not fall on one configuration's runs alone; each
            # round in its own (seeded) order, so that no configuration always follows the
            # same one (a run right after VTK's is slower, whatever the tool).
            jobs = [("blobby", c) for c in configs] + [("peer", p) for p in peers]
            for rep in range(a.reps):
                order = list(jobs)
                random.Random(rep).shuffle(order)
                for kind, job in order:
                    time.sleep(PAUSE)
                    if kind == "blobby":
                        all_runs[job].append(run_blobby(
                            ["--volume", path, "--iso", str(iso), "--method", job[0]], job[2]))
                    else:
                        tool, t, _ = job
                        s, peer_tris[tool] = run_peer_process(tool, path, iso, t)
                        peer_runs[tool].append(s)
        else:
            # Each configuration repeats in its own process: blocks, not a round-robin.
            for c in configs:
                time.sleep(PAUSE)
                s, tris = run_blobby_library(path, iso, c[0], c[2], a.reps)
                all_runs[c].append((s, tris, 0, 0))
            # For information (the peers have no such call): an application extracting
            # again and again into one mesh.
            for t in threads:
                time.sleep(PAUSE)
                s, tris = run_blobby_library(path, iso, "mc33", t, a.reps, reuse=True)
                reused.append(("blobby MC33, mesh reused", name, t, s, voxels, tris))
            for tool, _, run in peers:
                time.sleep(PAUSE)
                run()  # warm-up, left out as blobby's first run is
                for _ in range(a.reps):
                    t0 = time.perf_counter()
                    peer_tris[tool], out = run()
                    peer_runs[tool].append(time.perf_counter() - t0)
                    del out
        for method, label, t in configs:
            runs = all_runs[(method, label, t)]
            s = statistics.median(r[0] for r in runs)
            rows.append((label, name, t, s, voxels, runs[0][1]))
            if method == "mc33":
                best[t] = s
                rss = max(r[2] for r in runs)
                if t == threads[-1] and a.protocol == "process":
                    vol_bytes = voxels * np.load(path, mmap_mode="r").dtype.itemsize
                    mesh = runs[0][1] * 12 + runs[0][3] * 12  # positions + triangles
                    notes.append(f"{name}: peak resident memory {rss / 2**20:.0f} MiB = volume "
                                 f"{vol_bytes / 2**20:.0f} MiB + "
                                 f"{(rss - vol_bytes) / max(mesh, 1):.2f} x mesh "
                                 f"(~{mesh / 2**20:.0f} MiB)")
        for t in threads:
            b = read_bound(path, t)
            rows.append(("read once (bound)", name, t, b, voxels, None))
            notes.append(f"{name}: blobby MC33 at {t} thread(s) takes {best[t] / b:.1f}x the "
                         f"read-once bound")
        rows.extend(reused)
        for tool, t, _ in peers:
            rows.append((tool, name, t, statistics.median(peer_runs[tool]), voxels, peer_tris[tool]))
        del vol
    # Metaball scenes.
    for balls in [int(b) for b in a.scenes.split(",") if b]:
        scene = os.path.join(DATA, f"balls{balls}.toml")
        ball_scene(scene, balls)
        grids = [("cell 0.025", ["--cell-size", "0.025"])] if balls == 256 else \
            [("512", ["--resolution", "512"]), ("1024", ["--resolution", "1024"])]
        # Rounds over every grid and thread count of the scene, each in its own seeded order,
        # as for the volumes: a slow spell of this machine (tens of seconds) then falls on one
        # run of each configuration, not on all the runs of the larger grid, so the growth from
        # one grid to the next is not the spell's.
        jobs = [(label, tuple(flags), t) for label, flags in grids for t in threads]
        all_runs = {job: [] for job in jobs}
        for rep in range(a.reps):
            order = list(jobs)
            random.Random(rep).shuffle(order)
            for job in order:
                time.sleep(PAUSE)
                all_runs[job].append(run_blobby([scene, *job[1]], job[2]))
        for label, flags, t in jobs:
            runs = all_runs[(label, flags, t)]
            s = statistics.median(r[0] for r in runs)
            rows.append(("blobby MC33", f"{balls} balls, {label}", t, s, None, runs[0][1]))
        if balls == 256 and os.path.exists(BLENDER_JSON):
            with open(BLENDER_JSON) as f:
                rec = json.load(f)
            r = rec["result"]
            rows.append((f"Blender {rec['env']['bpy_version']} (recorded: CPU s)",
                         "256 balls, cell 0.025", 1, r["timing"]["tessellate_cpu_s"]["median"],
                         None, r["trimesh"]["triangles"]))
    # Table.
    ref = {(r[1], r[2]): r[3] for r in rows if r[0] == "blobby MC33"}
    print(f"\nMachine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs; "
          f"{platform.platform()}; reps {a.reps}; protocol {a.protocol}\n")
    print("| tool | data | threads | median s | voxels/s | triangles | time / blobby MC33 |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for tool, data, t, s, voxels, tris in rows:
        vps = f"{voxels / s / 1e6:,.0f} M" if voxels else ""
        base = ref.get((data, t))
        ratio = f"{s / base:.2f}" if base else ""
        print(f"| {tool} | {data} | {t} | {s:.4f} | {vps} | "
              f"{'' if tris is None else f'{tris:,}'} | {ratio} |")
    print()
    for n in notes:
        print(f"- {n}")


if __name__ == "__main__":
    main()
