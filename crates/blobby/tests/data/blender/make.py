#!/usr/bin/env python3
"""Writes the scenes of ../shared/bench/blender/ (Blender 5.0.1's metaball anchors) as blobby
scene files, with the float32 values Blender used (read back into its JSON):

    python3 crates/blobby/tests/data/blender/make.py ../shared/bench/blender

many.toml   256 balls (the scene whose converged surface has 80 bodies)
few.toml    8 balls in a ring
types.toml  a ball, a capsule, a plane, an ellipsoid, a cube and a negative ball
seedmiss.toml (written from its definition: two weak balls whose blob has neither centre)
"""
import json
import math
import os
import sys


def element(e):
    kind = e["type"].lower()
    out = [f'[[group.element]]\ntype = "{kind}"\n',
           "center = [%r, %r, %r]\n" % tuple(e["co"]),
           f"radius = {e['radius']!r}\nstiffness = {e['stiffness']!r}\n"]
    if kind != "ball":
        out.append("size = [%r, %r, %r]\n" % (e["size_x"], e["size_y"], e["size_z"]))
    if e["rotation"] != [1.0, 0.0, 0.0, 0.0]:
        out.append("rotation = [%r, %r, %r, %r]\n" % tuple(e["rotation"]))
    if e["use_negative"]:
        out.append("negative = true\n")
    return "".join(out)


def write(path, threshold, elements, note):
    with open(path, "w") as f:
        f.write(f"# {note}\n# Written by make.py from Blender 5.0.1's parameters.\n")
        f.write(f'[[group]]\nname = "blob"\nkernel = "blender"\nthreshold = {threshold!r}\n\n')
        f.write("\n".join(element(e) for e in elements))


def main():
    src = sys.argv[1] if len(sys.argv) > 1 else "../shared/bench/blender"
    here = os.path.dirname(os.path.abspath(__file__))
    for name, js in [("many", "many_res0.025.json"), ("few", "few_res0.1.json"),
                     ("types", "types_res0.1.json")]:
        d = json.load(open(os.path.join(src, js)))
        p = d["blender_parameters"]
        bodies = d["result"]["trimesh"]["body_count"]
        write(os.path.join(here, name + ".toml"), p["threshold"], p["elements"],
              f"Blender's '{name}' scene ({len(p['elements'])} elements; Blender's mesh at cube "
              f"size {p['resolution']:.3g} has {bodies} bodies).")
    d, ang = 0.6, math.radians(22.5)
    ball = {"type": "BALL", "radius": 1.0, "stiffness": 0.41, "size_x": 1.0, "size_y": 1.0,
            "size_z": 1.0, "rotation": [1.0, 0.0, 0.0, 0.0], "use_negative": False}
    els = [dict(ball, co=[0.0, 0.0, 0.0]),
           dict(ball, co=[d * math.cos(ang), d * math.sin(ang), 0.0])]
    write(os.path.join(here, "seedmiss.toml"), 0.6, els,
          "Two weak balls (stiffness 0.41 < threshold 0.6) 0.6 apart: one small blob around "
          "the midpoint, neither centre inside.")


if __name__ == "__main__":
    main()
