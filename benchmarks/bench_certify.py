"""What certifying every path costs: per attempt, and on the default sweep's wall time (certify on vs off).

    python benchmarks/bench_certify.py [--grasps 60] [--seed 0] [--no-sweep]

Per attempt: a random sample of the default grid's grasps (7 × 10 points × 27 orientations) is planned once with
RRTConnect (2 s, the sweep's settings, certify off, paths kept). On every success path, interleaved, CPU time of
  dense      the old path check: the 5 mm dense re-check + the clearance at the waypoints,
  certify    the certificate with the continuous clearance (planning.certify=true, path_clearance=true),
  collision  the certificate without the clearance (the collision part alone),
and the planning attempt itself (IK + OMPL + simplification) for scale. Then the default sweep (3780 attempts,
2 Ray workers) runs twice in this process, planning.certify=false then true: wall time and outcome counts.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))


def cpu(fn):
    t = time.process_time()
    out = fn()
    return time.process_time() - t, out


def per_attempt(n_grasps: int, seed: int):
    from binpick_core.cell.build import build_cell
    from binpick_core.reachability.grasps import make_grasp_set
    from binpick_core.collision.sweep_bounds import first_collision, min_clearance
    from binpick_core.planning.planner import PathPlanner, PlanSettings
    cell = build_cell()
    pp = PathPlanner(cell, PlanSettings(time_limit=2.0, keep_path=True, certify=False))
    gs = make_grasp_set({"type": "bin", "counts": [7, 10], "height": 0.035}, cell.spec)
    rng = np.random.default_rng(seed)
    rows = []
    for g in rng.choice(len(gs), n_grasps, replace=False):
        t_plan, a = cpu(lambda: pp.plan(gs.pose(int(g)), "RRTConnect", "length", seed=int(g)))
        if a.outcome != "success":
            continue
        Q = a.path
        t_dense, _ = cpu(lambda: (first_collision(Q, pp.checker, pp.radii, 0.005), min_clearance(Q, pp.checker)))
        t_cert, c = cpu(lambda: pp.certifier.certify(Q, clearance=True))
        t_coll, c2 = cpu(lambda: pp.certifier.certify(Q, clearance=False))
        rows.append((t_plan, t_dense, t_cert, t_coll, c.free, c.segments, c.split, c2.distances, c.distances,
                     a.min_clearance, c.min_clearance))
    return np.array(rows, float)


def sweep_run(certify: bool):
    import pyarrow as pa
    import ray

    from tasks.config import load_spec
    from sweep.run import run_sweep
    root = tempfile.mkdtemp(prefix="bench_certify_")
    spec = load_spec([f"output_root={root}", "report=false", f"planning.certify={str(certify).lower()}"])
    t = time.perf_counter()
    run_sweep(spec, progress=False)
    wall = time.perf_counter() - t
    ray.shutdown()
    outcomes, repaired = {}, 0
    for d, _, files in os.walk(os.path.join(spec.root, "shards")):
        for f in files:
            if f.endswith(".arrow"):
                with pa.memory_map(os.path.join(d, f)) as src:
                    tab = pa.ipc.open_file(src).read_all()
                for o in tab["outcome"].to_pylist():
                    outcomes[o] = outcomes.get(o, 0) + 1
                if "repaired" in tab.column_names:
                    repaired += sum(bool(x) for x in tab["repaired"].to_pylist())
    return wall, outcomes, repaired


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grasps", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-sweep", action="store_true", help="per-attempt costs only")
    a = ap.parse_args(argv)
    R = per_attempt(a.grasps, a.seed)
    ms = lambda col: (1e3 * np.mean(R[:, col]), 1e3 * np.median(R[:, col]))  # noqa: E731
    print(f"bench_certify: {len(R)} success paths of {a.grasps} sampled default-grid grasps (RRTConnect, 2 s), "
          f"pid {os.getpid()}")
    print(f"  {'CPU per success path':<44}{'mean':>10}{'median':>10}")
    for name, col in (("planning attempt (IK + OMPL + simplify)", 0), ("dense 5 mm re-check + waypoint clearance", 1),
                      ("certificate + continuous clearance", 2), ("certificate, collision only", 3)):
        m, med = ms(col)
        print(f"  {name:<44}{m:>8.1f} ms{med:>8.1f} ms")
    print(f"  certificate / dense: {np.mean(R[:, 2]) / np.mean(R[:, 1]):.2f} x (mean);  certificate / attempt: "
          f"{100 * np.mean(R[:, 2]) / np.mean(R[:, 0]):.1f} %")
    seg, split = R[:, 5].sum(), R[:, 6].sum()
    print(f"  segments closed from their two waypoints alone: {seg - split:.0f} of {seg:.0f} "
          f"({100 * (seg - split) / seg:.1f} %); GJK queries per path: {np.mean(R[:, 7]):.0f} (collision), "
          f"{np.mean(R[:, 8]):.0f} (with clearance)")
    print(f"  certified free: {int(R[:, 4].sum())} of {len(R)} (these paths passed the dense re-check)")
    below = R[:, 10] < R[:, 9] - 1e-4
    print(f"  continuous min clearance below the waypoints' by > 0.1 mm: {below.sum()} of {len(R)} paths "
          f"(largest gap {1e3 * np.nanmax(R[:, 9] - R[:, 10]):.2f} mm)")
    if a.no_sweep:
        return 0
    print("\n  default sweep (3780 attempts, 2 Ray workers), one after the other in this run:")
    res = {c: sweep_run(c) for c in (False, True)}
    keys = sorted(set(res[False][1]) | set(res[True][1]))
    print(f"  {'':<22}{'certify=false':>16}{'certify=true':>16}")
    print(f"  {'wall time [s]':<22}{res[False][0]:>16.1f}{res[True][0]:>16.1f}   ratio "
          f"{res[True][0] / res[False][0]:.2f} x")
    for k in keys:
        print(f"  {k:<22}{res[False][1].get(k, 0):>16}{res[True][1].get(k, 0):>16}")
    print(f"  {'of which repaired':<22}{res[False][2]:>16}{res[True][2]:>16}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
