#!/usr/bin/env python3
"""rigor's default georef path beside its peers, on one strip, in one run (issue 18).

    python3 benches/peers.py [--rigor target/release/rigor] [--strip DIR] [--repeat 3]

DIR holds a strip from `rigor simulate --preset strip` (made in a temporary folder when not
given). Timed, wall clock, in `--repeat` rounds that run each case once in turn (so that a
slow minute of a shared VM slows every case alike); the best and the median of the rounds are
reported, and the ratios of both:

- rigor georef, binary observations -> UTM with sigma -> LAS, and -> LAZ (the whole process:
  start, trajectory load, reading, computing, writing);
- laspy + lazrs (parallel backend) writing the same points (rigor's LAS, read beforehand) as LAZ;
- PROJ through pyproj projecting the same points from ECEF (EPSG:4978) to the strip's UTM zone,
  one thread, coordinates only.

pyproj and laspy are oracles and yardsticks here, never dependencies of rigor. Prints one table
and writes it as JSON beside the strip (peers.json).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def timed(f):
    t = time.perf_counter()
    f()
    return time.perf_counter() - t


def rounds(repeat, cases):
    """Each case once per round, `repeat` rounds; {name: (best, median)}."""
    times = {name: [] for name in cases}
    for _ in range(repeat):
        for name, f in cases.items():
            times[name].append(timed(f))
    return {name: (min(t), sorted(t)[len(t) // 2]) for name, t in times.items()}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rigor", default="target/release/rigor")
    ap.add_argument("--strip")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--cores", help="pin every run to these CPUs (taskset -c)")
    args = ap.parse_args()

    import laspy
    import numpy as np
    from pyproj import Transformer

    rigor = str(Path(args.rigor).resolve())
    pin = ["taskset", "-c", args.cores] if args.cores else []
    work = Path(tempfile.mkdtemp(prefix="rigor-peers-"))
    strip = Path(args.strip) if args.strip else work / "strip"
    if not (strip / "L01.obs").exists():
        subprocess.run([rigor, "simulate", "--preset", "strip", "-o", str(strip)], check=True,
                       stdout=subprocess.DEVNULL)

    def georef(out, crs="utm:32N", extra=()):
        cmd = pin + [rigor, "georef", "--trajectory", str(strip / "L01.out"), "--accuracy",
                     str(strip / "L01.smrmsg"), "--observations", str(strip / "L01.obs"),
                     "--sensor", str(strip / "sensor.toml"), "--crs", crs, "-o", str(out),
                     *extra]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    las_out, laz_out, ecef_out = work / "u.las", work / "u.laz", work / "e.las"
    georef(las_out)
    georef(ecef_out, crs="ecef", extra=["--no-uncertainty"])

    las = laspy.read(str(las_out))
    n = len(las.points)
    peer_laz = work / "peer.laz"
    e = laspy.read(str(ecef_out))
    x, y, z = (np.asarray(e.x), np.asarray(e.y), np.asarray(e.z))
    to_utm = Transformer.from_crs("EPSG:4978", "EPSG:32632")

    t = rounds(args.repeat, {
        "las": lambda: georef(las_out),
        "laz": lambda: georef(laz_out),
        "laspy": lambda: las.write(str(peer_laz), laz_backend=laspy.LazBackend.LazrsParallel),
        "proj": lambda: to_utm.transform(x, y, z),
    })
    rows = {
        "points": n,
        "rounds": args.repeat,
        "rigor_utm_sigma_las_s": t["las"],
        "rigor_utm_sigma_laz_s": t["laz"],
        "laspy_lazrs_parallel_write_laz_s": t["laspy"],
        "pyproj_ecef_to_utm_s": t["proj"],
        "ratio_laz_to_laspy": [t["laz"][i] / t["laspy"][i] for i in (0, 1)],
        "ratio_las_to_proj": [t["las"][i] / t["proj"][i] for i in (0, 1)],
        "cores": args.cores or str(os.cpu_count()),
        "load": os.getloadavg()[0],
    }
    print(f"{n} points (cores {rows['cores']}, load {rows['load']:.1f}), {args.repeat} rounds,"
          " best / median:")
    for key, label in [("las", "rigor georef -> UTM + sigma -> LAS"),
                       ("laz", "rigor georef -> UTM + sigma -> LAZ"),
                       ("laspy", "laspy + lazrs (parallel) write LAZ"),
                       ("proj", "pyproj ECEF -> UTM, one thread")]:
        b, m = t[key]
        print(f"  {label:36s} {b:.3f} / {m:.3f} s  ({n / b / 1e6:.2f} M/s best)")
    rl, rp = rows["ratio_laz_to_laspy"], rows["ratio_las_to_proj"]
    print(f"  LAZ: {rl[0]:.2f} / {rl[1]:.2f}x laspy (target <= 1.3);"
          f" LAS: {rp[0]:.2f} / {rp[1]:.2f}x PROJ (target <= 1.0)")
    (work / "peers.json").write_text(json.dumps(rows, indent=2))
    print(f"  ({work / 'peers.json'})")


if __name__ == "__main__":
    sys.exit(main())
