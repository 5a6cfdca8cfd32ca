"""How well a map predicts held-out grasp poses: reachability (map-only vs map + goal check) and cost.

    python -m results.validate --map outputs/<id>/map.parquet [--n 1000] [--time-limit 5] [--workers 2]
           [--truth-plans K] [--seed 0] [--out validation.json] [--fresh] [--planner P --objective O --region R]

Held-out poses: positions uniform in the mapped region (the bin's test-grasp grid cells, at the grid's height),
approach directions uniform over the solid angle of the map's tilt cone (``orientations.tilt_deg``), spin uniform.
Ground truth: each pose planned **twice**, with two independent seeds, with the map's planner and objective, the
sweep's planning settings and a generous ``--time-limit`` (whatever the map's sweep used). Reachable = any of
``--truth-plans`` K independent plans succeeded with a certified path (default 1: the first plan's outcome; plans
2..K, with seeds of their own, only where the goal is free and the plans before failed: one plan within a budget
can miss a path that exists). The plans are cached next to the output (``--fresh``: replan).

Reachability: ``map-only`` (the matched test grasp's reachability, :class:`Ranker` with ``goal_check='off'``),
``goal check only`` (the pose's own IK branches collision-checked) and ``map + goal check`` (the default Ranker:
a free goal is unreachable where the map's labelled goal configurations nearest its free branches were mostly not
reached, ``RankSettings.verdict``; also with ``verdict='kernel'``, the free-goal test grasps around the pose):
accuracy, precision, recall, the confusion matrix, overall and by the distance φ1 to the matched test grasp,
accuracies with 95% Wilson intervals, and the gain of map + goal check over the goal check alone with a 95%
paired bootstrap interval over poses; the ceiling of any verdict is the second plan's outcome as the verdict on
the truth (planning within a budget is partly luck; with K > 1 the second plan is not one of the truth's).

Cost: the planned cost at a pose is J = α·φ3 + β·φ4 + δ·φ5 of the plan's path length, planning effort and
execution time on the map's own scale (``ReachabilityMap.phi_of``). On the poses both plans reached, each cost
estimate (``RankSettings.estimate``) is compared with the first plan's J: Spearman ρ and the pairwise
concordance, with 95% bootstrap intervals over poses; the **test–retest ceiling** is the same agreement between
the two plans themselves (no estimate from a map can order one plan's cost better than a second plan at the
same pose does, on average). Reachable poses the estimate gives no finite cost are counted.
Printed and written (JSON). Bad input: one line, exit 2.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
import time
from dataclasses import replace

import numpy as np

from binpick_core import BinpickError
from binpick_core.log import note
from binpick_core.typed import to_dict
from results.cli import run_checked
from tasks.spec import SweepRecord

PHI1_BINS = ((0.0, 0.01), (0.01, 0.02), (0.02, math.inf))  # m


def held_out_poses(rmap, n: int, seed: int) -> np.ndarray:
    """n TCP poses (base frame) uniform in the map's region and tilt cone (see the module doc)."""
    from results.evaluate import random_bin_poses
    b = rmap.bin_spec()
    if b is None or not rmap.has_region:
        raise BinpickError("--map: validation needs a bin map written by the sweep (a region and its config)")
    reg = rmap.region_spec()  # (a bin map: bin_spec above found its region)
    tilt, h = reg.orientations.tilt_deg, reg.height
    out, k = [], 0
    while sum(len(t) for t in out) < n:  # draw in the inner bin at the grid's height, keep the region's cells
        T = random_bin_poses(b, 4 * n, seed + k, height=(h, h), tilt_deg=tilt)
        out.append(T[rmap.inside(T[:, :3, 3])])
        k += 1
    return np.concatenate(out)[:n]


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m results.validate", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--map", required=True, help="map.parquet (or its sweep folder)")
    p.add_argument("--planner"), p.add_argument("--objective"), p.add_argument("--region")
    p.add_argument("--n", type=int, default=1000, help="held-out poses (default 1000)")
    p.add_argument("--time-limit", type=float, default=5.0, help="s per planning attempt (default 5)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--truth-plans", type=int, default=1,
                   help="K: a pose is reachable if any of K independent plans succeeds (default 1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="JSON output (default: <map folder>/validation_<n>.json)")
    p.add_argument("--fresh", action="store_true", help="replan instead of reusing the cached plans")
    return p


def plan_poses(rmap, spec, T, seeds: dict, workers: int) -> dict:
    """{name: one plan per pose with seeds[name][i], in pose order}: every set on one pool of ``workers`` Ray
    actors (their start, building the cell and its filter, is paid once)."""
    from results.evaluate import PlanPool
    tasks = [(name, i) for name in seeds for i in range(len(T))]
    chunks = [[(j, T[i], seeds[name][i]) for j, (name, i) in enumerate(tasks[k:k + 10], k)]
              for k in range(0, len(tasks), 10)]
    t0, recs = time.time(), [None] * len(tasks)
    pool = PlanPool(spec, rmap.planner, rmap.objective, workers)
    try:
        for k, batch in enumerate(pool.imap_unordered("plan_batch", chunks)):
            for j, r in batch:
                recs[j] = r
            if (k + 1) % 10 == 0:
                note(f"  {sum(r is not None for r in recs)}/{len(tasks)} plans, {time.time() - t0:.0f} s")
    finally:
        pool.close()
    return {name: recs[k * len(T):(k + 1) * len(T)] for k, name in enumerate(seeds)}


PLAN_FAILURES = ("not_found", "path_invalid", "error")  # outcomes another seed may turn into a success


def robust_truth(rmap, spec, T, recs, args, key: str, folder: str) -> tuple[np.ndarray, int]:
    """(reachable per pose, poses rescued): the first plan's success, or (``--truth-plans`` K > 1) any of K
    independent plans'. Plan j (seeds ``(seed, "held-out", i, "truth", j)``) is made only at the poses whose
    plans so far failed in planning (a goal outcome, ``no_ik`` or ``goal_in_collision``, is the same for every
    seed); each round is cached with the poses it planned."""
    from results.evaluate import cached_json, derived_seed
    ok = np.array([r["outcome"] == "success" for r in recs])
    failed = np.array([r["outcome"] in PLAN_FAILURES for r in recs])
    first = ok.copy()
    for j in range(2, args.truth_plans + 1):
        need = np.flatnonzero(failed & ~ok)
        if not len(need):
            break
        seeds = {"truth": [derived_seed(args.seed, "held-out", int(i), "truth", j) for i in need]}
        path = os.path.join(folder, f"validation_plans_{key}_truth{j}.json")
        plan_round = lambda: {"poses": need.tolist(), **plan_poses(rmap, spec, T[need], seeds, args.workers)}  # noqa: E731,B023
        got = cached_json(path, plan_round, args.fresh, f"truth plans, round {j}")
        if got.get("poses") != need.tolist():  # cached for other poses (the rounds before were replanned)
            got = cached_json(path, plan_round, True, f"truth plans, round {j}")
        ok[need] |= np.array([r["outcome"] == "success" for r in got["truth"]])
    return ok, int((ok & ~first).sum())


def planned_cost(rmap, recs) -> np.ndarray:
    """J of each plan on the map's scale (+inf when it failed)."""
    g = lambda k: np.array([np.nan if r[k] is None else r[k] for r in recs], float)  # noqa: E731
    ok = np.array([r["outcome"] == "success" for r in recs])
    phi = rmap.phi_of(g("path_length"), g(rmap.phi4_source()), g("execution_time"))
    w = rmap.weights
    J = w["alpha"] * phi[:, 0] + w["beta"] * phi[:, 1] + w["delta"] * phi[:, 2]
    return np.where(ok, J, np.inf)


def run(args) -> dict:
    from binpick_core import checked_number
    from binpick_core.reachability.map import load_map
    from binpick_core.ranking.ranker import ESTIMATES, Ranker
    from results.evaluate import binary_metrics, cached_json, derived_seed
    from results.evaluation_stats import proportion_ci, rank_agreement
    from tasks.provenance import planning_code_hash

    checked_number(args.n, "--n", integer=True, minimum=1)
    checked_number(args.time_limit, "--time-limit", above=0)
    checked_number(args.workers, "--workers", integer=True, minimum=1)
    checked_number(args.truth_plans, "--truth-plans", integer=True, minimum=1)
    rmap = load_map(args.map, args.planner, args.objective, args.region)
    record = SweepRecord.of_map(rmap)
    if record is None:
        raise BinpickError("--map: no config metadata; validation needs a map written by the sweep")
    T = held_out_poses(rmap, args.n, derived_seed(args.seed, "held-out"))
    s = record.settings
    planning = replace(s.planning, time_limit=args.time_limit, certify=True)  # ground truth: certified paths only
    spec = replace(record.spec, planning=planning, settings=replace(
        s, planning=planning, sweep=replace(s.sweep, time_limit=args.time_limit)))
    seeds = {"test": [derived_seed(args.seed, "held-out", i) for i in range(len(T))],
             "retest": [derived_seed(args.seed, "held-out", i, "retest") for i in range(len(T))]}
    out = args.out or os.path.join(os.path.dirname(os.path.abspath(
        args.map if args.map.endswith(".parquet") else os.path.join(args.map, "map.parquet"))),
        f"validation_{len(T)}.json")
    key = hashlib.sha256(json.dumps([record.cell.to_dict(), to_dict(planning), to_dict(spec.settings.sweep),
                                     rmap.planner,
                                     rmap.objective, args.seed, args.n, planning_code_hash()],
                                    sort_keys=True, default=str).encode()).hexdigest()[:12]
    t0 = time.time()
    plans = cached_json(os.path.join(os.path.dirname(out), f"validation_plans_{key}.json"),
                        lambda: plan_poses(rmap, spec, T, seeds, args.workers),
                        args.fresh, "held-out plans")
    recs = plans["test"]
    truth, rescued = robust_truth(rmap, spec, T, recs, args, key, os.path.dirname(out))
    with_goal = Ranker(rmap)
    if with_goal.goal_check is None:
        raise BinpickError("--map: the map's config has no cell; the goal check cannot be built")
    t1 = time.perf_counter()
    s_goal = with_goal.score_poses(T)
    t_goal = time.perf_counter() - t1
    s_map = Ranker(rmap, goal_check="off").score_poses(T)
    res = {"map": os.path.abspath(args.map), "planner": rmap.planner, "objective": rmap.objective,
           "n": len(T), "time_limit": args.time_limit, "seed": args.seed, "plans_key": key,
           "plan_wall_s": time.time() - t0, "plans": {k: len(v) for k, v in plans.items()},
           "outcomes": {o: int(sum(r["outcome"] == o for r in recs)) for o in sorted({r["outcome"] for r in recs})},
           "goal_check_ms_per_pose": 1e3 * t_goal / len(T),
           "truth": {"plans": args.truth_plans, "reachable": int(truth.sum()), "rescued": rescued}}
    phi1 = s_map.phi1
    s_kernel = Ranker(rmap, goal_checker=with_goal.goal_check, verdict="kernel").score_poses(T)
    preds = {"map_only": s_map.reachable, "goal_only": s_goal.goal == "ok", "map_goal": s_goal.reachable,
             "map_goal_kernel": s_kernel.reachable}
    for name, pred in preds.items():
        res[name] = {"all": binary_metrics(pred, truth)}
        m = res[name]["all"]
        m["accuracy_ci95"] = proportion_ci(m["tp"] + m["tn"], m["n"])
        for lo, hi in PHI1_BINS:
            sel = (phi1 >= lo) & (phi1 < hi)
            res[name][f"phi1 {lo * 100:g}-{hi * 100:g} cm"] = binary_metrics(pred[sel], truth[sel])
    hit = {k: (v == truth).astype(float) for k, v in preds.items()}  # what the map's verdict adds to the goal check
    rng = np.random.default_rng(derived_seed(args.seed, "bootstrap", "gain"))
    boot = [rng.integers(0, len(T), len(T)) for _ in range(2000)]
    d = hit["map_goal"] - hit["goal_only"]
    res["gain_over_goal_check"] = {"accuracy": float(d.mean()), "ci95": [float(x) for x in np.percentile(
        [d[i].mean() for i in boot], [2.5, 97.5])], "n": len(T)}
    retest = np.array([r["outcome"] == "success" for r in plans["retest"]])  # the ceiling of any verdict
    k = int((retest == truth).sum())
    res["ceiling_retest_reachability"] = {"accuracy": k / len(T), "ci95": proportion_ci(k, len(T)),
                                          "on_free_goals": float((retest == truth)[s_goal.goal == "ok"].mean())}
    free = s_goal.goal == "ok"  # what the map's verdict adds where the goal check alone says reachable
    res["free_goal"] = {"n": int(free.sum()), "reachable": int((free & truth).sum()),
                        "map_only_accuracy_on_free": binary_metrics(s_map.reachable[free], truth[free])}
    # why the map-only errors happen: the ground-truth outcome of each
    fp = s_map.reachable & ~truth
    res["map_only_false_positive_outcomes"] = {o: int(sum(r["outcome"] == o for r, f in zip(recs, fp) if f))
                                               for o in sorted({r["outcome"] for r in recs})}
    # cost: each estimate vs the first plan's J, and the second plan's J vs the first (the ceiling)
    J = {k: planned_cost(rmap, v) for k, v in plans.items()}
    both = np.isfinite(J["test"]) & np.isfinite(J["retest"])
    res["cost"] = {"poses_both_reached": int(both.sum()),
                   "ceiling_retest": rank_agreement(J["retest"][both], J["test"][both],
                                                    seed=derived_seed(args.seed, "bootstrap"))}
    for est in ESTIMATES:
        t1 = time.perf_counter()
        sc = Ranker(rmap, goal_checker=with_goal.goal_check, estimate=est).score_poses(T)
        ms = 1e3 * (time.perf_counter() - t1) / len(T)
        res["cost"][est] = {**rank_agreement(sc.cost[both], J["test"][both], seed=derived_seed(args.seed, "bootstrap")),
                            "reachable_without_cost": int((truth & ~np.isfinite(sc.cost)).sum()),
                            "accuracy": binary_metrics(sc.reachable, truth)["accuracy"], "ms_per_pose": ms}
    from binpick_core.files import write_text_atomic
    write_text_atomic(out, json.dumps(res, indent=1, default=float))
    res["out"] = out
    return res


def table(res: dict) -> str:
    t = res["truth"]
    lines = [f"validation: {res['n']} held-out poses, {res['planner']}/{res['objective']}, "
             f"{res['time_limit']:g} s per attempt; outcomes {res['outcomes']}",
             f"  truth: reachable = any of {t['plans']} independent plan(s) succeeded: {t['reachable']} poses"
             + (f" ({t['rescued']} of them failed the first plan)" if t["plans"] > 1 else ""),
             f"  {'':<36}{'accuracy':>9}{'precision':>10}{'recall':>8}{'TP':>6}{'FP':>6}{'FN':>6}{'TN':>6}"]
    for name, lab in (("map_only", "map only"), ("goal_only", "goal check only"), ("map_goal", "map + goal check"),
                      ("map_goal_kernel", "map + goal check, kernel verdict")):
        for part, m in res[name].items():
            lines.append(f"  {lab + ('' if part == 'all' else ', ' + part):<36}{m['accuracy']:>9.3f}"
                         f"{m['precision']:>10.3f}{m['recall']:>8.3f}{m['tp']:>6}{m['fp']:>6}{m['fn']:>6}{m['tn']:>6}"
                         + (f"   (n={m['n']})" if part != "all" else ""))
    lines.append(f"  map-only false positives by planned outcome: {res['map_only_false_positive_outcomes']}")
    lines.append(f"  goal check: {res['goal_check_ms_per_pose']:.3f} ms a pose (scoring with it, incl. the match)")
    iv = lambda x, ci, f="{:.3f}": f"{f.format(x)} [{f.format(ci[0])}, {f.format(ci[1])}]"  # noqa: E731
    for name in ("map_only", "goal_only", "map_goal", "map_goal_kernel"):
        m = res[name]["all"]
        lines.append(f"  accuracy {name}: {iv(m['accuracy'], m['accuracy_ci95'])} (95% Wilson)")
    g, c, f = res["gain_over_goal_check"], res["ceiling_retest_reachability"], res["free_goal"]
    lines += [f"  gain of map + goal check over the goal check alone: {iv(g['accuracy'], g['ci95'], '{:+.3f}')} "
              "(95% paired bootstrap over poses)",
              f"  ceiling: the retest plan as the verdict on the truth: accuracy {iv(c['accuracy'], c['ci95'])}, "
              f"on the free goals {c['on_free_goals']:.3f}",
              f"  free goals: {f['n']}, of which reachable {f['reachable']}; the map alone on them: accuracy "
              f"{f['map_only_accuracy_on_free']['accuracy']:.3f}"]
    c = res["cost"]
    lines.append(f"  cost vs the planned J, {c['poses_both_reached']} poses reached by both plans "
                 f"(Spearman ρ [95% CI], pairwise concordance [95% CI]):")
    for name, m in c.items():
        if isinstance(m, dict):
            extra = ("" if name == "ceiling_retest" else
                     f"   reachable without a cost {m['reachable_without_cost']}, accuracy {m['accuracy']:.3f}, "
                     f"{m['ms_per_pose'] * 1e3:.1f} µs a pose")
            lines.append(f"    {name:<16} ρ {iv(m['spearman'], m['spearman_ci95'], '{:+.3f}')}   concordance "
                         f"{iv(m['concordance'], m['concordance_ci95'])}{extra}")
    lines.append(f"  wall time: {res['plan_wall_s']:.0f} s planning ({sum(res['plans'].values())} plans)")
    return "\n".join(lines)


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    res, code = run_checked(run, args)
    if code:
        return code
    print(table(res))
    note(f"-> {res['out']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
