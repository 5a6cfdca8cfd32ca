"""Continuous joints planned on bounds ±π vs on SO2 components (``planning.continuous``), on the Kinova cell.

    python benchmarks/bench_continuous.py [--reps R] [--planners RRTConnect,LBKPIECE1] [--grasps N]

The Kinova Jaco2 cell of conf/cell/kinova.yaml (three continuous joints), its bin grasps of ``sweep=tiny``
(``--grasps`` N of them, all by default), the sweep's attempt seeds over ``--reps`` repetitions; both spaces plan
every attempt with the default settings (the compiled state check over the cell's certificate tables, filled
by prepare where this machine's cache lacks them; certified paths), interleaved attempt by attempt, the order of
the two alternating. Per planner: success rate, mean path length [rad] and execution time [s] of the attempts
both solved, planning CPU (time.process_time: the other load of the machine does not count) and state checks
per planned attempt. Then the compiled check alone: OMPL's discrete motion check (C++ only: the
interpolation and the functor) over the same motions in each space, CPU per checked state.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from binpick_core.collision.exact_filter import prepare  # noqa: E402
from binpick_core.planning.planner import PathPlanner  # noqa: E402
from tasks.config import load_spec  # noqa: E402
from tasks.provenance import attempt_seed  # noqa: E402

SPACES = ("bounds", "so2")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--planners", default="RRTConnect,LBKPIECE1")
    ap.add_argument("--grasps", type=int, default=0)
    args = ap.parse_args()
    spec = load_spec(["sweep=tiny", "cell=kinova", "report=false"])
    from binpick_core.cell.build import build_cell
    cell = build_cell(spec.cell_spec())
    print("prepare:", prepare(cell, 10 ** 9), flush=True)
    base = spec.plan_settings()
    import dataclasses
    P = {m: PathPlanner(cell, dataclasses.replace(base, continuous=m, keep_path=True)) for m in SPACES}
    for m, pp in P.items():
        print(f"{m}: {type(pp.space).__name__}, compiled check {'on' if pp.compiled is not None else 'OFF'}")
    gs = spec.grasp_set("bin")
    ids = np.arange(len(gs))[: args.grasps or None]
    start = cell.scan(spec.settings.scan)
    print(f"# {len(ids)} grasps x {args.reps} reps per planner, objective length, budget {base.budget} "
          f"({base.time_limit:g} s), continuous joints at q {cell.continuous}")
    print("# success: of all attempts; len/exec both: mean path length [rad] / execution time [s] over the attempts "
          "both solved; CPU ms / checks: per planned attempt (an IK goal inside the limits and free; IK-only "
          "outcomes cost the same in both); through pi: success paths turning a continuous joint through ±π")
    print(f"{'planner':11s} {'space':7s} {'success':>8s} {'len both':>9s} {'exec both':>9s} {'CPU ms':>7s} "
          f"{'checks':>7s} {'through pi':>10s}")
    for planner in args.planners.split(","):
        res = {m: [] for m in SPACES}
        cpu = {m: [] for m in SPACES}
        for rep in range(args.reps):
            for i, g in enumerate(ids):
                seed = attempt_seed(spec.settings.seed, planner, "length", "bin", rep, int(g))
                for m in (SPACES if (i + rep) % 2 == 0 else SPACES[::-1]):
                    c = time.process_time()
                    a = P[m].plan(gs.pose(int(g)), planner, "length", seed=seed, start=start)
                    cpu[m].append(time.process_time() - c)
                    res[m].append(a)
        both = [k for k in range(len(res["bounds"])) if all(res[m][k].outcome == "success" for m in SPACES)]
        for m in SPACES:
            A = res[m]
            ok = [a for a in A if a.outcome == "success"]
            planned = [k for k, a in enumerate(A) if a.outcome not in ("no_ik", "goal_in_collision")]
            wrap = sum(1 for a in ok if np.abs(a.path[:, list(cell.continuous)]).max() > np.pi)
            print(f"{planner:11s} {m:7s} {len(ok) / len(A):8.3f} "
                  f"{np.mean([A[k].path_length for k in both]):9.3f} "
                  f"{np.mean([A[k].execution_time for k in both]):9.3f} "
                  f"{1e3 * np.mean([cpu[m][k] for k in planned]):7.1f} "
                  f"{np.mean([A[k].n_checks for k in planned]):7.0f} {wrap:10d}")
        print(f"{planner:11s} both solved {len(both)} of {len(res['bounds'])}; outcomes "
              + ", ".join(f"{m}: " + _counts(res[m]) for m in SPACES), flush=True)
    motion_cost(P, cell)


def _counts(A) -> str:
    from collections import Counter
    return " ".join(f"{k} {v}" for k, v in sorted(Counter(a.outcome for a in A).items()))


def motion_cost(P, cell, n=400, seed=0):
    """CPU per state of OMPL's discrete motion check (si.checkMotion: interpolation + the compiled functor, all
    in C++), the same random motions in both spaces, interleaved in blocks. Only a bounded joint moves (2 rad), so
    both spaces check the same states (one joint: the compound's sum of distances is the Euclidean distance)."""
    rng = np.random.default_rng(seed)
    A = rng.uniform(cell.lower, cell.upper, (n, cell.nq))
    j = next(i for i in cell.planned if i not in cell.continuous)
    B = A.copy()
    B[:, j] = rng.uniform(cell.lower[j], cell.upper[j], n)
    A[:, j] = np.clip(B[:, j] + rng.choice([-2.0, 2.0], n), cell.lower[j], cell.upper[j])
    t = dict.fromkeys(P, 0.0)
    states = dict.fromkeys(P, 0)
    for block in range(4):
        for m in (list(P) if block % 2 == 0 else list(P)[::-1]):
            pp = P[m]
            s1, s2 = pp.si.allocState(), pp.si.allocState()
            calls = pp.compiled.calls if pp.compiled is not None else 0
            c = time.process_time()
            for a, b in zip(A, B):
                pp.joints.write(s1, a)
                pp.joints.write(s2, b)
                pp.si.checkMotion(s1, s2)
            t[m] += time.process_time() - c
            states[m] += (pp.compiled.calls if pp.compiled is not None else 0) - calls
    print(f"# the compiled check alone: {n} random motions of joint {j} (up to 2 rad) x 4 blocks, si.checkMotion "
          f"(OMPL's discrete motion validator: interpolation + the check), CPU per checked state (incl. writing "
          f"the two states from Python)")
    for m in P:
        print(f"{m:7s} {1e6 * t[m] / max(states[m], 1):6.2f} us/state over {states[m]} states")


if __name__ == "__main__":
    main()
