"""What one `thesis_bin` attempt costs, per planner × objective, and what that means for the full preset.

    python benchmarks/bench_thesis_bin.py [--grasps N] [--seed K] [--cores C] [--skip-naive] [--memo-only]

One process, one core. A fixed random sample of the preset's 7560 bin grasps (14 × 20 points × 27
orientations) is planned once per combination of the preset (LBKPIECE1, RRTConnect, SBL × length, clearance,
work, statecost; 5 s, default PlanSettings), with the attempt seed the grasp id. Reported per combination: the
outcomes, CPU ms per attempt (all outcomes), and for the successes the OMPL planning and simplification times.
Phases are CPU time: IK, the dense re-check and the path's exact clearance are timed where planning.py calls
them; OMPL (solve, simplification, repairs: C++ calling our Python checker) is the rest, and its planning share
comes from the attempts' own wall times. The full preset (7560 grasps × 12 × 5
repetitions = 453,600 attempts) is then extrapolated to ``--cores``
workers at the measured 2-worker efficiency of bench_sweep (1.83 / 2).

Section 2 measures the clearance the `clearance` objective evaluates on every state of every candidate motion:
per state without pruning (all robot–obstacle pairs, one GJK each), per state pruned (bounding spheres vs
obstacle AABBs), and a whole motion in one batched call, on the same states, with the values compared. Unless
``--skip-naive``, the clearance combinations are also planned with the per-state unpruned clearance, i.e. what
the objective cost before the batching and pruning.

Section 4 (alone with ``--memo-only``) plans the clearance combinations with and without the objective's memo of
motion costs, attempt by attempt interleaved, and checks that the paths are the same.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from binpick_core.cell.build import build_cell  # noqa: E402
from binpick_core.reachability.grasps import make_grasp_set  # noqa: E402
import binpick_core.planning.planner as planning  # noqa: E402
from binpick_core.planning.planner import OUTCOMES, PathPlanner, PlanSettings  # noqa: E402

PLANNERS = ("LBKPIECE1", "RRTConnect", "SBL")
OBJECTIVES = ("length", "clearance", "work", "statecost")
FULL_ATTEMPTS = 7560 * 12 * 5
TWO_WORKER_EFFICIENCY = 1.83 / 2  # bench_sweep: 2 workers vs 1
BIN = {"type": "bin", "counts": [14, 20], "height": 0.035,
       "orientations": {"tilt_deg": 30, "tilts": 3, "spins_deg": [0, 120, 240]}}


def sample_grasps(n, seed):
    """The default cell, the preset's bin grasp set and a fixed random sample of ``n`` of its grasp ids."""
    cell = build_cell()
    gs = make_grasp_set(BIN, cell.spec)
    return cell, gs, np.random.default_rng(seed).choice(len(gs), n, replace=False)


class PhaseTimer:
    """CPU time spent in the planner's Python-side phases (IK, the dense re-check, the path's exact clearance),
    by wrapping the functions planning.py calls; OMPL's solve + simplification is the rest of an attempt."""

    PHASES = ("ik", "recheck", "clearance")

    def __init__(self, pp):
        self.t = dict.fromkeys(self.PHASES, 0.0)
        self._undo = []
        self._wrap(pp.ik, "solve", "ik")
        self._wrap(planning, "first_collision", "recheck")
        self._wrap(planning, "min_clearance", "clearance")

    def _wrap(self, owner, name, phase):
        fn = getattr(owner, name)

        def timed(*a, **k):
            t = time.process_time()
            try:
                return fn(*a, **k)
            finally:
                self.t[phase] += time.process_time() - t
        setattr(owner, name, timed)
        self._undo.append((owner, name, fn))

    def close(self):
        for owner, name, fn in self._undo:
            setattr(owner, name, fn)


def checks_made(pp) -> int:
    """State checks of the planner's checker so far, with those OMPL made through the compiled check (which
    the Python checker's counter does not see)."""
    return pp.checker.checks + (pp.compiled.calls if pp.compiled is not None else 0)


def plan_combo(pp, gs, ids, planner, objective):
    """CPU s per attempt, CPU s per phase (summed), the OMPL planning : simplification wall-time ratio, and the
    collision checks made."""
    cpu, plan, simp, outcomes = [], 0.0, 0.0, Counter()
    checks, timer = checks_made(pp), PhaseTimer(pp)
    try:
        for g in ids:
            t = time.process_time()
            a = pp.plan(gs.pose(int(g)), planner, objective, seed=int(g))
            cpu.append(time.process_time() - t)
            outcomes[a.outcome] += 1
            plan += np.nan_to_num(a.planning_time)
            simp += np.nan_to_num(a.simplify_time)
    finally:
        timer.close()
    cpu = np.array(cpu)
    phases = dict(timer.t, ompl=cpu.sum() - sum(timer.t.values()))
    return cpu, phases, plan / max(plan + simp, 1e-12), checks_made(pp) - checks, outcomes


def naive_clearance(pp):
    """Make the planner's clearance per state and unpruned, as a straightforward implementation computes it
    (instance attributes shadow the methods; the returned function removes them)."""
    ch = pp.checker
    ch.clearance = lambda q, exact=False: ch._clearance_all(q, exact)
    ch.clearance_along = lambda Q, exact=False: min(ch._clearance_all(q, exact) for q in Q)

    def restore():
        del ch.clearance, ch.clearance_along
    return restore


class _NoMemo(dict):
    """A memo that never remembers: the clearance objective without its memo."""

    def __contains__(self, key):
        return False

    def __setitem__(self, key, value):
        pass


