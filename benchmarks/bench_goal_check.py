"""Re-ranking 400 detector grasps with the goal check of each grasp's own pose, beside the map-only ranking.

    python benchmarks/bench_goal_check.py [--repeat 30] [--seed 0]

The map is bench_rank's synthetic 7560-grasp bin map (the thesis grid, random reachability); the grasps are the
synthetic detector's 4 × 100 for scene ``--seed``; the goal check runs on the default cell (analytic IK, every
branch in the joint limits, exact collision check until a free one). Times: median wall and CPU of
``Ranker(map).rank(grasps)``, map-only vs with the goal check (target ≤ 20 ms for the 400 with it), and the goal
check alone. PASS/MISS on CPU time.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

TARGET_MS = 20.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    from bench_rank import synthetic_map, timeit

    from binpick_core.cell import build_cell
    from binpick_core.detector import detect, make_scene
    from binpick_core.map import ReachabilityMap
    from binpick_core.ranking import GoalCheck, Ranker

    rmap = ReachabilityMap.from_table(synthetic_map(a.seed))
    g = detect(make_scene(a.seed))
    gc = GoalCheck(build_cell())
    map_only = Ranker(rmap)  # (a synthetic map carries no cell: the goal check is off)
    with_goal = Ranker(rmap, goal_checker=gc)
    T = g.poses()
    m_ms, m_cpu = timeit(lambda: map_only.rank(g), a.repeat)
    w_ms, w_cpu = timeit(lambda: with_goal.rank(g), a.repeat)
    c_ms, c_cpu = timeit(lambda: gc(T), a.repeat)
    goal = gc(T)
    print(f"bench_goal_check: {len(g)} grasps vs a {len(rmap)}-grasp map, default cell, pid {os.getpid()}")
    print(f"  rank, map only                    {m_ms:8.2f} ms wall {m_cpu:8.2f} ms CPU")
    print(f"  rank, map + goal check            {w_ms:8.2f} ms wall {w_cpu:8.2f} ms CPU   "
          f"{'PASS' if w_cpu <= TARGET_MS else 'MISS'} (target ≤ {TARGET_MS:g} ms)")
    print(f"    of which the goal check         {c_ms:8.2f} ms wall {c_cpu:8.2f} ms CPU   "
          f"({1e3 * c_cpu / len(g):.1f} µs a grasp)")
    vals, counts = np.unique(goal.astype(str), return_counts=True)
    print("  goal verdicts: " + ", ".join(f"{v} {c}" for v, c in zip(vals, counts)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
