"""The repair's discrete pre-check, and where an attempt's CPU time goes, on the attempts of the reduced thesis_bin.

    python benchmarks/bench_repair.py [--grasps N] [--reps R]

The attempts are the sweep's own (``python -m sweep sweep=thesis_bin '++sweep.region_overrides.bin.counts=[5,7]'``:
grasp ids, seeds from ``tasks.provenance.attempt_seed``, the default settings, full certificate tables): a fixed
random sample of ``--grasps`` of its 945 grasps × the 12 planner × objective pairs × ``--reps`` repetitions. Two
planners run them interleaved, attempt by attempt, in one process (CPU time): the default one, and one with
``refute_motions`` off (the repair certifies every motion it tries, as before). Identical = same outcome, waypoints,
``n_checks``, ``repaired`` and ``min_clearance``.

Then, for the default planner, the CPU of the phases measured by wrapping their functions: the path certificate, the
repair's motion certificates, the clearance objective's motion costs; the rest is OMPL (planning, simplification)
with the collision checks it calls.
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_filter import PAIRS  # noqa: E402
from bench_thesis_bin import BIN  # noqa: E402
from binpick_core.collision import path_certificate as certify  # noqa: E402
from binpick_core.cell.build import build_cell  # noqa: E402
from binpick_core.collision.exact_filter import FilteredChecker, prepare  # noqa: E402
from binpick_core.reachability.grasps import make_grasp_set  # noqa: E402
from binpick_core.planning.planner import PathPlanner, PlanSettings  # noqa: E402
from tasks.provenance import attempt_seed  # noqa: E402


def same(a, b) -> bool:
    return (a.outcome == b.outcome and a.n_checks == b.n_checks and a.repaired == b.repaired
            and (a.path is None) == (b.path is None) and (a.path is None or np.array_equal(a.path, b.path))
            and (a.min_clearance == b.min_clearance or (np.isnan(a.min_clearance) and np.isnan(b.min_clearance))))


class Phases:
    """CPU per phase of the default planner's attempts (only while ``on``)."""

    def __init__(self):
        self.t, self.on = collections.Counter(), False
        cert, along = certify.PathCertifier.certify, FilteredChecker.clearance_along

        def timed_certify(c, Q, clearance=True):
            t = time.process_time()
            try:
                return cert(c, Q, clearance)
            finally:
                if self.on:
                    self.t["repair: motion certificates" if len(Q) == 2 else "path certificate"] += \
                        time.process_time() - t

        def timed_along(ck, Q, exact=False):
            t = time.process_time()
            try:
                return along(ck, Q, exact)
            finally:
                if self.on and not exact:
                    self.t["clearance objective (motion costs)"] += time.process_time() - t
        certify.PathCertifier.certify = timed_certify
        FilteredChecker.clearance_along = timed_along


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grasps", type=int, default=60)
    ap.add_argument("--reps", type=int, default=1)
    args = ap.parse_args()
    cell = build_cell()
    gs = make_grasp_set(dict(BIN, counts=[5, 7]), cell.spec)
    prepare(cell, 10 ** 9)
    phases = Phases()
    new = PathPlanner(cell, PlanSettings(keep_path=True))
    old = PathPlanner(cell, PlanSettings(keep_path=True))
    old.refute_motions = False
    ids = np.random.default_rng(1).choice(len(gs), args.grasps, replace=False)
    T = collections.Counter()
    n = identical = repaired = 0
    print(f"# {args.grasps} of the {len(gs)} grasps x 12 pairs x {args.reps} reps, seeds as the sweep's (seed 0); "
          f"CPU ms per attempt, interleaved")
    for pair in PAIRS.split(","):
        planner, objective = pair.split(":")
        t = collections.Counter()
        for rep in range(args.reps):
            for g in ids:
                seed = attempt_seed(0, planner, objective, "bin", rep, int(g))
                res, dt = {}, {}
                for name, pp in (("old", old), ("new", new)):
                    phases.on = name == "new"
                    t0 = time.process_time()
                    res[name] = pp.plan(gs.pose(int(g)), planner, objective, seed=seed)
                    dt[name] = time.process_time() - t0
                    phases.on = False
                    t[name] += dt[name]
                n += 1
                identical += same(res["old"], res["new"])
                if res["old"].repaired:
                    repaired += 1
                    for name in dt:
                        T["repaired " + name] += dt[name]
        m = len(ids) * args.reps
        print(f"{pair:22s} before {t['old'] / m * 1000:7.1f}  now {t['new'] / m * 1000:7.1f}  "
              f"({t['old'] / t['new']:.2f}x)", flush=True)
        T.update(t)
    print(f"\nall {n} attempts: before {T['old'] / n * 1000:.1f} ms, now {T['new'] / n * 1000:.1f} ms per attempt "
          f"({T['old'] / T['new']:.2f}x); identical {identical}/{n}")
    if repaired:
        print(f"the {repaired} repaired attempts: before {T['repaired old'] / repaired * 1000:.1f} ms, now "
              f"{T['repaired new'] / repaired * 1000:.1f} ms ({T['repaired old'] / T['repaired new']:.2f}x); their share "
              f"of the CPU before: {T['repaired old'] / T['old']:.1%}")
    print(f"\n# where the default planner's CPU goes ({T['new']:.1f} s over the {n} attempts)")
    rest = T["new"] - sum(phases.t.values())
    for k, v in list(phases.t.most_common()) + [("OMPL planning + simplification, with their checks", rest)]:
        print(f"  {k:52s} {v:7.2f} s  {v / T['new']:6.1%}")


if __name__ == "__main__":
    main()
