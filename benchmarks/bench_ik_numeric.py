"""Completeness of the numeric IK (used for non-UR planning groups), measured against the analytic UR5 solver.

    python benchmarks/bench_ik_numeric.py [--poses N] [--seed K]

On N random TCP poses (FK of configurations uniform in the UR5's ±π limits, thesis cell) the analytic solver
(ur-analytic-ik) gives every branch inside the limits (up to 8). The numeric solver (damped least squares from the
start configuration plus S seeded random restarts, ``robot.ik_seeds``) is run with S = 8, 16, 32, 64; the table
gives the share of the analytic branches it recovers (same branch: max joint difference < 1e-6 rad after wrapping
into the limits) and its time per pose (one process, one core).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from binpick_core.cell.build import build_cell  # noqa: E402
from binpick_core.planning.ik import IKSolver, wrap_into_limits  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--poses", type=int, default=50)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    cell = build_cell()
    analytic, numeric = IKSolver(cell), IKSolver(cell, method="numeric")
    rng = np.random.default_rng(args.seed)
    poses = [cell.tcp_pose(rng.uniform(cell.lower, cell.upper)) for _ in range(args.poses)]
    branches = [analytic.solve(T, check_collision=False).branches for T in poses]
    total = sum(map(len, branches))
    print(f"numeric IK vs analytic on the UR5 (thesis cell): {args.poses} poses, {total} analytic branches")
    print(f"{'restarts':>8} {'recovered':>12} {'share':>8} {'ms/pose':>8}")
    for seeds in (8, 16, 32, 64):
        found, t = 0, 0.0
        for T, A in zip(poses, branches):
            t0 = time.process_time()
            T_tip = T @ numeric._tcp_inv.homogeneous
            N = numeric.numeric_all(T_tip, cell.scan(), restarts=seeds)
            t += time.process_time() - t0
            Wn = wrap_into_limits(np.array(N), cell.lower, cell.upper, cell.scan())[0] if N else np.zeros((0, 6))
            found += sum(any(np.abs(a - n).max() < 1e-6 for n in Wn) for a in A)
        print(f"{seeds:>8} {found:>5}/{total:<6} {100 * found / total:>7.1f}% {1000 * t / len(poses):>8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
