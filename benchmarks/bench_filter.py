"""The exact filter (planning.checker=filtered) vs coal's exact checker: per check, per motion, per attempt.

    python benchmarks/bench_filter.py [--grasps N] [--seed K] [--pairs P:O,P:O,...] [--random N] [--no-sweep]

One process, CPU time (time.process_time: other load on the shared machine does not count, cache sharing still
does). Everything is interleaved: the same states, motions, grasps and seeds go through both checkers in turn.

Sections
  0. first run  numba compile (empty cache) vs a cached load, the covers' build, in fresh subprocesses.
  1. per check  the states the planners check on ``--grasps`` bin grasps (recorded from the exact runs of
                section 3) plus ``--random`` uniform states: CPU µs per check, verdict differences, how often
                coal still runs, the certificate cells proven and their CPU cost.
  2. per motion OMPL's discrete motion check (si.checkMotion) on motions between recorded states.
  3. attempt    every planner × objective pair of ``--pairs``: exact, filtered, filtered + per-motion validator,
                attempt by attempt, each attempt twice (cold / warm certificate tables): CPU ms, identical paths.
  4. sweep      ``python -m sweep sweep=tiny`` wall time, exact then filtered (fresh output roots).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from binpick_core.planning import PathPlanner, PlanSettings  # noqa: E402
from bench_thesis_bin import sample_grasps  # noqa: E402

PAIRS = "RRTConnect:length,RRTConnect:clearance,LBKPIECE1:length,LBKPIECE1:clearance,SBL:length,SBL:clearance"

FIRST_RUN = """
import time; t0 = time.process_time(); w0 = time.time()
from binpick_core.cell import build_cell
from binpick_core.collision import CollisionChecker
cell = build_cell(); t1 = time.process_time()
CollisionChecker(cell).in_collision(cell.scan()); t2 = time.process_time()
from binpick_core.exact_filter import FilteredChecker
f = FilteredChecker(cell); t3 = time.process_time()
f.in_collision(cell.scan()); t4 = time.process_time()
print(f"{t1 - t0:.2f} {t2 - t1:.2f} {t3 - t2:.2f} {t4 - t3:.2f} {time.time() - w0:.2f}")
"""


def first_run():
    print("# 0. first run (fresh subprocesses; CPU s): cell build | exact checker | filter covers + tables | "
          "first filtered check (numba compile or cache load) | wall s")
    with tempfile.TemporaryDirectory() as numba_cache, tempfile.TemporaryDirectory() as certs:
        env = dict(os.environ, NUMBA_CACHE_DIR=numba_cache, BINPICK_CACHE=certs, PYTHONPATH=str(ROOT))
        for label in ("empty numba cache", "cached", "cached"):
            out = subprocess.run([sys.executable, "-c", FIRST_RUN], env=env, capture_output=True, text=True,
                                 check=True).stdout.split()
            print(f"{label:18s} cell {out[0]} | exact {out[1]} | covers {out[2]} | first check {out[3]} | "
                  f"wall {out[4]}", flush=True)


def run_attempt(pp, pose, planner, objective, seed):
    t = time.process_time()
    a = pp.plan(pose, planner, objective, seed=seed)
    return time.process_time() - t, a


def attempts_section(V, gs, ids, pairs, record):
    """Each attempt twice: pass 1 with the certificate tables as this run has them so far (cold: cells are
    proven as the attempts meet them), pass 2 with the cells pass 1 proved (warm, as in a long run)."""
    print(f"\n# 3. per attempt ({len(ids)} bin grasps per pair, seed = grasp id, 5 s; CPU ms per attempt, all "
          f"outcomes; variants interleaved attempt by attempt; cold = pass 1, warm = pass 2 of the same attempts; "
          f"identical = same waypoints as exact in the same pass, of the attempts exact planned)")
    print(f"{'pair':22s} {'exact':>7s} {'filt cold':>9s} {'filt warm':>9s} {'ratio':>6s} {'per-motion warm':>15s} "
          f"{'ratio':>6s}  identical (filtered, per-motion)")
    tot = dict(exact=0.0, cold=0.0, warm=0.0, motion=0.0)
    mismatch = []
    for pair in pairs:
        planner, objective = pair.split(":")
        t = dict(exact=0.0, cold=0.0, warm=0.0, motion=0.0, motion_cold=0.0)
        same = {"filtered": 0, "per_motion": 0}
        planned = 0
        for rep in (0, 1):
            for g in ids:
                pose = gs.pose(int(g))
                res = {}
                for name, pp in V.items():
                    record[0] = rep == 0 and name == "exact"
                    dt, res[name] = run_attempt(pp, pose, planner, objective, int(g))
                    record[0] = False
                    key = {"exact": "exact", "filtered": "warm" if rep else "cold",
                           "per_motion": "motion" if rep else "motion_cold"}[name]
                    t[key] += dt / (2 if name == "exact" else 1)
                a = res["exact"]
                planned += a.path is not None
                for name in same:
                    b = res[name]
                    ok = a.outcome == b.outcome and (a.path is None or (b.path is not None and
                                                                         np.array_equal(a.path, b.path)))
                    same[name] += a.path is not None and ok
                    if not ok:
                        mismatch.append(f"{pair} grasp {g} pass {rep + 1}: exact {a.outcome} "
                                        f"({a.planning_time:.2f} s), {name} {b.outcome} ({b.planning_time:.2f} s)")
        n = len(ids)
        for k in tot:
            tot[k] += t[k]
        print(f"{pair:22s} {t['exact'] / n * 1e3:7.1f} {t['cold'] / n * 1e3:9.1f} {t['warm'] / n * 1e3:9.1f} "
              f"{t['exact'] / t['warm']:5.2f}x {t['motion'] / n * 1e3:15.1f} {t['exact'] / t['motion']:5.2f}x  "
              f"{same['filtered']}, {same['per_motion']} of {planned}", flush=True)
    m = len(ids) * len(pairs)
    print(f"{'all pairs':22s} {tot['exact'] / m * 1e3:7.1f} {tot['cold'] / m * 1e3:9.1f} {tot['warm'] / m * 1e3:9.1f} "
          f"{tot['exact'] / tot['warm']:5.2f}x {tot['motion'] / m * 1e3:15.1f} {tot['exact'] / tot['motion']:5.2f}x")
    for line in mismatch:
        print("  differs:", line)
    return tot


def per_check(exact, filt, Q, block=2000):
    """CPU µs per check for both checkers, interleaved in blocks; verdicts compared."""
    te = tf = 0.0
    diff = coll = 0
    for i in range(0, len(Q), block):
        B = Q[i:i + block]
        t = time.process_time()
        a = [exact.in_collision(q) for q in B]
        te += time.process_time() - t
        t = time.process_time()
        b = [filt.in_collision(q) for q in B]
        tf += time.process_time() - t
        diff += sum(x != y for x, y in zip(a, b))
        coll += sum(a)
    return te / len(Q) * 1e6, tf / len(Q) * 1e6, diff, coll


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grasps", type=int, default=12)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--pairs", default=PAIRS)
    ap.add_argument("--random", type=int, default=30000)
    ap.add_argument("--states", type=int, default=100000, help="planner states re-checked in section 1")
    ap.add_argument("--no-sweep", action="store_true")
    args = ap.parse_args(argv)
    first_run()
    cell, gs, ids = sample_grasps(args.grasps, args.seed)
    st = dict(time_limit=5.0, keep_path=True)
    exact = PathPlanner(cell, PlanSettings(**st, checker="exact"))
    filt = PathPlanner(cell, PlanSettings(**st, checker="filtered"))
    motion = PathPlanner(cell, PlanSettings(**st, checker="filtered", per_motion=True))
    motion.checker.certs = filt.checker.certs  # one table, as workers share the cache file
    motion.checker._pack()
    for pp in (filt, motion):
        pp.checker.in_collision(cell.scan())  # numba's cache load is in section 0
    certs = filt.checker.certs
    t = time.process_time()
    certs.fill()
    cells_filled = certs.computed
    print(f"certificate tables used: {filt.checker.tables_used}; filling them (once per cell hash, then cached): "
          f"{time.process_time() - t:.1f} CPU s, {certs.computed} cells, "
          + ", ".join(f"{certs.names[certs.tab_of_pair[k]]} {np.mean(certs.states[certs.off[certs.tab_of_pair[k]]:certs.off[certs.tab_of_pair[k]] + certs.n1[certs.tab_of_pair[k]] * certs.n2[certs.tab_of_pair[k]]] == 1):.0%}"
                      for k in np.flatnonzero(certs.tab_of_pair >= 0)) + " of cells proven free", flush=True)
    prove_cpu = [0.0]
    prove = certs.prove

    def timed_prove(*a):
        t = time.process_time()
        prove(*a)
        prove_cpu[0] += time.process_time() - t
    certs.prove = timed_prove
    seen, record, exact_check = [], [False], exact.checker.in_collision

    def recording(q):
        if record[0]:
            seen.append(np.array(q, float))
        return exact_check(q)
    exact.checker.in_collision = recording
    pairs = args.pairs.split(",")
    attempts_section({"exact": exact, "filtered": filt, "per_motion": motion}, gs, ids, pairs, record)
    del exact.checker.in_collision
    cells_in_attempts = certs.computed - cells_filled

    P = np.array(seen)
    P = P[np.random.default_rng(args.seed).permutation(len(P))[:args.states]]
    rng = np.random.default_rng(args.seed)
    U = rng.uniform(cell.lower, cell.upper, (args.random, cell.nq))
    print(f"\n# 1. per check (CPU µs; the filter's certificate cells proven so far: {certs.computed}, "
          f"{prove_cpu[0]:.1f} CPU s, {prove_cpu[0] / max(certs.computed, 1) * 1e6:.0f} µs per cell, "
          f"{cells_in_attempts} of them after the fill)")
    print(f"{'states':28s} {'n':>7s} {'colliding':>9s} {'exact':>7s} {'filtered':>8s} {'ratio':>6s}  coal runs on"
          f"  verdict differences")
    total = 0
    for name, Q in (("planner states", P), ("uniform random (cold)", U), ("uniform random (warm)", U)):
        s0, c0 = filt.checker.flagged_states, filt.checker.checks
        te, tf, diff, coll = per_check(exact.checker, filt.checker, Q)
        frac = (filt.checker.flagged_states - s0) / max(filt.checker.checks - c0, 1)
        total += len(Q)
        print(f"{name:28s} {len(Q):7d} {coll:9d} {te:7.2f} {tf:8.2f} {te / tf:5.2f}x  {frac:10.1%}  {diff}",
              flush=True)
    print(f"total states compared: {total}, certificate cells now {certs.computed} "
          f"({(certs.states == 1).sum()} proven free)")

    print("\n# 2. per motion (si.checkMotion at planning.resolution on motions between planner states k and k+5; "
          "OMPL's validator calling each checker per state, and the per-motion validator; CPU µs per motion)")
    A, B = P[:-5:3], P[5::3]
    verdict = {}
    for label, si in (("exact", exact.si), ("filtered", filt.si), ("per-motion", motion.si_motion)):
        s1, s2 = si.allocState(), si.allocState()
        out, t = [], time.process_time()
        for a, b in zip(A, B):
            s1[0:cell.nq] = a.tolist()
            s2[0:cell.nq] = b.tolist()
            out.append(si.checkMotion(s1, s2))
        verdict[label] = (time.process_time() - t) / len(A) * 1e6, np.array(out)
    te, ve = verdict["exact"]
    print(f"{len(A)} motions ({ve.mean():.1%} valid): exact {te:.1f} µs"
          + "".join(f", {k} {v[0]:.1f} µs ({te / v[0]:.2f}x, verdict differences {int((ve != v[1]).sum())})"
                    for k, v in verdict.items() if k != "exact"))

    if not args.no_sweep:
        print("\n# 4. python -m sweep sweep=tiny, wall s (a fresh output root each; ACM and numba caches warm; "
              "the machine is shared, so wall times carry its load)")
        for checker in ("exact", "filtered"):
            with tempfile.TemporaryDirectory() as out:
                t = time.time()
                subprocess.run([sys.executable, "-m", "sweep", "sweep=tiny", f"planning.checker={checker}",
                                f"output_root={out}", "report=false"], cwd=ROOT, check=True,
                               capture_output=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
                print(f"{checker:9s} {time.time() - t:6.1f} s", flush=True)


if __name__ == "__main__":
    main()
