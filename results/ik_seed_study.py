"""Table 7.1: how the IK solver's seed changes reachability (seed §7.2, the specialization project).

The thesis asked MoveIt's numeric IK solver for one solution per test grasp, seeded either with the joint
angles of the scan configuration or with "the output joint values from the first grasp that gave a
solution", then planned to that one solution. Seeding near the solution found more IK solutions (59.7 → 64.8 %)
and far more paths (6.4 → 27.0 %), because the seed picks *which* of the arm's IK branches comes back.

Here, over a region's test grasps (in grasp-id order):

* ``scan``: damped least squares (``IKSolver.numeric``) from the scan configuration;
* ``first``: from the first solution found (the first grasp, in id order, solved from the scan seed); the
  scan configuration until one is found;
* ``previous``: from the previous grasp's solution (the last one found; chained like a picking loop);
* ``analytic``: every closed-form branch (``IKSolver.solve``), as our sweeps do.

A numeric solution is shifted by multiples of 2π into the joint limits (nearest to its seed) or counts as no
solution. Per method: ``ik_pct`` (a solution inside the joint limits, collisions ignored: the thesis's IK),
``ik_free_pct`` (collision-free solution: the collision-filtered number) and, with ``planner`` given,
``path_pct`` (a path from the scan configuration to that solution — to any collision-free branch for
``analytic`` — found within ``time_limit``; the thesis's "IK + Path").
"""

from __future__ import annotations

import os

import numpy as np

from binpick_core import BinpickError
from results.thesis import Artifact

METHODS = {"scan": "scan config. as seed", "first": "first solution as seed",
           "previous": "previous solution as seed", "analytic": "all analytic branches"}


def _numeric(ik, T_tip, seed, lower, upper):
    from binpick_core.planning.ik import wrap_into_limits
    q = ik.numeric(T_tip, seed)
    if q is None:
        return None
    w, _ = wrap_into_limits(q, lower, upper, np.asarray(seed, float))
    return w[0] if len(w) else None


def ik_seed_study(cell, grasp_set, scan=None, grasp_ids=None, methods=tuple(METHODS), planner=None,
                  objective: str = "length", time_limit: float = 1.0, seed: int = 0) -> Artifact:
    """Run the study on ``grasp_set`` (a ``binpick_core.reachability.grasps.GraspSet``; ``grasp_ids`` a subset, in order).
    Returns an Artifact with one row per method, the markdown of Table 7.1 and per-grasp results in ``data``."""
    from binpick_core.planning.planner import PathPlanner, PlanSettings
    pp = PathPlanner(cell, PlanSettings(time_limit=float(time_limit)))
    ik, checker = pp.ik, pp.checker
    q_scan = cell.scan(scan)
    tcp_inv = cell.tcp.inverse().homogeneous
    ids = list(range(len(grasp_set))) if grasp_ids is None else [int(g) for g in grasp_ids]
    lower, upper = cell.lower, cell.upper
    per = {m: {"ik": [], "free": [], "path": []} for m in methods}
    first_seed, prev_seed = None, None
    for g in ids:
        T = grasp_set.pose(g)
        T_tip = T @ tcp_inv
        for m in methods:
            if m == "analytic":
                r = ik.solve(T, ref=q_scan)
                sol_ok, goals = bool(r.branches), list(r.valid)
            else:
                s = q_scan if m == "scan" else (first_seed if m == "first" else prev_seed)
                q = _numeric(ik, T_tip, q_scan if s is None else s, lower, upper)
                sol_ok = q is not None
                goals = [q] if sol_ok and not checker.in_collision(q) else []
                if sol_ok and m == "scan" and first_seed is None:
                    first_seed = q
                if sol_ok and m == "previous":
                    prev_seed = q
            per[m]["ik"].append(sol_ok)
            per[m]["free"].append(bool(goals))
            if planner is not None:
                ok = False
                if goals:
                    a = pp.plan_to_configurations(goals, planner, objective, seed=seed * 1000003 + g, start=q_scan)
                    ok = a.outcome == "success"
                per[m]["path"].append(ok)
        if "first" in methods and "scan" not in methods and first_seed is None:
            q = _numeric(ik, T_tip, q_scan, lower, upper)
            first_seed = q
    rows = []
    for m in methods:
        r = {"method": m, "description": METHODS[m], "grasps": len(ids),
             "ik_pct": float(100 * np.mean(per[m]["ik"])) if ids else float("nan"),
             "ik_free_pct": float(100 * np.mean(per[m]["free"])) if ids else float("nan")}
        if planner is not None:
            r["path_pct"] = float(100 * np.mean(per[m]["path"])) if ids else float("nan")
        rows.append(r)
    by = {r["method"]: r for r in rows}
    measures = [("ik_pct", "IK (joint limits, no collision check)"), ("ik_free_pct", "IK, collision-free")]
    if planner is not None:
        measures.append(("path_pct", f"IK + Path ({planner}, {time_limit:g} s)"))
    diff = "scan" in by and "first" in by
    head = [""] + [METHODS[m] for m in methods] + (["difference (first − scan)"] if diff else [])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for k, label in measures:
        vals = [f"{by[m][k]:.2f} %" for m in methods]
        if diff:
            vals.append(f"{by['first'][k] - by['scan'][k]:+.2f} %")
        lines.append(f"| {label} | " + " | ".join(vals) + " |")
    return Artifact(title="Table 7.1: IK seed study", rows=rows, markdown="\n".join(lines),
                    caption=f"{len(ids)} test grasps. Numeric IK returns one solution per seed; the analytic solver "
                            f"returns every branch (what the sweeps use).",
                    data={"per_grasp": {m: {k: list(map(bool, v)) for k, v in d.items()} for m, d in per.items()},
                          "grasp_ids": ids, "first_seed": None if first_seed is None else list(map(float, first_seed))})


def ik_seed_study_for_sweep(root_or_record, region: str | None = None, max_grasps: int | None = None,
                            **kw) -> Artifact:
    """The study on a sweep's region (``root_or_record``: a sweep folder with config.json, or its
    ``tasks.spec.SweepRecord``); ``max_grasps`` takes every k-th test grasp so that at most that many are used."""
    from binpick_core.cell.build import build_cell
    from tasks.spec import SweepRecord
    record = root_or_record
    if not isinstance(record, SweepRecord):
        record = SweepRecord.read(os.fspath(record))
        if record is None:
            raise BinpickError(f"root: {root_or_record} has no config.json; give a sweep folder")
    region = region or record.settings.sweep.regions[0]
    cell = build_cell(record.cell)
    gs = record.spec.grasp_set(region)
    ids = np.arange(len(gs))
    if max_grasps and len(ids) > max_grasps:
        ids = ids[:: int(np.ceil(len(ids) / max_grasps))]
    art = ik_seed_study(cell, gs, scan=record.settings.scan, grasp_ids=ids, **kw)
    art.caption = f"Region {region}: " + art.caption
    art.data["region"] = region
    return art
