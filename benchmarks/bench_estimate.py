"""Re-ranking 400 detector grasps with the goal check, per cost estimate (RankSettings.estimate), side by side.

    python benchmarks/bench_estimate.py --map outputs/<id>/map.parquet [--repeat 30] [--seed 0]

The map is a real sweep's (its cell, its repetitions' goals: the ``branch`` estimate needs them; ``python -m
sweep`` makes the default one); the grasps are the synthetic detector's 4 × 100 for scene ``--seed``, with the
camera at the map's scan configuration. Steady state: median wall and CPU of ``Ranker(map, estimate=e).rank`` for
the goal check alone with the thesis's estimate (the ranking before issue 26), ``branch`` with the workspace
kernel's verdict on free goals (the default of ``faba716``), then ``nearest`` (the thesis's estimate with the map's
verdict on free goals, in joint space), ``kernel`` and ``branch`` (today's default), all with the same goal check
(the exact filter, the analytic IK pose by pose), interleaved in one loop so every variant sees the same load
(target ≤ 20 ms CPU; PASS/MISS; on a loaded machine CPU times inflate too: the ratio to *before* is the measure).
Building each ranker (its estimator and verdict) is timed once. The estimates must agree on the verdicts (exit
code 1 otherwise).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TARGET_MS = 20.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--map", required=True)
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    from binpick_core.ranking.detector import detect, make_scene
    from binpick_core.ranking.goal_check import GoalCheck
    from binpick_core.ranking.ranker import ESTIMATES, Ranker
    from binpick_core.reachability.map import load_map
    from results.evaluate import camera_position

    rmap = load_map(a.map)
    gc = GoalCheck.for_map(rmap, "filtered")
    g = detect(make_scene(a.seed, bin_spec=rmap.bin_spec()), camera=camera_position(gc.cell))
    build, rankers = {}, {}
    before, old_default = {"estimate": "nearest", "path_threshold": 0.0}, {"estimate": "branch", "verdict": "kernel"}
    variants = {"goal check alone (before)": (before, gc),
                "branch, kernel verdict": (old_default, gc),
                **{e: ({"estimate": e}, gc) for e in ESTIMATES}}
    for e, (kw, checker) in variants.items():
        c0 = time.process_time()
        rankers[e] = Ranker(rmap, goal_checker=checker, **kw)
        build[e] = 1e3 * (time.process_time() - c0)
    runs = {e: rankers[e].rank for e in variants}
    times = {k: ([], []) for k in runs}
    for f in runs.values():
        f(g)  # warm-up (the filter proves its certificate cells on the first states it meets)
    for _ in range(a.repeat):
        for k, f in runs.items():
            w0, c0 = time.perf_counter(), time.process_time()
            f(g)
            times[k][0].append(time.perf_counter() - w0), times[k][1].append(time.process_time() - c0)
    med = {k: (1e3 * float(np.median(w)), 1e3 * float(np.median(c))) for k, (w, c) in times.items()}
    out = {e: rankers[e].rank(g) for e in variants}
    verdicts = {e: out[e].scores.reachable[np.argsort(out[e].order)] for e in variants}
    same = all(np.array_equal(verdicts["nearest"], verdicts[e]) for e in ESTIMATES)
    nocost = {e: int((out[e].scores.reachable & ~np.isfinite(out[e].scores.cost)).sum()) for e in variants}
    base = med["goal check alone (before)"][1]
    print(f"bench_estimate: {len(g)} grasps vs {a.map} ({len(rmap)} test grasps), goal check (filtered) on its "
          f"cell, {a.repeat} interleaved repeats, pid {os.getpid()}, load {os.getloadavg()[0]:.1f}")
    print(f"  {'ranking':<28}{'rank ms wall':>14}{'CPU':>9}{'/ before':>9}   {'build ms CPU':>12}   "
          "reachable without a cost")
    for e in variants:
        w, c = med[e]
        print(f"  {e:<28}{w:14.2f}{c:9.2f}{c / base:9.2f}   {build[e]:12.1f}   {nocost[e]:>4}   "
              f"{'PASS' if c <= TARGET_MS else 'MISS'} (target ≤ {TARGET_MS:g} ms CPU)")
    print(f"  verdicts {'identical' if same else 'DIFFER'} across the estimates; "
          f"{int(verdicts['nearest'].sum())} of {len(g)} reachable ({int(verdicts['branch, kernel verdict'].sum())} "
          f"with the kernel verdict, {int(verdicts['goal check alone (before)'].sum())} by the goal check alone); "
          f"{1e3 * med['branch'][1] / len(g):.1f} µs a grasp (CPU, branch)")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
