"""What the clearance objective does to the path clearance on the bin, now that clearance measures something.

    python benchmarks/bench_clearance_objective.py [--grasps 80] [--seed 0] [--planner RRTConnect]

A random sample of the default grid's grasps (7 × 10 points × 27 orientations) is planned with the ``length``
and with the ``clearance`` objective (same seeds, 2 s, the sweep's settings: certified paths). Reported: the
paths' continuous minimum clearance (robot to environment, constant-distance pairs left out) — median and
quartiles over the grasps both objectives reach — path length and attempt CPU time.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grasps", type=int, default=80)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--planner", default="RRTConnect")
    a = ap.parse_args(argv)
    from binpick_core.cell.build import build_cell
    from binpick_core.reachability.grasps import make_grasp_set
    from binpick_core.planning.planner import PathPlanner, PlanSettings
    cell = build_cell()
    pp = PathPlanner(cell, PlanSettings(time_limit=2.0))
    gs = make_grasp_set({"type": "bin", "counts": [7, 10], "height": 0.035}, cell.spec)
    rng = np.random.default_rng(a.seed)
    res = {"length": [], "clearance": []}
    for g in rng.choice(len(gs), a.grasps, replace=False):
        row = {}
        for obj in res:
            t = time.process_time()
            at = pp.plan(gs.pose(int(g)), a.planner, obj, seed=int(g))
            row[obj] = (at.outcome == "success", at.min_clearance, at.path_length, time.process_time() - t)
        if row["length"][0] and row["clearance"][0]:
            for obj in res:
                res[obj].append(row[obj][1:])
    n = len(res["length"])
    print(f"bench_clearance_objective: {a.planner}, {n} grasps reached by both objectives of {a.grasps} sampled "
          f"(default grid), pid {os.getpid()}")
    print(f"  {'objective':<12}{'min clearance [mm]: p25':>26}{'median':>9}{'p75':>8}{'length [rad]':>14}"
          f"{'CPU/attempt':>13}")
    for obj, rows in res.items():
        R = np.array(rows)
        c = 1e3 * np.percentile(R[:, 0], [25, 50, 75])
        print(f"  {obj:<12}{c[0]:>26.1f}{c[1]:>9.1f}{c[2]:>8.1f}{np.median(R[:, 1]):>14.2f}"
              f"{1e3 * np.mean(R[:, 2]):>10.0f} ms")
    L, C = np.array(res["length"]), np.array(res["clearance"])
    print(f"  clearance objective's path clearance above length's on {int((C[:, 0] > L[:, 0] + 1e-4).sum())} of {n}, "
          f"below on {int((C[:, 0] < L[:, 0] - 1e-4).sum())}; median paired gain "
          f"{1e3 * np.median(C[:, 0] - L[:, 0]):+.1f} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
