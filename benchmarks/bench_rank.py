"""Re-ranking speed: 400 detector grasps against a 7560-grasp map (target ≤ 5 ms), and the thesis-style scan.

    python benchmarks/bench_rank.py [--grasps 400] [--repeat 200] [--seed 0]

The map is synthetic and built in memory with the map.parquet schema: the thesis's bin grid (14 × 20 points ×
27 orientations = 7560 test grasps, the default cell's bin), random reachability (70%) and random φ3–φ5. The grasps
are the synthetic detector's 4 × 100 for scene ``--seed`` (``--grasps`` other than 400: random poses in the bin).

Measured, one process, one core:
  index   ``Ranker(map).rank(grasps)``: frame completion from (d, v), k-d tree match (φ1, then φ2 over the
          matched point's 27 orientations), cost, trust flags, the per-quadrant sort. Default (thesis) settings,
          and the §9.2 joint match (χ = ψ = 1).
  scan    the thesis's Algorithm 7 as a loop over the grasps, each computing φ1 and φ2 (Eq 8.7, 8.8) against all
          7560 test grasps (vectorised numpy per grasp, so a generous baseline: the thesis's per-pair matrix
          logarithm would be far slower), then the same cost and sort.
  build   loading the map table into the index (once per map).
Both give the same matches (checked). Times: median wall and median CPU time of the process; PASS/MISS on CPU
time so that other jobs on a shared machine do not decide it.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TARGET_MS = 5.0


def synthetic_map(seed: int = 0):
    import pyarrow as pa

    from binpick_core.reachability.grasps import make_grasp_set
    from binpick_core.reachability.map import matrix_to_quat
    gs = make_grasp_set({"type": "bin", "counts": [14, 20], "height": 0.035})
    n = len(gs)
    rng = np.random.default_rng(seed)
    pid, oid = gs.split(np.arange(n))
    xyz, idx = gs.points.xyz[pid], gs.points.index[pid]
    q = matrix_to_quat(gs.rotations[oid])
    reach = rng.uniform(size=n) < 0.7
    phi = np.where(reach[:, None], rng.uniform(0, 1, (n, 3)), np.nan)
    nan = np.full(n, np.nan)
    cols = {"planner": ["RRTConnect"] * n, "objective": ["length"] * n, "region": ["bin"] * n,
            "grasp_id": np.arange(n), "point_id": pid, "orientation_id": oid, "ix": idx[:, 0], "iy": idx[:, 1],
            "iz": idx[:, 2], "box": np.zeros(n, np.int64), "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
            "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3], "reachable": reach,
            "success_count": reach.astype(np.int64) * 2, "repetitions": np.full(n, 2), "duplicates": np.ones(n, np.int64),
            "ik_exists": np.ones(n, bool), "ik_collision_free": reach, "path_length": nan, "planning_time": nan,
            "execution_time": nan, "min_clearance": nan, "waypoints": nan,
            "phi3": phi[:, 0], "phi4": phi[:, 1], "phi5": phi[:, 2], "cost": np.where(reach, phi.sum(1), np.inf)}
    return pa.table(cols)


def timeit(fn, repeat):
    wall, cpu = [], []
    fn()  # warm-up
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w0), cpu.append(time.process_time() - c0)
    return float(np.median(wall)) * 1e3, float(np.median(cpu)) * 1e3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grasps", type=int, default=400)
    ap.add_argument("--repeat", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)

    from binpick_core.cell.build import BinSpec
    from binpick_core.ranking.detector import detect, make_scene
    from binpick_core.reachability.map import ReachabilityMap, match_scan
    from binpick_core.ranking.ranker import Grasps, Ranker

    table = synthetic_map(a.seed)
    b_ms, _ = timeit(lambda: ReachabilityMap.from_table(table), 5)
    rmap = ReachabilityMap.from_table(table)
    if a.grasps == 400:
        g = detect(make_scene(a.seed))
    else:
        rng = np.random.default_rng(a.seed)
        c = np.asarray(BinSpec().center)
        d = c + np.column_stack([rng.uniform(-0.12, 0.12, a.grasps), rng.uniform(-0.17, 0.17, a.grasps),
                                 rng.uniform(0.0, 0.07, a.grasps)])
        g = Grasps.from_arrays(d, np.column_stack([rng.normal(0, 0.3, (a.grasps, 2)), np.ones(a.grasps)]),
                               quadrant=None).with_quadrants(BinSpec())
    ranker = Ranker(rmap)
    joint = Ranker(rmap, chi=1.0, psi=1.0)

    def scan_rank():
        T = g.poses()
        m = match_scan(rmap, T[:, :3, 3], T[:, :3, :3])
        phi = rmap.phi[m.row]
        cost = np.where(rmap.reachable[m.row], phi.sum(1), np.inf)
        q = np.array([["NW", "NE", "SW", "SE"].index(x) for x in g.quadrant])
        return np.lexsort((np.arange(len(g)), g.rank, np.where(np.isfinite(cost), cost, 0), ~np.isfinite(cost), q))

    T = g.poses()
    same = np.array_equal(ranker.score(g).grasp_id, match_scan(rmap, T[:, :3, 3], T[:, :3, :3]).grasp_id)
    same_order = np.array_equal(Ranker(rmap, untrusted="keep").rank(g).order, scan_rank())
    i_ms, i_cpu = timeit(lambda: ranker.rank(g), a.repeat)
    s_ms, s_cpu = timeit(lambda: ranker.score(g), a.repeat)
    j_ms, j_cpu = timeit(lambda: joint.rank(g), a.repeat)
    k_ms, k_cpu = timeit(scan_rank, max(3, a.repeat // 40))

    print(f"bench_rank: {len(g)} grasps vs a {len(rmap)}-grasp map ({rmap.n_points} points × "
          f"{len(rmap) // rmap.n_points} orientations), pid {os.getpid()}, numpy {np.__version__}")
    print(f"  build    index from the table            {b_ms:8.2f} ms wall (once per map)")
    print(f"  index    rank (thesis match, default)    {i_ms:8.3f} ms wall  {i_cpu:8.3f} ms CPU   "
          f"{'PASS' if i_cpu <= TARGET_MS else 'MISS'} (target ≤ {TARGET_MS:g} ms)")
    print(f"           of which matching + cost        {s_ms:8.3f} ms wall  {s_cpu:8.3f} ms CPU")
    print(f"  index    rank (joint match, χ = ψ = 1)   {j_ms:8.3f} ms wall  {j_cpu:8.3f} ms CPU   "
          f"{'PASS' if j_cpu <= TARGET_MS else 'MISS'}")
    print(f"  scan     thesis-style, all test grasps   {k_ms:8.2f} ms wall  {k_cpu:8.2f} ms CPU")
    print(f"  ratio    scan / index                    {k_ms / i_ms:8.1f} × wall {k_cpu / max(i_cpu, 1e-9):8.1f} × CPU")
    print(f"  same matches as the scan: {same}; same order: {same_order}")
    return 0 if same and same_order else 1


if __name__ == "__main__":
    sys.exit(main())
