"""The exact filter's compiled kernel against an earlier commit's, on the states the planners really check.

    python benchmarks/bench_kernel.py [--base COMMIT] [--grasps N]

The states are recorded from the attempts of ``--grasps`` bin grasps × the 12 planner × objective pairs (every
state ``FilteredChecker.in_collision`` is asked for), plus as many uniform random states. The base commit's
``filter_kernels.py`` is loaded from git into a temporary module and run on the current packing (the layout it reads
is unchanged), both in one numba loop over all states (no Python per state), best of 5, interleaved. Same = the
same flagged pairs (in order) and unknown cells at every state.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from numba import njit

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_filter import PAIRS  # noqa: E402
from bench_thesis_bin import sample_grasps  # noqa: E402
from binpick_core.collision import kernels as filter_kernels  # noqa: E402
from binpick_core.collision.exact_filter import FilteredChecker, prepare  # noqa: E402
from binpick_core.planning.planner import PathPlanner  # noqa: E402


def load_kernel(commit: str, folder: str):
    for rel in ("binpick_core/collision/kernels.py", "binpick_core/filter_kernels.py"):  # (before the wings)
        got = subprocess.run(["git", "-C", str(ROOT), "show", f"{commit}:{rel}"], capture_output=True, text=True)
        if got.returncode == 0:
            break
    got.check_returncode()
    src = got.stdout
    path = Path(folder) / f"kernel_{commit}.py"
    path.write_text(src.replace("cache=True", "cache=False"))
    spec = importlib.util.spec_from_file_location(path.stem, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def looped(kernel):
    @njit
    def run(Q, F, LF, I, LI, S, LS, SI, LSI, tables, out):
        for i in range(Q.shape[0]):
            nf, nu = kernel.check_packed(Q[i], F, LF, I, LI, S, LS, SI, LSI, tables, True)
            h = nu
            for k in range(nf):
                h = h * 1000003 + SI[LSI[1] + k] + 1
            out[i] = h
    return run


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default="024ba0d")
    ap.add_argument("--grasps", type=int, default=8)
    args = ap.parse_args()
    cell, gs, ids = sample_grasps(args.grasps, 1)
    prepare(cell, 10 ** 9)
    pp = PathPlanner(cell)
    ck = pp.checker
    recorded = []
    check = FilteredChecker.in_collision

    def recording(self, q):
        recorded.append(np.array(q, float))
        return check(self, q)
    FilteredChecker.in_collision = recording
    for pair in PAIRS.split(","):
        planner, objective = pair.split(":")
        for g in ids:
            pp.plan(gs.pose(int(g)), planner, objective, seed=int(g))
    FilteredChecker.in_collision = check
    sets = {"planner states": np.array(recorded),
            "uniform states": np.random.default_rng(2).uniform(cell.lower, cell.upper, (len(recorded), cell.nq))}
    args_k = (ck._F, ck._LF, ck._I, ck._LI, ck._S, ck._LS, ck._SI, ck._LSI, ck.certs.kernel)
    with tempfile.TemporaryDirectory() as tmp:
        runs = {args.base: looped(load_kernel(args.base, tmp)), "now": looped(filter_kernels)}
        print(f"# kernel of {args.base} vs now, µs per state (best of 5, one numba loop; {args.grasps} grasps x 12 "
              f"pairs recorded)")
        for name, Q in sets.items():
            Q = np.ascontiguousarray(Q)
            out = {k: np.zeros(len(Q), np.int64) for k in runs}
            best = dict.fromkeys(runs, np.inf)
            for k, run in runs.items():
                run(Q[:2], *args_k, out[k])
            for _ in range(5):
                for k, run in runs.items():
                    t = time.perf_counter()
                    run(Q, *args_k, out[k])
                    best[k] = min(best[k], time.perf_counter() - t)
            a, b = (best[k] / len(Q) * 1e6 for k in runs)
            print(f"{name:15s} {len(Q):7d} states: {args.base} {a:.2f}, now {b:.2f} ({a / b:.2f}x); same flags at "
                  f"every state: {np.array_equal(*out.values())}")


if __name__ == "__main__":
    main()
