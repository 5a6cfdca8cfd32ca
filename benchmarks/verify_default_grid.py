"""Independent continuous check of every success path of the default grid (1 repetition, certified paths).

    python benchmarks/verify_default_grid.py [--repetitions 1]

Runs the default sweep with ``store_waypoints=true`` (2 Ray workers), then checks every success path with
tests/test_certify.py's FclContinuousCheck (python-fcl mesh distances, its own motion bounds and bisection to
the certificate's 0.01 mm tolerance; not the checker under test) and prints how many collide.
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repetitions", type=int, default=1)
    a = ap.parse_args(argv)
    import pyarrow as pa
    import ray
    from test_certify import FclContinuousCheck

    from binpick_core.cell.build import build_cell
    from tasks.config import load_spec
    from sweep.run import run_sweep
    spec = load_spec([f"output_root={tempfile.mkdtemp(prefix='verify_default_')}", "report=false",
                      "store_waypoints=true", f"sweep.repetitions={a.repetitions}"])
    t = time.perf_counter()
    run_sweep(spec, progress=False)
    t_sweep = time.perf_counter() - t
    ray.shutdown()
    paths, repaired = [], []
    for f in glob.glob(os.path.join(spec.root, "shards", "**", "*.arrow"), recursive=True):
        with pa.memory_map(f) as src:
            tab = pa.ipc.open_file(src).read_all().to_pydict()
        for o, p, r, g in zip(tab["outcome"], tab["path"], tab["repaired"], tab["grasp_id"]):
            if o == "success":
                paths.append((g, np.asarray(p, float)))
                repaired.append(r)
    ref = FclContinuousCheck(build_cell(spec.cell_spec()))
    t = time.perf_counter()
    bad = [g for g, P in paths if ref.check(P) != "free"]
    t_check = time.perf_counter() - t
    print(f"verify_default_grid: default grid, {a.repetitions} repetition(s), sweep {t_sweep:.0f} s; "
          f"{len(paths)} success paths ({sum(repaired)} repaired)")
    print(f"  python-fcl continuous check (tolerance 0.01 mm): {len(bad)} colliding of {len(paths)} "
          f"(grasps {bad[:10]}); {t_check:.0f} s, {ref.queries} fcl distance queries")
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main())
