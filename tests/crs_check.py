#!/usr/bin/env python3
"""Check rigor's output in a CRS against pyproj applied to rigor's ECEF output of the same strip.

Usage: crs_check.py ECEF_FILE CRS_FILE CRS EXPECTED_EPSG TOLERANCE_M

Reads both LAS/LAZ files with laspy; the CRS file's WKT must parse (pyproj) to EXPECTED_EPSG
(0: a CRS without a code, a compound one: to the name pyproj gives CRS);
the points must come in the same order (same GPS times). The ECEF points go through pyproj
(EPSG:4978 -> EPSG:4979, then the best-ranked operation of TransformerGroup(EPSG:4979 -> CRS,
always_xy)), and the largest deviation from the CRS file's points, in metres (degrees turned
into metres on the sphere of 6371 km; feet by the CRS's unit), must stay within TOLERANCE_M.
Prints the deviations; exits 0 when all hold, 1 with one line per failure, 2 on a missing package.
"""

import math
import sys


def main() -> int:
    if len(sys.argv) != 6:
        print(__doc__, file=sys.stderr)
        return 2
    ecef_file, crs_file, crs, epsg, tol = sys.argv[1:6]
    try:
        import numpy as np
        import laspy
        import pyproj
        from pyproj.transformer import TransformerGroup
    except ImportError as e:
        print(f"crs_check: missing Python package: {e}", file=sys.stderr)
        return 2
    pyproj.datadir.append_data_dir("/usr/share/proj")
    a, b = laspy.read(ecef_file), laspy.read(crs_file)
    failures = []
    got = b.header.parse_crs()
    target = pyproj.CRS(crs)
    if int(epsg) == 0:
        if got is None or got.name != target.name:
            failures.append(f"WKT reads as {got and got.name}, expected {target.name}")
    elif got is None or got.to_epsg() != int(epsg):
        failures.append(f"WKT reads as {got and got.to_epsg()} ({got and got.name}), "
                        f"expected EPSG:{epsg}")
    if len(a.points) != len(b.points) or not np.array_equal(a.gps_time, b.gps_time):
        failures.append("the two files hold different points")
        print("\n".join(failures))
        return 1
    to_geod = pyproj.Transformer.from_crs("EPSG:4978", "EPSG:4979", always_xy=True)
    tr = TransformerGroup("EPSG:4979", target, always_xy=True).transformers[0]
    lon, lat, h = to_geod.transform(np.asarray(a.x), np.asarray(a.y), np.asarray(a.z))
    x, y, z = tr.transform(lon, lat, h)
    dx, dy, dz = np.asarray(b.x) - x, np.asarray(b.y) - y, np.asarray(b.z) - z
    if target.is_geographic:
        r = 6371000.0
        dx = np.radians(dx) * r * np.cos(np.radians(lat))
        dy = np.radians(dy) * r
    else:
        unit = target.axis_info[0].unit_conversion_factor
        dx, dy = dx * unit, dy * unit
        if len(target.axis_info) > 2:
            dz = dz * target.axis_info[2].unit_conversion_factor
    worst = [float(np.max(np.abs(d))) for d in (dx, dy, dz)]
    print(f"{crs} ({tr.description}): {len(x)} points, max |dx| {worst[0]*1e3:.4f} mm, "
          f"|dy| {worst[1]*1e3:.4f} mm, |dz| {worst[2]*1e3:.4f} mm")
    tol = float(tol)
    for name, w in zip("xyz", worst):
        if not (w <= tol and math.isfinite(w)):
            failures.append(f"{name}: max deviation {w} m > {tol} m")
    if failures:
        print("\n".join(failures))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
