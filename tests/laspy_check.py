#!/usr/bin/env python3
"""Check a LAS/LAZ file written by rigor with an independent reader (laspy, lazrs for LAZ).

Usage: laspy_check.py FILE EXPECTED_COUNT EXPECTED_EPSG [DIM ...] [--scale S]

Checks the point count, the x/y/z scales (0.001 unless --scale is given), that the WKT CRS
parses to EXPECTED_EPSG, and that each named extra dimension exists as float32 (or as the type
after a colon: DIM:int32) and is readable (finite values). Exits 0 when all hold, 1 with one line per failure otherwise, 2 on bad usage
or a missing Python package.
"""

import argparse
import sys


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file")
    parser.add_argument("expected_count", type=int)
    parser.add_argument("expected_epsg", type=int)
    parser.add_argument("dims", nargs="*")
    parser.add_argument("--scale", type=float, default=0.001)
    args = parser.parse_args()

    try:
        import numpy as np
        import laspy
        import pyproj  # noqa: F401  (laspy needs it for parse_crs)
    except ImportError as e:
        print(f"laspy_check: missing Python package: {e}; "
              "pip install numpy laspy lazrs pyproj", file=sys.stderr)
        return 2

    failures = []
    try:
        las = laspy.read(args.file)  # picks the lazrs backend for LAZ when installed
    except Exception as e:  # noqa: BLE001  (any reader failure is the finding)
        print(f"laspy_check: {args.file}: laspy cannot read it: {e}", file=sys.stderr)
        return 1
    header = las.header

    if header.point_count != args.expected_count or len(las.points) != args.expected_count:
        failures.append(f"point count: header {header.point_count}, read {len(las.points)}, "
                        f"expected {args.expected_count}")

    scales = [float(s) for s in header.scales]
    if any(abs(s - args.scale) > 1e-12 for s in scales):
        failures.append(f"scales {scales}, expected {args.scale}")

    try:
        crs = header.parse_crs()
    except Exception as e:  # noqa: BLE001
        crs = None
        failures.append(f"CRS does not parse: {e}")
    else:
        if crs is None:
            failures.append("no CRS in the file (no WKT or GeoTIFF VLR)")
        elif crs.to_epsg() != args.expected_epsg:
            failures.append(f"CRS is EPSG:{crs.to_epsg()} ({crs.name}), "
                            f"expected EPSG:{args.expected_epsg}")
    if not header.global_encoding.wkt:
        failures.append("global encoding WKT bit is not set")

    extra = {d.name: d for d in header.point_format.extra_dimensions}
    for spec in args.dims:
        name, _, want = spec.partition(":")
        want = np.dtype(want or "float32")
        if name not in extra:
            failures.append(f"extra dimension '{name}' missing (have: {sorted(extra)})")
            continue
        dtype = np.dtype(extra[name].dtype)
        if dtype != want:
            failures.append(f"extra dimension '{name}' is {dtype}, expected {want}")
            continue
        values = np.asarray(las[name])
        if values.dtype != want or len(values) != len(las.points):
            failures.append(f"extra dimension '{name}' reads as {values.dtype} x {len(values)}")
        elif want.kind == "f" and len(values) and not np.all(np.isfinite(values)):
            failures.append(f"extra dimension '{name}' holds non-finite values")

    for f in failures:
        print(f"laspy_check: {args.file}: {f}", file=sys.stderr)
    if not failures:
        print(f"laspy_check: {args.file}: OK ({header.point_count} points, "
              f"EPSG:{args.expected_epsg}, dims {', '.join(args.dims) or 'none'})")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
