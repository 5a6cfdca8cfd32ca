"""Where a finished sweep's time went, from its own shards: per planner × objective, the attempts' recorded times.

    python benchmarks/where_time_goes.py OUTPUT_DIR [OUTPUT_DIR ...]

Each attempt records ``attempt_time`` (all of it, on its worker), ``planning_time`` and ``simplify_time`` (OMPL's
solve and simplification as OMPL measured them, including a repair's second solve); the rest is IK and the goal
check, the path certificate (with the continuous clearance) and a repair's re-simplification. Wall-clock times of
the workers, so they include the machine's load. Several directories are printed side by side (sums in s).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pyarrow.dataset as ds

COLUMNS = ["planner", "objective", "outcome", "attempt_time", "planning_time", "simplify_time", "repaired"]


def load(out: Path) -> dict:
    t = ds.dataset(out / "shards", format="ipc", partitioning="hive").to_table(columns=COLUMNS)
    d = {c: t[c].to_numpy(zero_copy_only=False) for c in COLUMNS}
    for c in ("planning_time", "simplify_time"):
        d[c] = np.nan_to_num(d[c].astype(float))
    d["other"] = d["attempt_time"] - d["planning_time"] - d["simplify_time"]
    d["run"] = json.loads((out / "run.json").read_text())
    return d


def report(out: Path) -> None:
    d = load(out)
    run, at = d["run"], d["attempt_time"]
    print(f"# {out}: {len(at)} attempts, wall {run['total_wall_time_s']:.1f} s (run.json), attempts' time "
          f"{at.sum():.1f} s on the workers")
    print(f"{'pair':22s} {'attempts':>8s} {'success':>7s} {'repaired':>8s} {'time':>8s} {'plan':>7s} {'simplify':>8s} "
          f"{'other':>7s} {'repaired':>8s}")
    for p in sorted(set(d["planner"])):
        for o in sorted(set(d["objective"])):
            m = (d["planner"] == p) & (d["objective"] == o)
            r = m & d["repaired"]
            print(f"{p + ':' + o:22s} {m.sum():8d} {(m & (d['outcome'] == 'success')).sum():7d} {r.sum():8d} "
                  f"{at[m].sum():8.1f} {d['planning_time'][m].sum():7.1f} {d['simplify_time'][m].sum():8.1f} "
                  f"{d['other'][m].sum():7.1f} {at[r].sum():8.1f}")
    tot = at.sum()
    r = d["repaired"]
    print(f"{'all':22s} {len(at):8d} {(d['outcome'] == 'success').sum():7d} {r.sum():8d} {tot:8.1f} "
          f"{d['planning_time'].sum():7.1f} {d['simplify_time'].sum():8.1f} {d['other'].sum():7.1f} {at[r].sum():8.1f}")
    print(f"shares: planning {d['planning_time'].sum() / tot:.1%}, simplification {d['simplify_time'].sum() / tot:.1%},"
          f" other (IK, goal check, certificate, re-simplification) {d['other'].sum() / tot:.1%}; repaired attempts "
          f"{r.mean():.1%} of all, {at[r].sum() / tot:.1%} of the time")
    for p in sorted(set(d["planner"])):
        print(f"  {p}: {at[d['planner'] == p].sum() / tot:.1%} of the time")
    print()


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        report(Path(arg))
