"""Re-ranking 400 detector grasps with the goal check of each grasp's own pose: the goal check before and after
issue 14's speed-up, side by side on the same grasps, beside the map-only ranking.

    python benchmarks/bench_goal_check.py [--repeat 30] [--seed 0] [--old f68b2c4]

The map is bench_rank's synthetic 7560-grasp bin map (the thesis grid, random reachability); the grasps are the
synthetic detector's 4 × 100 for scene ``--seed``; the goal check runs on the default cell. *old*: ``GoalCheck``
as of commit ``--old`` (read from git: the exact checker per branch, ``colliding_pairs`` to spot a tool–scene
hit); *exact* / *filtered*: ``binpick_core.ranking.goal_check.GoalCheck(cell, checker)`` (the tool–environment pairs
alone when the first branch collides; the exact checker or the exact filter). Steady state: median wall and CPU
of ``Ranker(map).rank(grasps)`` and of the goal check alone, all variants interleaved in one loop (target ≤ 20 ms
CPU for the rank with it; PASS/MISS). First call: building the goal check on a built cell, then its first call,
in fresh processes (CPU). The verdicts of all variants must be equal (exit code 1 otherwise).
"""

from __future__ import annotations

import argparse
import functools
import os
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

TARGET_MS = 20.0

FIRST_CALL = """
import sys, time
sys.path.insert(0, {root!r}); sys.path.insert(0, {bench!r})
from bench_goal_check import goal_check_class
from binpick_core.cell.build import build_cell
from binpick_core.ranking.detector import detect, make_scene
cell = build_cell()
T = detect(make_scene({seed})).poses()
cls = goal_check_class({which!r}, {old!r})
t0 = time.process_time(); gc = cls(cell); t1 = time.process_time(); gc(T); t2 = time.process_time()
print(t1 - t0, t2 - t1)
"""


VARIANTS = ("old", "exact", "filtered")


def goal_check_class(which: str, old: str):
    """``GoalCheck`` as of commit ``old`` (``which="old"``: its ranking.py from git, as a binpick_core module) or
    today's with checker ``which``."""
    if which != "old":
        from binpick_core.ranking.goal_check import GoalCheck
        return functools.partial(GoalCheck, checker=which)
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{old}:binpick_core/ranking/ranker.py"], capture_output=True,
                         text=True, check=True).stdout
    mod = types.ModuleType(f"binpick_core._ranking_{old}")
    mod.__package__ = "binpick_core"
    sys.modules[mod.__name__] = mod  # (its dataclasses look their module up)
    exec(compile(src, f"{old}:binpick_core/ranking/ranker.py", "exec"), mod.__dict__)
    return mod.GoalCheck


def first_call(which, old, seed):
    code = FIRST_CALL.format(root=str(ROOT), bench=str(Path(__file__).resolve().parent), seed=seed, which=which,
                             old=old)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    return float(out[-2]), float(out[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--old", default="f68b2c4", help="commit of the old goal check")
    a = ap.parse_args(argv)
    from bench_rank import synthetic_map

    from binpick_core.cell.build import build_cell
    from binpick_core.ranking.detector import detect, make_scene
    from binpick_core.reachability.map import ReachabilityMap
    from binpick_core.ranking.ranker import Ranker

    rmap = ReachabilityMap.from_table(synthetic_map(a.seed))
    g = detect(make_scene(a.seed))
    T = g.poses()
    cell = build_cell()
    gc = {w: goal_check_class(w, a.old)(cell) for w in VARIANTS}
    runs = {"map only": Ranker(rmap).rank}  # (a synthetic map carries no cell: the goal check is off)
    for w in VARIANTS:
        runs[f"rank, {w}"] = Ranker(rmap, goal_checker=gc[w]).rank
        runs[f"goal check, {w}"] = lambda _g, w=w: gc[w](T)
    times = {k: ([], []) for k in runs}
    for f in runs.values():
        f(g)  # warm-up (the filter proves its certificate cells on the first states it meets)
    for _ in range(a.repeat):  # interleaved: every variant sees the same machine load
        for k, f in runs.items():
            w0, c0 = time.perf_counter(), time.process_time()
            f(g)
            times[k][0].append(time.perf_counter() - w0), times[k][1].append(time.process_time() - c0)
    med = {k: (1e3 * float(np.median(w)), 1e3 * float(np.median(c))) for k, (w, c) in times.items()}
    verdict = {w: gc[w](T) for w in VARIANTS}
    same = all(np.array_equal(verdict["old"], verdict[w]) for w in VARIANTS)
    fc = {w: first_call(w, a.old, a.seed) for w in VARIANTS}
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True).stdout.strip()
    print(f"bench_goal_check: {len(g)} grasps vs a {len(rmap)}-grasp map, default cell, {a.repeat} interleaved "
          f"repeats, old = GoalCheck at {a.old}, exact / filtered = at {head}, pid {os.getpid()}")
    print(f"  {'ms (median; wall | CPU)':30s}" + "".join(f"{w:>22s}" for w in VARIANTS))
    w, c = med["map only"]
    print(f"  {'rank, map only':30s}{w:12.2f} |{c:7.2f}")

    def cells(key):
        return "".join(f"{med[f'{key}, {v}'][0]:12.2f} |{med[f'{key}, {v}'][1]:7.2f}" for v in VARIANTS)
    print(f"  {'rank, map + goal check':30s}{cells('rank')}   "
          + ", ".join(f"{v} {'PASS' if med[f'rank, {v}'][1] <= TARGET_MS else 'MISS'}" for v in VARIANTS)
          + f" (target ≤ {TARGET_MS:g} ms CPU)")
    print(f"  {'  of which the goal check':30s}{cells('goal check')}   µs a grasp (CPU): "
          + " / ".join(f"{1e3 * med[f'goal check, {v}'][1] / len(g):.1f}" for v in VARIANTS))
    print(f"  {'first call (fresh process)':30s}" + "".join(f"{'CPU':>22s}" for _ in VARIANTS))
    print(f"  {'  build it (on a built cell)':30s}" + "".join(f"{1e3 * fc[v][0]:22.1f}" for v in VARIANTS))
    print(f"  {'  its first call, 400 grasps':30s}" + "".join(f"{1e3 * fc[v][1]:22.1f}" for v in VARIANTS))
    vals, counts = np.unique(verdict["old"].astype(str), return_counts=True)
    print("  goal verdicts: " + ", ".join(f"{v} {c}" for v, c in zip(vals, counts))
          + f"; {'identical in every variant' if same else 'the variants DIFFER'}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
