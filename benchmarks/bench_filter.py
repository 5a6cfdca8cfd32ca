"""The exact filter (planning.checker=filtered) vs coal's exact checker: per check, per motion, per attempt.

    python benchmarks/bench_filter.py [--grasps N] [--seed K] [--pairs P:O,P:O,...] [--random N] [--no-sweep]

One process, CPU time (time.process_time: other load on the shared machine does not count, cache sharing still
does). Everything is interleaved: the same states, motions, grasps and seeds go through both checkers in turn.

Sections
  0. first run  numba compile (empty cache) vs a cached load, the covers' build, filling the certificate tables
                (exact_filter.prepare), in fresh subprocesses with empty caches.
  1. per check  the states the planners check on ``--grasps`` bin grasps (recorded from the exact runs of
                section 3) plus ``--random`` uniform states: CPU µs per check, verdict differences, how often
                coal still runs.
  2. per motion OMPL's discrete motion check (si.checkMotion) on motions between recorded states.
  3. attempt    every planner × objective pair of ``--pairs`` (default: thesis_bin's 12): exact, filtered,
                filtered + per-motion validator, attempt by attempt, each attempt twice: CPU ms, identical
                paths and efforts (n_checks); the thesis_bin mix extrapolated from the exact run's 5.4 h.
  4. sweep      wall times of ``python -m sweep sweep=tiny`` and of the default sweep: exact, then the default
                settings (filtered + per-motion) with the tables warm, then the default settings with empty
                certificate and numba caches (a fresh machine), each with a fresh output root.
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

import binpick_core.planning.planner as planning  # noqa: E402
from binpick_core.collision.exact_filter import FilteredChecker, prepare  # noqa: E402
from binpick_core.planning.planner import PathPlanner, PlanSettings  # noqa: E402
from bench_thesis_bin import sample_grasps  # noqa: E402

PAIRS = ",".join(f"{p}:{o}" for p in ("LBKPIECE1", "RRTConnect", "SBL") for o in ("length", "clearance", "work",
                                                                                "statecost"))
FULL_ATTEMPTS = 453600  # thesis_bin: 7560 grasps x 12 pairs x 5 repetitions
FULL_EXACT_H = 5.4  # its measured wall time with the exact checker (docs/benchmarks.md)

FIRST_RUN = """
import sys, time; t0 = time.process_time(); w0 = time.time()
from binpick_core.cell.build import build_cell
from binpick_core.collision.checker import CollisionChecker
cell = build_cell(); t1 = time.process_time()
CollisionChecker(cell).in_collision(cell.scan()); t2 = time.process_time()
from binpick_core.collision.exact_filter import FilteredChecker, prepare
f = FilteredChecker(cell); t3 = time.process_time()
f.in_collision(cell.scan()); t4 = time.process_time()
f.clearance_along(cell.scan()[None]); t5 = time.process_time()
fill = prepare(cell, 10 ** 9)["cpu_s"] if sys.argv[1] == "fill" else 0.0
print(f"{t1 - t0:.2f} {t2 - t1:.2f} {t3 - t2:.2f} {t4 - t3:.2f} {t5 - t4:.2f} {fill:.1f} {time.time() - w0:.2f}")
"""


def first_run():
    print("# 0. first run (fresh subprocesses; CPU s): cell build | exact checker | filter covers + table choice | "
          "first filtered check (numba compile or cache load) | first clearance (same) | prepare's table fill | "
          "wall s")
    with tempfile.TemporaryDirectory() as numba_cache, tempfile.TemporaryDirectory() as certs:
        env = dict(os.environ, NUMBA_CACHE_DIR=numba_cache, BINPICK_CACHE=certs, PYTHONPATH=str(ROOT))
        for label, fill in (("empty caches", "fill"), ("cached", "-"), ("cached", "-")):
            out = subprocess.run([sys.executable, "-c", FIRST_RUN, fill], env=env, capture_output=True, text=True,
                                 check=True).stdout.split()
            print(f"{label:13s} cell {out[0]} | exact {out[1]} | covers {out[2]} | first check {out[3]} | "
                  f"first clearance {out[4]} | fill {out[5]} | wall {out[6]}", flush=True)


def run_attempt(pp, pose, planner, objective, seed):
    t = time.process_time()
    a = pp.plan(pose, planner, objective, seed=seed)
    return time.process_time() - t, a


def attempts_section(V, gs, ids, pairs, record):
    """Each attempt twice (pass 1, pass 2: the tables are filled before, so both are warm; two passes show
    the noise), every variant in turn on the same grasp and seed."""
    print(f"\n# 3. per attempt ({len(ids)} bin grasps per pair, seed = grasp id, 5 s; CPU ms per attempt, all "
          f"outcomes, mean of 2 passes; variants interleaved attempt by attempt; identical = same outcome, same "
          f"waypoints and same n_checks as exact in the same pass)")
    print(f"{'pair':22s} {'exact':>7s} {'filtered':>8s} {'ratio':>6s} {'per-motion':>10s} {'ratio':>6s}  "
          f"identical (filtered, per-motion) of attempts (planned)")
    tot = dict.fromkeys(V, 0.0)
    mismatch = []
    for pair in pairs:
        planner, objective = pair.split(":")
        t = dict.fromkeys(V, 0.0)
        same = dict.fromkeys(V, 0)
        planned = 0
        for rep in (0, 1):
            for g in ids:
                pose = gs.pose(int(g))
                res = {}
                for name, pp in V.items():
                    record[0] = rep == 0 and name == "exact"
                    dt, res[name] = run_attempt(pp, pose, planner, objective, int(g))
                    record[0] = False
                    t[name] += dt / 2
                a = res["exact"]
                planned += a.path is not None
                for name, b in res.items():
                    ok = (a.outcome == b.outcome and a.n_checks == b.n_checks
                          and (a.path is None or (b.path is not None and np.array_equal(a.path, b.path))))
                    same[name] += ok
                    if not ok:
                        mismatch.append(f"{pair} grasp {g} pass {rep + 1}: exact {a.outcome} ({a.n_checks} checks, "
                                        f"{a.planning_time:.2f} s), {name} {b.outcome} ({b.n_checks} checks, "
                                        f"{b.planning_time:.2f} s)")
        n = len(ids)
        for k in tot:
            tot[k] += t[k]
        print(f"{pair:22s} {t['exact'] / n * 1e3:7.1f} {t['filtered'] / n * 1e3:8.1f} "
              f"{t['exact'] / t['filtered']:5.2f}x {t['per_motion'] / n * 1e3:10.1f} "
              f"{t['exact'] / t['per_motion']:5.2f}x  {same['filtered']}, {same['per_motion']} of {2 * n} "
              f"({planned})", flush=True)
    m = len(ids) * len(pairs)
    print(f"{'all pairs':22s} {tot['exact'] / m * 1e3:7.1f} {tot['filtered'] / m * 1e3:8.1f} "
          f"{tot['exact'] / tot['filtered']:5.2f}x {tot['per_motion'] / m * 1e3:10.1f} "
          f"{tot['exact'] / tot['per_motion']:5.2f}x")
    if len(pairs) == 12:  # the preset's mix: every pair is a twelfth of its attempts
        print(f"thesis_bin ({FULL_ATTEMPTS} attempts), extrapolated from its measured {FULL_EXACT_H} h with exact by "
              f"the CPU ratio of this mix: filtered {FULL_EXACT_H * tot['filtered'] / tot['exact']:.2f} h, "
              f"per-motion (the default) {FULL_EXACT_H * tot['per_motion'] / tot['exact']:.2f} h")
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
    ap.add_argument("--sweeps", default="tiny,default", help="sweep presets timed in section 4")
    ap.add_argument("--only-sweeps", action="store_true", help="section 4 alone")
    args = ap.parse_args(argv)
    if args.only_sweeps:
        return sweeps(args.sweeps.split(","))
    first_run()
    cell, gs, ids = sample_grasps(args.grasps, args.seed)
    st = dict(time_limit=5.0, keep_path=True)
    print("prepare (the driver's table fill, where this machine's cache lacks them):", prepare(cell, 10 ** 9),
          flush=True)
    compiled_check = planning.compiled_check  # (the Python checker's variants: bench_compiled_check.py has the rest)
    planning.compiled_check = lambda checker: None
    exact = PathPlanner(cell, PlanSettings(**st, checker="exact", per_motion=False))
    filt = PathPlanner(cell, PlanSettings(**st, checker="filtered", per_motion=False))
    motion = PathPlanner(cell, PlanSettings(**st))  # the defaults before the compiled check: filtered + per-motion
    planning.compiled_check = compiled_check
    assert isinstance(motion.checker, FilteredChecker) and motion.si_motion is not motion.si
    for pp in (filt, motion):
        pp.checker.in_collision(cell.scan())  # numba's cache load is in section 0
    certs = filt.checker.certs
    print(f"certificate tables used: {filt.checker.tables_used}: "
          + ", ".join(f"{certs.names[t]} {np.mean(certs.states[certs.off[t]:certs.off[t] + certs.n1[t] * certs.n2[t]] == 1):.0%}"
                      for t in certs.tab_of_pair[certs.tab_of_pair >= 0]) + " of cells proven free", flush=True)
    seen, record, exact_check = [], [False], exact.checker.in_collision

    def recording(q):
        if record[0]:
            seen.append(np.array(q, float))
        return exact_check(q)
    exact.checker.in_collision = recording
    pairs = args.pairs.split(",")
    attempts_section({"exact": exact, "filtered": filt, "per_motion": motion}, gs, ids, pairs, record)
    del exact.checker.in_collision

    P = np.array(seen)
    P = P[np.random.default_rng(args.seed).permutation(len(P))[:args.states]]
    rng = np.random.default_rng(args.seed)
    U = rng.uniform(cell.lower, cell.upper, (args.random, cell.nq))
    print("\n# 1. per check (CPU µs)")
    print(f"{'states':28s} {'n':>7s} {'colliding':>9s} {'exact':>7s} {'filtered':>8s} {'ratio':>6s}  coal runs on"
          f"  verdict differences")
    total = 0
    for name, Q in (("planner states", P), ("uniform random", U)):
        s0, c0 = filt.checker.flagged_states, filt.checker.checks
        te, tf, diff, coll = per_check(exact.checker, filt.checker, Q)
        frac = (filt.checker.flagged_states - s0) / max(filt.checker.checks - c0, 1)
        total += len(Q)
        print(f"{name:28s} {len(Q):7d} {coll:9d} {te:7.2f} {tf:8.2f} {te / tf:5.2f}x  {frac:10.1%}  {diff}",
              flush=True)
    print(f"total states compared: {total}")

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
        sweeps(args.sweeps.split(","))


def sweeps(names):
    print("\n# 4. sweep wall times, s (a fresh output root each, one after the other; `fresh caches`: empty "
          "BINPICK_CACHE and NUMBA_CACHE_DIR, as on a new machine; the machine is shared, so wall times carry "
          "its load)")
    exact = ["planning.checker=exact", "planning.per_motion=false"]  # (the old defaults)
    variants = (("exact", exact, False), ("default, tables warm", [], False), ("exact, fresh caches", exact, True),
                ("default, fresh caches", [], True))
    for sweep in names:
        for label, extra, fresh in variants:
            with tempfile.TemporaryDirectory() as out, tempfile.TemporaryDirectory() as cache:
                env = dict(os.environ, PYTHONPATH=str(ROOT))
                if fresh:
                    env.update(BINPICK_CACHE=cache, NUMBA_CACHE_DIR=cache)
                t = time.time()
                subprocess.run([sys.executable, "-m", "sweep", f"sweep={sweep}", *extra, f"output_root={out}",
                                "report=false"], cwd=ROOT, check=True, capture_output=True, env=env)
                print(f"sweep={sweep:8s} {label:22s} {time.time() - t:6.1f} s", flush=True)


if __name__ == "__main__":
    main()
