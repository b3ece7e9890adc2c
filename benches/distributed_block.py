#!/usr/bin/env python3
"""rigor.distributed's overhead: a block processed by the CLI verbs one after the other
(`rigor planes` georeferences the strips, then adjust, verify, report) beside
rigor.distributed.process_block on a LocalCluster with 1, 2 and 4 workers, wall clock; and
the adjustment alone (`rigor adjust` against the adjust unit, whose iterations run on the
workers' partitions).

    target/python-venv/bin/python benches/distributed_block.py [--preset demo | --config sim.toml]
        [--partition-points N]

Needs the package installed (`pip install "./python[distributed]"`) and the CLI built.
"""

import argparse
import json
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

from dask.distributed import Client, LocalCluster

import rigor.distributed

REPO = Path(__file__).resolve().parents[1]
RIGOR = os.environ.get("RIGOR_BIN", str(REPO / "target" / "release" / "rigor"))


def per_iteration(block):
    doc = json.loads((block / "out" / "adjustment.json").read_text())
    seconds = next(v for k, v in _walk(doc) if k == "seconds_per_iteration")
    return f"{1000 * seconds:.0f} ms per iteration"


def _walk(doc):
    for k, v in doc.items():
        yield k, v
        if isinstance(v, dict):
            yield from _walk(v)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="demo")
    ap.add_argument("--config")
    ap.add_argument("--workers", default="1,2,4")
    ap.add_argument("--partition-points", type=int,
                    help="[adjust] partition_points for the CLI and the workers alike")
    a = ap.parse_args()
    root = Path(tempfile.mkdtemp(prefix="rigor-dist-"))
    try:
        src = root / "sim"
        how = ["--config", a.config] if a.config else ["--preset", a.preset]
        subprocess.run([RIGOR, "simulate", *how, "-o", str(src)], check=True, capture_output=True)
        if a.partition_points:
            project = src / "project.toml"
            text = project.read_text()
            key = f"partition_points = {a.partition_points}"
            text = (text.replace("[adjust]", f"[adjust]\n{key}", 1) if "[adjust]" in text
                    else text + f"\n[adjust]\n{key}\n")
            project.write_text(text)
        ref = root / "cli"
        shutil.copytree(src, ref)
        t = time.perf_counter()
        verbs = {}
        for verb in ["planes", "adjust", "verify", "report"]:
            tv = time.perf_counter()
            p = subprocess.run([RIGOR, verb, "--project", str(ref / "project.toml")], check=True,
                               capture_output=True, text=True)
            verbs[verb] = time.perf_counter() - tv
            if verb == "adjust":
                print("  " + "\n  ".join(l for l in p.stderr.splitlines()
                                          if "partitions" in l or "adjusting" in l))
        cli = time.perf_counter() - t
        print(f"CLI verbs one after the other: {cli:.1f} s (adjust {verbs['adjust']:.2f} s, "
              f"{per_iteration(ref)})")
        for n in map(int, a.workers.split(",")):
            d = root / f"w{n}"
            shutil.copytree(src, d)
            t0 = time.perf_counter()
            with LocalCluster(n_workers=n, threads_per_worker=1, host="127.0.0.1",
                              dashboard_address=None) as c, Client(c) as client:
                t1 = time.perf_counter()
                done = rigor.distributed.process_block(d / "project.toml", client)
                t2 = time.perf_counter()
            work = sum(u["seconds"] for u in done.values())
            print(f"{n} worker(s): process_block {t2 - t1:.1f} s (units' own time {work:.1f} s), "
                  f"cluster start {t1 - t0:.1f} s; adjust unit {done['adjust']['seconds']:.2f} s, "
                  f"{done['adjust']['iterations']} iterations, {per_iteration(d)}")
            print("  " + "; ".join(m for m in done["adjust"]["messages"] if "partitions" in m))
            same = (d / "out" / "planes.json").read_bytes() == (ref / "out" / "planes.json").read_bytes()
            print(f"  planes.json identical to the CLI's: {same}")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
