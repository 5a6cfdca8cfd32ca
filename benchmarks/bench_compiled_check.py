"""The compiled state check (binpick_core/collision/compiled_check.py) vs today's default, the Python checker.

    python benchmarks/bench_compiled_check.py [--grasps N] [--seed K] [--pairs P:O,...] [--profile N]

One process, CPU time (time.process_time: the other load on the shared machine does not count). Both planners
use the default settings (planning.checker=filtered with the cell's certificate tables, filled by prepare where
this machine's cache lacks them); "python" is today's default (the Python checker: per-motion validator, OMPL's
for the KPIECE family), "compiled" the new default (OMPL's DiscreteMotionValidator over the compiled check for
every planner). Interleaved attempt by attempt on the same grasps and seeds (seed = grasp id) over every pair of
``--pairs`` (default: thesis_bin's 12), the order of the two alternating; identical = same outcome, waypoints,
n_checks, repaired, min_clearance and path. Then ``--profile`` attempts per pair with the compiled check, with
the CPU of the Python-side phases measured by wrapping them (where the time goes now).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import binpick_core.planning.planner as planning  # noqa: E402
from binpick_core.collision.exact_filter import prepare  # noqa: E402
from binpick_core.planning.planner import PathPlanner, PlanSettings  # noqa: E402
from bench_filter import PAIRS  # noqa: E402
from bench_thesis_bin import sample_grasps  # noqa: E402


def record(a):
    return (a.outcome, a.waypoints, a.n_checks, a.repaired, np.nan_to_num(a.min_clearance, nan=-1.0).item(),
            None if a.path is None else a.path.tobytes())


def ab(V, gs, ids, pairs):
    print(f"# per attempt ({len(ids)} thesis bin grasps per pair, seed = grasp id, 5 s; CPU ms per attempt, all "
          f"outcomes; the two interleaved attempt by attempt, alternating which runs first)")
    print(f"{'pair':22s} {'python':>8s} {'compiled':>8s} {'ratio':>6s}  identical of attempts (planned)")
    tot = dict.fromkeys(V, 0.0)
    n_same = n_all = 0
    mismatch = []
    for pair in pairs:
        planner, objective = pair.split(":")
        t = dict.fromkeys(V, 0.0)
        same = planned = 0
        for i, g in enumerate(ids):
            pose, res = gs.pose(int(g)), {}
            for name in (list(V) if i % 2 == 0 else list(V)[::-1]):
                c = time.process_time()
                res[name] = V[name].plan(pose, planner, objective, seed=int(g))
                t[name] += time.process_time() - c
            a, b = res["python"], res["compiled"]
            planned += a.outcome not in ("no_ik", "goal_in_collision")
            ok = record(a) == record(b)
            same += ok
            if not ok:
                mismatch.append(f"{pair} grasp {g}: python {a.outcome} ({a.n_checks} checks, {a.planning_time:.2f} "
                                f"s), compiled {b.outcome} ({b.n_checks} checks, {b.planning_time:.2f} s)")
        for k in tot:
            tot[k] += t[k]
        n = len(ids)
        n_same, n_all = n_same + same, n_all + n
        print(f"{pair:22s} {t['python'] / n * 1e3:8.1f} {t['compiled'] / n * 1e3:8.1f} "
              f"{t['python'] / t['compiled']:5.2f}x  {same} of {n} ({planned})", flush=True)
    m = len(ids) * len(pairs)
    print(f"{'mix (all pairs)':22s} {tot['python'] / m * 1e3:8.1f} {tot['compiled'] / m * 1e3:8.1f} "
          f"{tot['python'] / tot['compiled']:5.2f}x  {n_same} of {n_all} identical")
    for line in mismatch:
        print("  differs:", line)


class Phases:
    """CPU in the Python-side phases of the compiled planner, by wrapping: IK, the path certificate, the
    clearance objective's motion cost, coal's finish of flagged states (called from the C++ functor)."""

    def __init__(self, pp):
        from binpick_core.planning import objectives
        self.t = {"ik": 0.0, "certificate": 0.0, "clearance motionCost": 0.0, "coal finish (flagged states)": 0.0}
        self._wrap(pp.ik, "solve", "ik")
        self._wrap(pp.certifier, "certify", "certificate")
        self._wrap(pp.checker, "_finish", "coal finish (flagged states)")
        cls = objectives._classes()[0]
        self._wrap(cls, "motionCost", "clearance motionCost")

    def _wrap(self, owner, name, phase):
        fn = getattr(owner, name)
        t = self.t

        def timed(*a, **k):
            c = time.process_time()
            try:
                return fn(*a, **k)
            finally:
                t[phase] += time.process_time() - c
        setattr(owner, name, timed)


def profile(pp, gs, ids, pairs):
    ph = Phases(pp)  # (the IK's own coal checks count as IK; finish calls inside a certificate as both)
    total = 0.0
    for pair in pairs:
        planner, objective = pair.split(":")
        for g in ids:
            c = time.process_time()
            pp.plan(gs.pose(int(g)), planner, objective, seed=int(g))
            total += time.process_time() - c
    print(f"\n# where the time goes with the compiled check ({len(ids)} grasps x {len(pairs)} pairs, "
          f"{total / (len(ids) * len(pairs)) * 1e3:.1f} CPU ms per attempt; wrapped phases, shares of the total)")
    for k, v in ph.t.items():
        print(f"{k:32s} {v / total:6.1%}")
    rest = total - sum(v for k, v in ph.t.items() if k != "coal finish (flagged states)")
    print(f"{'rest (OMPL C++, kernel, Python glue)':32s} {rest / total:6.1%}  (includes the coal finish outside "
          f"the certificate)")


def per_check(python, compiled, cell, n=3000, seed=2):
    """OMPL's DiscreteMotionValidator (si.checkMotion, all in C++ but the checks) on the same random motions
    around the scan pose, blocks interleaved: CPU µs per state check, Python checker vs compiled check."""
    rng = np.random.default_rng(seed)
    A = np.clip(cell.scan() + rng.normal(0, 0.6, (n, cell.nq)), cell.lower, cell.upper)
    B = np.clip(A + rng.normal(0, 0.4, (n, cell.nq)), cell.lower, cell.upper)
    t, checks, verdicts = {"python": 0.0, "compiled": 0.0}, {}, {}
    for name, pp in (("python", python), ("compiled", compiled)):
        s1, s2 = pp.si.allocState(), pp.si.allocState()
        checks[name], verdicts[name] = 0, []
        for lo in range(0, n, 500):
            for k in range(lo, min(n, lo + 500)):
                s1[0:cell.nq], s2[0:cell.nq] = A[k].tolist(), B[k].tolist()
                c0, n0 = time.process_time(), pp.checks_so_far()
                verdicts[name].append(pp.si.checkMotion(s1, s2))
                t[name] += time.process_time() - c0
                checks[name] += pp.checks_so_far() - n0
    assert verdicts["python"] == verdicts["compiled"] and checks["python"] == checks["compiled"]
    print(f"# per state check: OMPL's DiscreteMotionValidator on {n} random motions ({checks['python']} checks, "
          f"{np.mean(verdicts['python']):.0%} valid, same verdicts and checks): python "
          f"{t['python'] / checks['python'] * 1e6:.2f} µs, compiled {t['compiled'] / checks['compiled'] * 1e6:.2f} µs "
          f"per check ({t['python'] / t['compiled']:.2f}x; incl. the Python call of checkMotion per motion)\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grasps", type=int, default=90)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--pairs", default=PAIRS)
    ap.add_argument("--profile", type=int, default=20, help="grasps per pair of the profile (0: none)")
    ap.add_argument("--per-check-only", action="store_true", help="the per-check section alone")
    args = ap.parse_args(argv)
    cell, gs, ids = sample_grasps(args.grasps, args.seed)
    print("prepare:", prepare(cell, 10 ** 9), flush=True)
    st = PlanSettings(time_limit=5.0, keep_path=True)
    compiled = PathPlanner(cell, st)
    make = planning.compiled_check
    planning.compiled_check = lambda checker: None  # today's default: the Python checker
    python = PathPlanner(cell, st)
    planning.compiled_check = make
    assert compiled.compiled is not None and python.compiled is None
    for pp in (compiled, python):  # warm: numba loads, first allocations
        pp.plan(gs.pose(int(ids[0])), "RRTConnect", "clearance", seed=1)
    per_check(python, compiled, cell)
    if args.per_check_only:
        return
    c0 = time.process_time()
    ab({"python": python, "compiled": compiled}, gs, ids, args.pairs.split(","))
    print(f"(A/B section: {time.process_time() - c0:.0f} CPU s)")
    if args.profile:
        profile(compiled, gs, ids[:args.profile], args.pairs.split(","))


if __name__ == "__main__":
    main()
