"""How well a map predicts the reachability of held-out grasp poses: map-only vs map + goal check.

    python -m results.validate --map outputs/<id>/map.parquet [--n 1000] [--time-limit 5] [--workers 2]
           [--seed 0] [--out validation.json] [--planner P --objective O --region R]

Held-out poses: positions uniform in the mapped region (the bin's test-grasp grid cells, at the grid's height),
approach directions uniform over the solid angle of the map's tilt cone (``orientations.tilt_deg``), spin uniform.
Ground truth: each pose planned once with the map's planner and objective, the sweep's planning settings and a
generous ``--time-limit`` (reachable = ``success`` with a certified path, whatever the map's sweep used).
Predictions: ``map-only`` (the matched test grasp's reachability, :class:`Ranker` with ``goal_check='off'``)
and ``map + goal check`` (the default Ranker: the pose's own IK branches collision-checked). Printed and written (JSON): accuracy, precision, recall and the confusion
matrix of both, overall and by the distance φ1 to the matched test grasp. Bad input: one line, exit 2.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

from binpick_core import BinpickError
from results.cli import run_checked

PHI1_BINS = ((0.0, 0.01), (0.01, 0.02), (0.02, math.inf))  # m


def held_out_poses(rmap, n: int, seed: int) -> np.ndarray:
    """n TCP poses (base frame) uniform in the map's region and tilt cone (see the module doc)."""
    from results.evaluate import random_bin_poses
    b = rmap.bin_spec()
    if b is None or not rmap.has_region:
        raise BinpickError("--map: validation needs a bin map written by the sweep (a region and its config)")
    reg = (rmap.config.get("regions") or {}).get(rmap.region) or {}
    tilt = float((reg.get("orientations") or {}).get("tilt_deg", 30.0))
    h = float(reg.get("height", 0.035))
    out, k = [], 0
    while sum(len(t) for t in out) < n:  # draw in the inner bin at the grid's height, keep the region's cells
        T = random_bin_poses(b, 4 * n, seed + k, height=(h, h), tilt_deg=tilt)
        out.append(T[rmap.inside(T[:, :3, 3])])
        k += 1
    return np.concatenate(out)[:n]


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m results.validate", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--map", required=True, help="map.parquet (or its sweep folder)")
    p.add_argument("--planner"), p.add_argument("--objective"), p.add_argument("--region")
    p.add_argument("--n", type=int, default=1000, help="held-out poses (default 1000)")
    p.add_argument("--time-limit", type=float, default=5.0, help="s per planning attempt (default 5)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="JSON output (default: <map folder>/validation_<n>.json)")
    return p


def run(args) -> dict:
    from binpick_core import checked_number
    from binpick_core.reachability.map import load_map
    from binpick_core.ranking.ranker import Ranker
    from results.evaluate import PlanPool, binary_metrics, derived_seed

    checked_number(args.n, "--n", integer=True, minimum=1)
    checked_number(args.time_limit, "--time-limit", above=0)
    checked_number(args.workers, "--workers", integer=True, minimum=1)
    rmap = load_map(args.map, args.planner, args.objective, args.region)
    raw = rmap.config
    if not raw:
        raise BinpickError("--map: no config metadata; validation needs a map written by the sweep")
    T = held_out_poses(rmap, args.n, derived_seed(args.seed, "held-out"))
    raw = dict(raw, sweep={**(raw.get("sweep") or {}), "time_limit": args.time_limit},
               planning={**(raw.get("planning") or {}), "certify": True})  # ground truth: certified paths only
    seeds = [derived_seed(args.seed, "held-out", i) for i in range(len(T))]
    chunks = [[(i, T[i], seeds[i]) for i in range(k, min(k + 10, len(T)))] for k in range(0, len(T), 10)]
    t0 = time.time()
    recs = [None] * len(T)
    pool = PlanPool(raw, rmap.planner, rmap.objective, args.workers)
    try:
        for k, batch in enumerate(pool.imap_unordered("plan_batch", chunks)):
            for i, r in batch:
                recs[i] = r
            if (k + 1) % 10 == 0:
                print(f"  {sum(r is not None for r in recs)}/{len(T)} poses planned, {time.time() - t0:.0f} s",
                      file=sys.stderr)
    finally:
        pool.close()
    truth = np.array([r["outcome"] == "success" for r in recs])
    with_goal = Ranker(rmap)
    if with_goal.goal_check is None:
        raise BinpickError("--map: the map's config has no cell; the goal check cannot be built")
    t1 = time.perf_counter()
    s_goal = with_goal.score_poses(T)
    t_goal = time.perf_counter() - t1
    s_map = Ranker(rmap, goal_check="off").score_poses(T)
    res = {"map": os.path.abspath(args.map), "planner": rmap.planner, "objective": rmap.objective,
           "n": len(T), "time_limit": args.time_limit, "seed": args.seed, "plan_wall_s": time.time() - t0,
           "outcomes": {o: int(sum(r["outcome"] == o for r in recs)) for o in sorted({r["outcome"] for r in recs})},
           "goal_check_ms_per_pose": 1e3 * t_goal / len(T)}
    phi1 = s_map.phi1
    for name, s in (("map_only", s_map), ("map_goal", s_goal)):
        pred = s.reachable
        res[name] = {"all": binary_metrics(pred, truth)}
        for lo, hi in PHI1_BINS:
            sel = (phi1 >= lo) & (phi1 < hi)
            res[name][f"phi1 {lo * 100:g}-{hi * 100:g} cm"] = binary_metrics(pred[sel], truth[sel])
    # why the map-only errors happen: the ground-truth outcome of each
    fp = s_map.reachable & ~truth
    res["map_only_false_positive_outcomes"] = {o: int(sum(r["outcome"] == o for r, f in zip(recs, fp) if f))
                                               for o in sorted({r["outcome"] for r in recs})}
    out = args.out or os.path.join(os.path.dirname(os.path.abspath(
        args.map if args.map.endswith(".parquet") else os.path.join(args.map, "map.parquet"))),
        f"validation_{len(T)}.json")
    from binpick_core.files import write_text_atomic
    write_text_atomic(out, json.dumps(res, indent=1, default=float))
    res["out"] = out
    return res


def table(res: dict) -> str:
    lines = [f"validation: {res['n']} held-out poses, {res['planner']}/{res['objective']}, "
             f"{res['time_limit']:g} s per attempt; outcomes {res['outcomes']}",
             f"  {'':<36}{'accuracy':>9}{'precision':>10}{'recall':>8}{'TP':>6}{'FP':>6}{'FN':>6}{'TN':>6}"]
    for name, lab in (("map_only", "map only"), ("map_goal", "map + goal check")):
        for part, m in res[name].items():
            lines.append(f"  {lab + ('' if part == 'all' else ', ' + part):<36}{m['accuracy']:>9.3f}"
                         f"{m['precision']:>10.3f}{m['recall']:>8.3f}{m['tp']:>6}{m['fp']:>6}{m['fn']:>6}{m['tn']:>6}"
                         + (f"   (n={m['n']})" if part != "all" else ""))
    lines.append(f"  map-only false positives by planned outcome: {res['map_only_false_positive_outcomes']}")
    lines.append(f"  goal check: {res['goal_check_ms_per_pose']:.3f} ms a pose (scoring with it, incl. the match)")
    return "\n".join(lines)


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    res, code = run_checked(run, args)
    if code:
        return code
    print(table(res))
    print(f"-> {res['out']}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