def memo_study(pp, gs, ids):
    """Section 4: CPU ms per clearance attempt with and without the memo, and whether the paths agree."""
    make = planning.make_objective

    def unmemoized(name, si, checker=None):
        obj = make(name, si, checker)
        obj._memo = _NoMemo()
        return obj
    print("\n# 4. the clearance objective's memo of motion costs (attempts interleaved)")
    for p in PLANNERS:
        t, same = [0.0, 0.0], 0
        for g in ids:
            paths = []
            for i, objective_factory in enumerate((unmemoized, make)):
                planning.make_objective = objective_factory
                c = time.process_time()
                a = pp.plan(gs.pose(int(g)), p, "clearance", seed=int(g))
                t[i] += time.process_time() - c
                paths.append((a.outcome, np.nan_to_num(a.path_length)))
            planning.make_objective = make
            same += paths[0] == paths[1]
        print(f"{p:11s} without {t[0] / len(ids) * 1e3:7.1f} ms  with {t[1] / len(ids) * 1e3:7.1f} ms  "
              f"({t[0] / t[1]:.2f}x)  same outcome and path length: {same} of {len(ids)}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grasps", type=int, default=30)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument("--skip-naive", action="store_true")
    ap.add_argument("--memo-only", action="store_true")
    args = ap.parse_args(argv)

    cell, gs, ids = sample_grasps(args.grasps, args.seed)
    pp = PathPlanner(cell, PlanSettings(time_limit=5.0))
    if args.memo_only:
        return memo_study(pp, gs, ids)
    print(f"# 1. attempt cost: {args.grasps} of the {len(gs)} bin grasps, one attempt per combination, one core")
    cols = ("ompl", "recheck", "clearance", "ik")
    print(f"{'planner':11s} {'objective':10s} {'CPU ms/attempt':>14s}  % OMPL (of it planning) / re-check / "
          f"clearance / IK   checks/attempt  outcomes")
    total, split = {}, dict.fromkeys(cols, 0.0)
    for p in PLANNERS:
        for o in OBJECTIVES:
            cpu, ph, plan_share, checks, out = plan_combo(pp, gs, ids, p, o)
            total[(p, o)] = cpu.mean()
            for c in cols:
                split[c] += ph[c]
            pct = {c: 100 * ph[c] / cpu.sum() for c in cols}
            print(f"{p:11s} {o:10s} {cpu.mean() * 1e3:14.1f}  {pct['ompl']:3.0f} ({100 * plan_share:3.0f} %) / "
                  f"{pct['recheck']:3.0f} / {pct['clearance']:3.0f} / {pct['ik']:3.0f}   {checks / len(ids):14.0f}  "
                  + ", ".join(f"{k} {out[k]}" for k in OUTCOMES if out[k]), flush=True)
    tot = sum(split.values())
    print("all combinations: " + ", ".join(f"{c} {split[c] / tot:.0%}" for c in cols)
          + " (OMPL = solve + simplification + repairs, C++ calling our Python checker)")
    mean = float(np.mean(list(total.values())))
    share = sum(v for (p, o), v in total.items() if o == "clearance") / sum(total.values())
    wall = FULL_ATTEMPTS * mean / (args.cores * TWO_WORKER_EFFICIENCY)
    print(f"mean {mean * 1e3:.1f} CPU ms per attempt; the clearance objective is {share:.0%} of it")
    print(f"full thesis_bin ({FULL_ATTEMPTS:,} attempts) on {args.cores} workers: ~{wall / 3600:.1f} h "
          f"(target 2 h: needs {mean * 1e3 / (7200 * args.cores * TWO_WORKER_EFFICIENCY / FULL_ATTEMPTS * 1e3):.1f}x "
          f"less per attempt)")

    print("\n# 2. clearance along motions (the clearance objective's inner loop)")
    rng = np.random.default_rng(args.seed)
    scan, ch = cell.scan(), pp.checker
    motions = []
    while len(motions) < 200:
        a, b = (np.clip(scan + rng.normal(0, 0.4, cell.nq), cell.lower, cell.upper) for _ in range(2))
        Q = a + np.linspace(0, 1, 14)[:, None] * (b - a)  # 14 states: a typical minimax discretization
        if not any(ch.in_collision(q) for q in Q):
            motions.append(Q)
    results = {}
    for name, fn in (("per state, all pairs", lambda Q: min(ch._clearance_all(q) for q in Q)),
                     ("per state, pruned", lambda Q: min(ch.clearance(q) for q in Q)),
                     ("batched motion", ch.clearance_along)):
        t = time.process_time()
        vals = [fn(Q) for Q in motions]
        results[name] = ((time.process_time() - t) / len(motions), vals)
    ref = results["per state, all pairs"]
    for name, (t, vals) in results.items():
        same = np.allclose(vals, ref[1], rtol=1e-12, atol=1e-15)
        print(f"{name:22s} {t * 1e6:8.0f} µs per 14-state motion  ({ref[0] / t:4.1f}x)  same values: {same}")

    if not args.skip_naive:
        print("\n# 3. clearance objective attempts: per-state unpruned clearance vs ours")
        restore = naive_clearance(pp)
        naive = {p: plan_combo(pp, gs, ids, p, "clearance")[0].mean() for p in PLANNERS}
        restore()
        for p in PLANNERS:
            print(f"{p:11s} naive {naive[p] * 1e3:7.1f} ms  ours {total[(p, 'clearance')] * 1e3:7.1f} ms  "
                  f"({naive[p] / total[(p, 'clearance')]:.1f}x)")
    memo_study(pp, gs, ids)


if __name__ == "__main__":
    main()
