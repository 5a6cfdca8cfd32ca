"""The work budget (``planning.budget: checks``): the reference pace it is calibrated from, what its check costs per
attempt, and that a CPU hog beside it changes nothing.

    python benchmarks/bench_budget.py [--grasps 40] [--seed 0] [--hog-grasps 20] [--out FILE]

Grasps: a fixed random sample of the thesis_bin preset's bin grasps (``bench_thesis_bin.sample_grasps``), seeds from
the grasp id, the default settings otherwise.

1. **Pace** per planner (objective ``length``): state-validity checks per CPU second of attempts whose only work
   is the solve (simplification, repair, certificate and clearance off, so that ``n_checks`` is the solve's alone);
   and the largest solve effort seen, beside the budget it is compared with (``time_limit`` 5 s × the pace in
   ``PlannerSpec.check_rate``). The pace depends on the machine and its load; the budget does not: it is a
   number of checks.
2. **Cost of the budget check**: ``budget: time`` and ``budget: checks`` planners run the same attempts
   interleaved in one process (CPU time per attempt); identical = same outcome, waypoints, ``n_checks``,
   ``repaired`` and ``min_clearance``.
3. **A CPU hog beside it**: the same attempts planned with a busy loop running on every core in other processes,
   under ``budget: checks`` (every attempt must be identical) and under ``budget: time`` with a limit the attempts
   need (0.05 s: how many differ).
4. **Calibration**: the outcome mix of the 12 thesis_bin planner × objective pairs on the sample under both
   budgets (5 s, the preset's), and every attempt whose outcome differs, with the wall-clock side's solve time.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
from collections import Counter
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_repair import same  # noqa: E402
from bench_thesis_bin import sample_grasps  # noqa: E402
from binpick_core.planning.planner import PLANNERS as SPECS, PathPlanner, PlanSettings, check_budget  # noqa: E402

PLANNERS = ("RRTConnect", "LBKPIECE1", "SBL")


def hog(seconds: float) -> None:
    """A bounded busy loop: what another job on the same core does."""
    end = time.monotonic() + seconds
    x = 0
    while time.monotonic() < end:
        x += 1


def plan_all(pp, gs, ids, planner, objective="length"):
    return [pp.plan(gs.pose(g), planner, objective, seed=int(g)) for g in ids]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grasps", type=int, default=40)
    ap.add_argument("--hog-grasps", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--parts", default="1234", help="which of the four measurements to run")
    ap.add_argument("--out", default=None, help="also append the report to this file")
    args = ap.parse_args(argv)
    lines = [f"# bench_budget: {args.grasps} grasps x {len(PLANNERS)} planners, seed {args.seed}, "
             f"load average {os.getloadavg()[0]:.1f} at the start"]
    say = lambda s="": (print(s, flush=True), lines.append(s))  # noqa: E731
    cell, gs, ids = sample_grasps(args.grasps, args.seed)

    if "1" in args.parts:
        pace(cell, gs, ids, say)
    if "2" in args.parts:
        budget_cost(cell, gs, ids, say)
    if "3" in args.parts:
        beside_a_hog(cell, gs, ids[:args.hog_grasps], say)
    if "4" in args.parts:
        calibration(cell, gs, ids, say)
    if args.out:
        with open(args.out, "a") as f:
            f.write("\n".join(lines) + "\n\n")


def pace(cell, gs, ids, say) -> None:
    say("\n1. pace: checks per CPU second of an attempt whose only work is the solve (no simplification, repair,")
    say("   certificate or clearance; IK is ~1 % of it), and the budget at time_limit 5 s")
    say(f"{'planner':12s} {'solves':>6s} {'checks':>9s} {'CPU s':>8s} {'checks/s':>9s} {'max solve':>9s} "
        f"{'budget':>9s} {'check_rate':>11s}")
    solve_only = PlanSettings(budget="time", simplify=False, repair_check_mm=0.0, certify=False,
                              dense_check_mm=1e6, path_clearance=False)
    for planner in PLANNERS:
        pp = PathPlanner(cell, solve_only)
        n = t = solves = biggest = 0
        for g in ids:
            t0 = time.process_time()
            a = pp.plan(gs.pose(g), planner, "length", seed=int(g))
            if np.isfinite(a.planning_time):  # it reached the solve
                t += time.process_time() - t0
                n, solves, biggest = n + a.n_checks, solves + 1, max(biggest, a.n_checks)
        budget = check_budget(planner, PlanSettings(time_limit=5.0))
        say(f"{planner:12s} {solves:6d} {n:9d} {t:8.3f} {n / max(t, 1e-9):9.0f} {biggest:9d} {budget:9d} "
            f"{SPECS[planner].check_rate:11d}")



def budget_cost(cell, gs, ids, say) -> None:
    say("\n2. cost of the budget check: CPU per attempt, interleaved (time = OMPL's wall-clock limit)")
    say(f"{'planner':12s} {'attempts':>8s} {'time ms':>8s} {'checks ms':>9s} {'ratio':>6s} {'identical':>9s}")
    tot = np.zeros(2)
    for planner in PLANNERS:
        pps = [PathPlanner(cell, PlanSettings(budget=b)) for b in ("time", "checks")]
        cpu, ident = np.zeros(2), 0
        for g in ids:
            out = []
            for k, pp in enumerate(pps):
                t0 = time.process_time()
                out.append(pp.plan(gs.pose(g), planner, "length", seed=int(g)))
                cpu[k] += time.process_time() - t0
            ident += same(*out)
        tot += cpu
        say(f"{planner:12s} {len(ids):8d} {1e3 * cpu[0] / len(ids):8.2f} {1e3 * cpu[1] / len(ids):9.2f} "
            f"{cpu[1] / cpu[0]:6.3f} {ident:6d}/{len(ids)}")
    say(f"{'all':12s} {len(ids) * len(PLANNERS):8d} {'':8s} {'':9s} {tot[1] / tot[0]:6.3f}")



def calibration(cell, gs, ids, say) -> None:
    from bench_filter import PAIRS
    from tasks.provenance import attempt_seed
    pps = {b: PathPlanner(cell, PlanSettings(budget=b, time_limit=5.0)) for b in ("time", "checks")}
    mix = {b: Counter() for b in pps}
    differing = []
    for pair in PAIRS.split(","):
        planner, objective = pair.split(":")
        for g in ids:
            seed = attempt_seed(0, planner, objective, "bin", 0, int(g))
            a = {b: pp.plan(gs.pose(g), planner, objective, seed=seed) for b, pp in pps.items()}
            for b in pps:
                mix[b][a[b].outcome] += 1
            if a["time"].outcome != a["checks"].outcome:
                differing.append(f"  {pair} grasp {g}: time {a['time'].outcome} ({a['time'].planning_time:.2f} s "
                                 f"solve) vs checks {a['checks'].outcome} ({a['checks'].n_checks} checks)")
    n = sum(mix["time"].values())
    say(f"\n4. calibration: {n} attempts of the 12 thesis_bin pairs, 5 s / its check budget; outcome mix")
    outcomes = sorted(set(mix["time"]) | set(mix["checks"]))
    say(f"{'budget':8s} " + " ".join(f"{o:>17s}" for o in outcomes) + f" {'path %':>7s}")
    for b, m in mix.items():
        say(f"{b:8s} " + " ".join(f"{m[o]:>17d}" for o in outcomes) + f" {100 * m['success'] / n:7.2f}")
    say(f"attempts whose outcome differs: {len(differing)}")
    for line in differing:
        say(line)


def beside_a_hog(cell, gs, hids, say) -> None:
    say(f"\n3. a CPU hog on each of the {os.cpu_count()} cores beside the planner, {len(hids)} grasps per planner")
    for budget, limit in (("checks", 5.0), ("time", 0.05)):
        settings = PlanSettings(budget=budget, time_limit=limit)
        for planner in PLANNERS:
            pp = PathPlanner(cell, settings)
            quiet = plan_all(pp, gs, hids, planner)
            hogs = [mp.Process(target=hog, args=(600.0,)) for _ in range(os.cpu_count() or 2)]
            for h in hogs:
                h.start()
            try:
                busy = plan_all(pp, gs, hids, planner)
            finally:
                for h in hogs:
                    h.terminate()
                    h.join()
            ident = sum(same(a, b) for a, b in zip(quiet, busy))
            say(f"budget={budget:6s} time_limit={limit:<5g} {planner:12s} identical {ident}/{len(hids)}")


if __name__ == "__main__":
    main()
