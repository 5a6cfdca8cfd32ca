"""The reducer: attempts → saturated path-reachability map (seed Alg. 4, §7.3.5.4, §8.2.1, Eq 8.5).

Per (planner, objective, region, test grasp): ``reachable`` = OR over repetitions, ``success_count``,
``repetitions``, mean metrics over the *successful* repetitions only; coinciding test grasps of overlapping
boxes are merged into the best of them; then log-min-max normalization per (planner, objective, region) across
reachable grasps and ``cost = α·φ3 + β·φ4 + δ·φ5`` (+inf when unreachable). Pure: tables in, table out.

φ4, the planning effort, is OMPL's wall-clock planning time (``phi4: time``, the thesis's) or the number of
collision checks the planner made (``phi4: checks``): the same seed gives the same count on any machine and
load, so the cost column and the ranking are reproducible. Without a ``phi4`` weight it is the time.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from .. import BinpickError
from ..columns import EFFORT, PHI4_MODES, with_field_metadata

KEYS = ["planner", "objective", "region"]
GRASP_COLS = ["point_id", "orientation_id", "ix", "iy", "iz", "box", "x", "y", "z", "qx", "qy", "qz", "qw"]
METRICS = ["path_length", "planning_time", "execution_time", "min_clearance", "waypoints"]
PHI = {"phi3": "path_length", "phi4": "planning_time", "phi5": "execution_time"}
REP_METRICS = ("path_length", "planning_time", EFFORT, "execution_time", "goal")  # kept per successful repetition


def log_minmax(v: np.ndarray) -> np.ndarray:
    """Eq 8.5 on positive values. Non-positive values take the smallest positive one (they are the best); all
    equal (incl. a single value) → 0, since no grasp is worse than another."""
    v = np.asarray(v, float)
    if v.size == 0:
        return v
    pos = v[v > 0]
    floor = pos.min() if pos.size else 1.0
    lv = np.log(np.where(v > 0, v, floor))
    lo, hi = lv.min(), lv.max()
    if hi - lo <= 1e-12 * max(1.0, abs(hi)):
        return np.zeros_like(lv)
    return (lv - lo) / (hi - lo)


def saturate(attempts: pa.Table) -> pa.Table:
    """Alg. 4 + averaging: one row per (planner, objective, region, grasp_id). The rows are put in a fixed order
    and aggregated on one thread, so the means add the repetitions in the same order whatever order the shards
    were read in (a threaded aggregation made two runs with identical shards differ in the last bit)."""
    order = [c for c in KEYS + ["grasp_id", "rep", "seed"] if c in attempts.column_names]
    attempts = attempts.sort_by([(c, "ascending") for c in order])
    t = attempts.append_column("ok", pc.equal(attempts["outcome"], "success"))
    t = t.append_column("ik", pc.greater(t["n_branches"], 0))
    t = t.append_column("ik_free", pc.greater(t["n_valid_branches"], 0))
    g = KEYS + ["grasp_id"]
    base = t.group_by(g, use_threads=False).aggregate([("ok", "sum"), ("ok", "count"), ("ik", "max"), ("ik_free", "max")] +
                                   [(c, "min") for c in GRASP_COLS])
    base = base.rename_columns([{"ok_sum": "success_count", "ok_count": "repetitions", "ik_max": "ik_exists",
                                 "ik_free_max": "ik_collision_free"}.get(n, n.removesuffix("_min"))
                                for n in base.column_names])
    ok = t.filter(t["ok"])
    means = ok.group_by(g, use_threads=False).aggregate([(m, "mean") for m in _metrics(t)])
    means = means.rename_columns([n.removesuffix("_mean") for n in means.column_names])
    return base.join(means, g, join_type="left outer")


def repetition_lists(attempts: pa.Table, sat: pa.Table) -> dict:
    """``rep_<metric>``: per row of ``sat``, the successful repetitions' values in repetition order (None when
    none succeeded); the goal is the IK branch the path ended in. For cost estimates that tell repetitions (and
    the branches they ended in) apart (binpick_core/ranking/estimate.py)."""
    have = [m for m in REP_METRICS if m in attempts.column_names]
    order = [c for c in KEYS + ["grasp_id", "rep", "seed"] if c in attempts.column_names]
    ok = attempts.filter(pc.equal(attempts["outcome"], "success")).sort_by([(c, "ascending") for c in order])
    key = lambda t, i: tuple(c[i] for c in t)  # noqa: E731
    ok_keys = [ok[c].to_pylist() for c in KEYS + ["grasp_id"]]
    vals = {m: ok[m].to_pylist() for m in have}
    lists = {}
    for i in range(ok.num_rows):
        d = lists.setdefault(key(ok_keys, i), {m: [] for m in have})
        for m in have:
            d[m].append(vals[m][i])
    sat_keys = [sat[c].to_pylist() for c in KEYS + ["grasp_id"]]
    out = {}
    for m in have:
        col = np.empty(sat.num_rows, object)
        col[:] = [lists.get(key(sat_keys, i), {}).get(m) for i in range(sat.num_rows)]
        out[f"rep_{m}"] = col
    return out


def _metrics(t) -> list[str]:
    names = t.column_names if hasattr(t, "column_names") else list(t)
    return METRICS + ([EFFORT] if EFFORT in names else [])


def merge_overlaps(cols: dict) -> dict:
    """§7.3.5.4: test grasps at the same position and orientation (boxes sharing a face) → keep the best
    (most successes, then the lower grasp id), remembering how many coincided."""
    key = np.stack([np.round(cols["x"], 6), np.round(cols["y"], 6), np.round(cols["z"], 6)], 1)
    n = len(cols["grasp_id"])
    group_key = [tuple(r) for r in zip(*(cols[k] for k in KEYS))]
    ids = {}
    gid = np.empty(n, int)
    for i in range(n):
        gid[i] = ids.setdefault((group_key[i], *key[i], int(cols["orientation_id"][i])), len(ids))
    order = np.lexsort((cols["grasp_id"], -np.asarray(cols["success_count"], np.int64), gid))
    first = np.ones(n, bool)
    first[1:] = gid[order][1:] != gid[order][:-1]
    keep = order[first]
    dup = np.bincount(gid, minlength=len(ids))[gid[keep]]
    out = {k: np.asarray(v)[keep] for k, v in cols.items()}
    out["duplicates"] = dup
    return out


def normalize_and_cost(cols: dict, weights: dict) -> dict:
    n = len(cols["grasp_id"])
    reach = np.asarray(cols["success_count"]) > 0
    for phi in PHI:
        cols[phi] = np.full(n, np.nan)
    groups = {}
    for i, k in enumerate(zip(*(cols[k] for k in KEYS))):
        groups.setdefault(k, []).append(i)
    mode = weights.get("phi4", "time")
    if mode not in PHI4_MODES:
        raise BinpickError(f"weights.phi4: give one of {sorted(PHI4_MODES)}, got {mode!r}")
    source = dict(PHI, phi4=PHI4_MODES[mode])
    if source["phi4"] not in cols:
        raise BinpickError(f"weights.phi4={mode}: the attempts have no {source['phi4']} column")
    for idx in groups.values():
        idx = np.asarray(idx)
        r = idx[reach[idx]]
        for phi, m in source.items():
            cols[phi][r] = log_minmax(np.asarray(cols[m], float)[r])
    a, b, d = (float(weights.get(k, 1.0)) for k in ("alpha", "beta", "delta"))
    cost = a * cols["phi3"] + b * cols["phi4"] + d * cols["phi5"]
    cols["cost"] = np.where(reach, cost, np.inf)
    cols["reachable"] = reach
    return cols


MAP_ORDER = KEYS + ["grasp_id"] + GRASP_COLS + ["reachable", "success_count", "repetitions", "duplicates",
                                               "ik_exists", "ik_collision_free"] + METRICS + list(PHI) + ["cost"]


def build_map(attempts: pa.Table, weights: dict) -> pa.Table:
    sat = saturate(attempts)
    cols = {c: sat[c].to_numpy(zero_copy_only=False) for c in sat.column_names}
    for c in ("success_count", "repetitions"):
        cols[c] = cols[c].astype(np.int64)
    for m in _metrics(sat):
        cols[m] = pc.fill_null(sat[m].cast(pa.float64()), np.nan).to_numpy(zero_copy_only=False)
    reps = repetition_lists(attempts, sat)
    cols = normalize_and_cost(merge_overlaps({**cols, **reps}), weights)
    order = np.lexsort((cols["grasp_id"], cols["region"], cols["objective"], cols["planner"]))
    names = MAP_ORDER + ([EFFORT] if EFFORT in cols else [])
    types = {"rep_goal": pa.list_(pa.list_(pa.float64())), f"rep_{EFFORT}": pa.list_(pa.int64())}
    out = {c: np.asarray(cols[c])[order] for c in names}
    out.update({c: pa.array(list(cols[c][order]), type=types.get(c, pa.list_(pa.float64()))) for c in reps})
    return with_field_metadata(pa.table(out))
