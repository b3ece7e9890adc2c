#!/usr/bin/env python3
"""rigor's default georef path beside its peers, on one strip, in one run (issue 18).

    python3 benches/peers.py [--rigor target/release/rigor] [--strip DIR] [--repeat 3]

DIR holds a strip from `rigor simulate --preset strip` (made in a temporary folder when not
given). Timed, best of `--repeat`, wall clock:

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


def best(repeat, f):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return min(times)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rigor", default="target/release/rigor")
    ap.add_argument("--strip")
    ap.add_argument("--repeat", type=int, default=3)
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
    t_las = best(args.repeat, lambda: georef(las_out))
    t_laz = best(args.repeat, lambda: georef(laz_out))
    georef(ecef_out, crs="ecef", extra=["--no-uncertainty"])

    las = laspy.read(str(las_out))
    n = len(las.points)
    peer_laz = work / "peer.laz"

    def laspy_write():
        las.write(str(peer_laz), laz_backend=laspy.LazBackend.LazrsParallel)

    t_laspy = best(args.repeat, laspy_write)

    e = laspy.read(str(ecef_out))
    x, y, z = (np.asarray(e.x), np.asarray(e.y), np.asarray(e.z))
    to_utm = Transformer.from_crs("EPSG:4978", "EPSG:32632")
    t_proj = best(args.repeat, lambda: to_utm.transform(x, y, z))

    rows = {
        "points": n,
        "rigor_utm_sigma_las_s": t_las,
        "rigor_utm_sigma_laz_s": t_laz,
        "laspy_lazrs_parallel_write_laz_s": t_laspy,
        "pyproj_ecef_to_utm_s": t_proj,
        "ratio_laz_to_laspy": t_laz / t_laspy,
        "ratio_las_to_proj": t_las / t_proj,
        "cores": args.cores or str(os.cpu_count()),
        "load": os.getloadavg()[0],
    }
    print(f"{n} points (cores {rows['cores']}, load {rows['load']:.1f}), best of {args.repeat}:")
    print(f"  rigor georef -> UTM + sigma -> LAS   {t_las:.3f} s  ({n / t_las / 1e6:.2f} M/s)")
    print(f"  rigor georef -> UTM + sigma -> LAZ   {t_laz:.3f} s  ({n / t_laz / 1e6:.2f} M/s)")
    print(f"  laspy + lazrs (parallel) write LAZ   {t_laspy:.3f} s")
    print(f"  pyproj ECEF -> UTM, one thread       {t_proj:.3f} s")
    print(f"  LAZ: {rows['ratio_laz_to_laspy']:.2f}x laspy (target <= 1.3);"
          f" LAS: {rows['ratio_las_to_proj']:.2f}x PROJ (target <= 1.0)")
    (work / "peers.json").write_text(json.dumps(rows, indent=2))
    print(f"  ({work / 'peers.json'})")


if __name__ == "__main__":
    sys.exit(main())
