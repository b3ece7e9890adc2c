#!/usr/bin/env python3
"""Issue 17 item 5's measurement: how many of a simulated block's true faces become tie planes,
and how pure the tie planes' members are.

A face is *eligible* when it is a roof face or a ramp of the scene (the simulator's planes.json
`kind`: roof_flat, roof_gable, roof_hip, ramp) and at least `--min-strips` strips see it with at
least `--min-pulses` returns each (truth/<strip>_points.las carries each return's scene plane
id). A tie plane of out/planes.json *finds* the face that most of its members' sampled points
lie on; the face counts as found when such a tie plane has members from at least two strips.
A member's purity is the share of its sampled points on its own majority face (the sampled
indices point into the strip's LAS, which holds the same returns in the same order as the
truth file).

    python3 benches/plane_yield.py --block /tmp/sparse            # simulates it when missing
    python3 benches/plane_yield.py --block DIR --json yield.json

The sparse block of the issue is the default: five strips at 1000 m above ground, 20 kHz
(about 1 point/m²). Needs target/release/rigor, numpy and laspy (test oracles only).
"""

import argparse
import collections
import json
import os
import re

import laspy
import numpy as np

from drift_block import run  # this folder's: rigor in target/release, exit on failure

FACES = ("roof_flat", "roof_gable", "roof_hip", "ramp")


def sparse_block(path, seed, height, rate):
    cfg = path + ".sim.toml"
    open(cfg, "w").write(f"""seed = {seed}
[scene]
buildings = 60
trees = 150
ramps = 4
embankments = 2
[flight]
strips = 5
cross_strips = 0
second_height_strips = 0
length_m = 900.0
height_agl_m = {height}
[scanner]
pulse_rate_hz = {rate}
""")
    run("simulate", "--config", cfg, "-o", path)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--block", required=True)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--height", type=float, default=1000.0)
    ap.add_argument("--rate", type=float, default=20000.0)
    ap.add_argument("--min-strips", type=int, default=2)
    ap.add_argument("--min-pulses", type=int, default=100)
    ap.add_argument("--cell", type=float, help="rigor planes --cell (m)")
    ap.add_argument("--json")
    a = ap.parse_args()
    if not os.path.exists(os.path.join(a.block, "project.toml")):
        sparse_block(a.block, a.seed, a.height, a.rate)
    project = os.path.join(a.block, "project.toml")
    planes_json = os.path.join(a.block, "out", "planes.json")
    if a.cell or not os.path.exists(planes_json):
        run("planes", "--project", project, *(["--cell", str(a.cell)] if a.cell else []))
    kind = {p["id"]: p["kind"] for p in json.load(open(os.path.join(a.block, "planes.json")))["planes"]}
    strips = sorted(re.findall(r'name = "([^"]+)"', open(project).read()))
    truth = {}
    counts = collections.defaultdict(dict)
    for s in strips:
        ids = np.asarray(laspy.read(os.path.join(a.block, "truth", f"{s}_points.las"))["plane_id"]).astype(np.int64)
        truth[s] = ids
        u, c = np.unique(ids[ids >= 0], return_counts=True)
        for pid, n in zip(u.tolist(), c.tolist()):
            counts[pid][s] = n
    eligible = {pid for pid, by in counts.items() if kind.get(pid) in FACES
                and sum(1 for n in by.values() if n >= a.min_pulses) >= a.min_strips}
    doc = json.load(open(planes_json))
    found = collections.defaultdict(set)
    purities = []
    for t in doc["tie_planes"]:
        votes = collections.Counter()
        for m in t["members"]:
            ids = truth[m["strip"]][np.asarray(m["indices"], dtype=np.int64)]
            c = collections.Counter(ids.tolist())
            face, n = c.most_common(1)[0]
            purities.append({"tie_plane": t["id"], "strip": m["strip"], "face": face,
                             "kind": kind.get(face, "none"), "purity": n / len(ids), "points": len(ids)})
            votes.update(ids.tolist())
        face = votes.most_common(1)[0][0]
        strips_of = {m["strip"] for m in t["members"]}
        if len(strips_of) >= 2:
            found[face] |= strips_of
    hit = eligible & set(found)
    impure = [p for p in purities if p["purity"] < 0.9]
    out = {
        "block": a.block,
        "eligible_faces": len(eligible),
        "found": len(hit),
        "yield": len(hit) / max(len(eligible), 1),
        "tie_planes": len(doc["tie_planes"]),
        "tie_planes_on_walls_or_ground": sum(1 for t in doc["tie_planes"] if kind.get(
            collections.Counter(truth[t["members"][0]["strip"]][np.asarray(t["members"][0]["indices"], dtype=np.int64)].tolist()).most_common(1)[0][0], "none") not in FACES),
        "members": len(purities),
        "members_below_90_percent": len(impure),
        "lowest_purity": min((p["purity"] for p in purities), default=None),
        "missed_by_kind": dict(collections.Counter(kind[p] for p in eligible - hit)),
        "eligible_by_kind": dict(collections.Counter(kind[p] for p in eligible)),
    }
    print(json.dumps(out, indent=1))
    if a.json:
        json.dump(out, open(a.json, "w"), indent=1)


if __name__ == "__main__":
    main()
