"""Evaluate grasp re-ranking with a map: Fig 8.10, planned ground truth, map validation; figures + one HTML page.

    python -m results.evaluate --map outputs/<id>/map.parquet [--compare-maps other/map.parquet ...]
           [--out DIR] [--scenes 40] [--gt-scenes 40] [--validation 1000] [--max-tries 10] [--workers 2]
           [--seed 0] [--fresh] [--no-plan] [--goal-check off|on]
           [--estimate nearest|branch|kernel] [--chi --psi --tolerance --alpha --beta --delta --untrusted]

The re-ranking of every stage is the **map alone** (the thesis's Algorithm 7; ``--goal-check off``, the default);
``--goal-check on`` re-ranks with the map + the goal check (each grasp's own pose IK- and collision-checked, as
``results.rank`` does by default). When the map carries its cell, the other setting is reported beside it as a
labelled extra row (Fig 8.10's tables, the validation), not in the figures.

1. **Fig 8.10** (seed §8.2.3): synthetic scenes (``binpick_core.ranking.detector``, seeds 0..scenes−1); per quadrant, the
   mean cost and its φ3/φ4/φ5 parts of the detector's first 10 grasps and of the re-ranked first 10, with the count
   of unreachable (∞) ones; for scene 0 (one picture, as the thesis) and pooled over all scenes.
2. **Ground truth** (beyond the thesis): for each (scene, quadrant) of the first ``gt-scenes`` scenes, plan with
   ``PathPlanner`` (the map's cell, planner, objective and time limit) to the grasps in detector order and in
   re-ranked order until one succeeds (at most ``max-tries``). A try costs the wall time of its planning call (IK,
   planning, simplification, the dense re-check); the successful one adds its execution time: the *time to the
   first pick*. Every grasp is planned once with a seed derived from (seed, scene, quadrant, detector rank), so
   both orders see the same outcome for the same grasp (common random numbers). Differences are reported with
   95% bootstrap intervals over scenes (10 000 resamples) and a paired t-test over episodes.
3. **Map validation**: ``validation`` random grasp poses in the bin (uniform over the inner bottom, 1.5–6.5 cm above
   it, approach within 30° of straight down, uniform spin), each planned once; the map's prediction (the matched
   test grasp's ``reachable``) against the plan: accuracy, precision, recall, for every map given (resolutions).

Output in ``--out`` (default ``<map folder>/evaluation``): ``index.html`` (self-contained, figures embedded),
``results.json``, ``summary.md``, the PNGs, and ``cache/`` (planned attempts, reused by a rerun with the same
parameters unless ``--fresh``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from binpick_core import BinpickError
from binpick_core.cell.build import build_cell
from binpick_core.log import note
from binpick_core.ranking.detector import detect, make_scene
from binpick_core.files import write_text_atomic
from binpick_core.reachability.grasps import DOWN
from binpick_core.reachability.map import load_map
from binpick_core.ranking.ranker import ESTIMATES, QUADRANTS, Ranker, RankSettings
from results.cli import run_checked
from results.evaluation_planning import PlanPool, cached_json, log
from results.evaluation_report import plot_fig810, plot_gt, plot_scene, plot_validation, summary_md, write_html
from results.evaluation_stats import binary_metrics, first_grasps_stats, gt_diagnostics, summarize_gt
from tasks.provenance import derived_seed, git_head, planning_code_hash
from tasks.spec import SweepRecord, SweepSpec

__all__ = ["main", "run", "random_bin_poses", "derived_seed", "cached_json", "PlanPool", "binary_metrics"]


def _hash(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:12]


# ---- parts of the evaluation ----------------------------------------------------------------------------------
def map_label(rmap) -> str:
    reg = rmap.region_spec()
    c = getattr(reg, "counts", None)  # (a bin region's grid; boxes: the points)
    grid = f"{c[0]}×{c[1]}" if c and len(c) == 2 else f"{rmap.n_points} points"
    return f"{grid} × {len(rmap) // max(rmap.n_points, 1)} ({len(rmap)} test grasps)"


def camera_position(cell, scan=None) -> np.ndarray:
    """The camera: the housing centre (6 cm below the flange along tool0 z) at the scan configuration."""
    import pinocchio as pin
    d = cell.model.createData()
    pin.framesForwardKinematics(cell.model, d, cell.scan(scan))
    T = (cell.base_pose.inverse() * d.oMf[cell.tip_frame_id]).homogeneous
    return (T @ np.array([0.0, 0.0, 0.06, 1.0]))[:3]


def random_bin_poses(bin_spec, n, seed, height=(0.015, 0.065), tilt_deg=30.0):
    """n random TCP poses in the bin (see the module doc), base frame."""
    rng = np.random.default_rng(seed)
    w, l = bin_spec.inner
    local = np.column_stack([rng.uniform(-w / 2, w / 2, n), rng.uniform(-l / 2, l / 2, n), rng.uniform(*height, n)])
    ct = rng.uniform(math.cos(math.radians(tilt_deg)), 1.0, n)  # uniform over the cone's solid angle
    st, az, spin = np.sqrt(1 - ct ** 2), rng.uniform(0, 2 * math.pi, n), rng.uniform(0, 2 * math.pi, n)
    P = bin_spec.pose
    T = np.zeros((n, 4, 4))
    for i in range(n):
        axis = np.array([-math.sin(az[i]), math.cos(az[i]), 0.0])  # tilt the approach away from −z
        ang = math.atan2(st[i], ct[i])
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        Rt = np.eye(3) + math.sin(ang) * K + (1 - math.cos(ang)) * K @ K
        c, s = math.cos(spin[i]), math.sin(spin[i])
        Rs = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        T[i, :3, :3] = P[:3, :3] @ Rt @ DOWN @ Rs
        T[i, :3, 3] = P[:3, :3] @ local[i] + P[:3, 3]
        T[i, 3, 3] = 1.0
    return T


# ---- main -----------------------------------------------------------------------------------------------------
def parser():
    p = argparse.ArgumentParser(prog="python -m results.evaluate", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--map", required=True)
    p.add_argument("--compare-maps", nargs="*", default=[], help="more maps for the validation (resolutions)")
    p.add_argument("--planner"), p.add_argument("--objective"), p.add_argument("--region")
    p.add_argument("--out", default=None)
    p.add_argument("--scenes", type=int, default=40, help="scenes for Fig 8.10")
    p.add_argument("--gt-scenes", type=int, default=40, help="scenes planned for the ground truth (0: skip)")
    p.add_argument("--validation", type=int, default=1000, help="held-out poses planned (0: skip)")
    p.add_argument("--max-tries", type=int, default=10)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-parts", type=int, default=30)
    p.add_argument("--length", type=float, default=0.06)
    p.add_argument("--fresh", action="store_true", help="ignore the planned-attempt cache")
    p.add_argument("--no-plan", action="store_true", help="Fig 8.10 only")
    p.add_argument("--chi", type=float, default=0.0), p.add_argument("--psi", type=float, default=0.0)
    p.add_argument("--tolerance", type=float, default=0.05)
    p.add_argument("--alpha", type=float), p.add_argument("--beta", type=float), p.add_argument("--delta", type=float)
    p.add_argument("--untrusted", default="demote", choices=["demote", "keep", "drop"])
    p.add_argument("--estimate", default="nearest", choices=list(ESTIMATES),
                   help="the path cost at a grasp: nearest (the thesis's matched test grasp, default here: the "
                        "thesis figures) | branch | kernel (binpick_core/ranking/estimate.py)")
    p.add_argument("--goal-check", default="off", choices=["off", "on"],
                   help="the ranker of the figures and the ground truth: off = the map alone (the thesis's, "
                        "default), on = map + the goal check; the other is a labelled extra column")
    return p


RANKERS = {"off": "map", "on": "map + goal check"}  # the labels of RankSettings.goal_check in tables and figures


@dataclass
class Evaluation:
    """What the stages of one evaluation share: its inputs, the map and rankers, and what it has found so far.
    ``ranker`` orders the figures and the ground truth (``--goal-check``); ``alt``, the other goal-check setting,
    gives the labelled extra column (None: the map carries no cell, so no goal check)."""
    args: argparse.Namespace
    rmap: object
    spec: SweepSpec
    ranker: Ranker
    alt: Ranker | None
    cell: object
    camera: np.ndarray
    out: str
    pool: PlanPool
    res: dict = field(default_factory=dict)
    figs: dict = field(default_factory=dict)
    ranks: list = field(default_factory=list)
    alt_ranks: list = field(default_factory=list)

    @property
    def labels(self) -> dict:
        return {"reranked": RANKERS[self.args.goal_check],
                **({"alt": RANKERS["on" if self.args.goal_check == "off" else "off"]} if self.alt else {})}

    @property
    def scene_kw(self) -> dict:
        return {"n_parts": self.args.n_parts, "length": self.args.length}

    def key(self, **what) -> str:
        """A cache key: what the planned attempts depend on (cell, planner, settings, the planning code, i.e.
        ``binpick_core`` but its ranking modules: ``tasks.provenance.planning_code_hash``)."""
        return _hash({**what, "seed": self.args.seed, "plan": asdict(self.spec.planning), "cell": self.cell.hash,
                      "pl": [self.rmap.planner, self.rmap.objective], "code": planning_code_hash()})

    def figure(self, name: str) -> str:
        self.figs[name] = os.path.join(self.out, f"{name}.png")
        return self.figs[name]


def open_evaluation(args) -> Evaluation:
    rmap = load_map(args.map, args.planner, args.objective, args.region)
    record = SweepRecord.of_map(rmap) if rmap.config else None
    if record is None:
        raise BinpickError("map: no config metadata; the evaluation needs a map written by the sweep")
    if rmap.bin_spec() is None:
        raise BinpickError("map: the evaluation needs a bin region map")
    spec = record.spec
    settings = RankSettings(chi=args.chi, psi=args.psi, alpha=args.alpha, beta=args.beta, delta=args.delta,
                            tolerance=args.tolerance, untrusted=args.untrusted, goal_check=args.goal_check,
                            estimate=args.estimate)
    other = "on" if args.goal_check == "off" else "off"
    alt = Ranker(rmap, RankSettings(**{**asdict(settings), "goal_check": other}))  # (the record holds its cell)
    map_dir = os.path.dirname(os.path.abspath(args.map if args.map.endswith(".parquet")
                                              else os.path.join(args.map, "map.parquet")))
    out = args.out or os.path.join(map_dir, "evaluation")
    os.makedirs(os.path.join(out, "cache"), exist_ok=True)
    cell = build_cell(spec.cell)
    ev = Evaluation(args, rmap, spec, Ranker(rmap, settings), alt, cell, camera_position(cell, spec.settings.scan),
                    out, PlanPool(spec, rmap.planner, rmap.objective, args.workers))
    log(f"map {rmap.planner}/{rmap.objective}/{rmap.region}: {map_label(rmap)}; "
         f"camera at {np.round(ev.camera, 3).tolist()}")
    return ev


def rank_scenes(ev: Evaluation) -> None:
    """Stage 1, Fig 8.10: synthetic scenes, their detections and rankings; the first-10 statistics (the extra
    ranker's re-ranked first 10 as the labelled extra rows)."""
    args, b = ev.args, ev.rmap.bin_spec()
    scenes, dets = [], []
    for s in range(max(args.scenes, args.gt_scenes)):
        sc = make_scene(s, bin_spec=b, **ev.scene_kw)
        g = detect(sc, camera=ev.camera)
        scenes.append(sc), dets.append(g), ev.ranks.append(ev.ranker.rank(g))
        if ev.alt is not None and s < args.scenes:
            ev.alt_ranks.append(ev.alt.rank(g))
    ranks, alt = ev.ranks, ev.alt_ranks
    ev.res["rankers"] = ev.labels
    ev.res["fig810"] = {"scene0": first_grasps_stats(ranks[:1], {"alt": alt[:1]} if alt else None),
                        "all": first_grasps_stats(ranks[:args.scenes], {"alt": alt} if alt else None)}
    flagged = [int((~r.scores.trusted).sum()) for r in ranks[:args.scenes]]
    unreach = [int((~r.scores.reachable).sum()) for r in ranks[:args.scenes]]
    ev.res["detections"] = {"per_scene": 400, "untrusted_mean": float(np.mean(flagged)),
                            "unreachable_mean": float(np.mean(unreach)),
                            "height_above_bottom_pct": np.percentile(np.concatenate([
                                g.d[:, 2] - b.center[2] for g in dets[:args.scenes]]), [5, 50, 95]).round(4).tolist()}
    log(f"Fig 8.10 on {args.scenes} scenes done; per scene {np.mean(unreach):.0f} of 400 unreachable, "
         f"{np.mean(flagged):.0f} untrusted")
    by = f"re-ranked by the {ev.labels['reranked']}, {args.estimate} cost estimate"
    plot_fig810(ev.res["fig810"]["scene0"], ev.figure("fig810_scene0"), f"Fig 8.10 (synthetic scene 0; {by})")
    plot_fig810(ev.res["fig810"]["all"], ev.figure("fig810_all"),
                f"Fig 8.10 pooled over {args.scenes} synthetic scenes ({by})")
    plot_scene(scenes[0], ranks[0], ev.figure("scene0"))


def ground_truth(ev: Evaluation) -> None:
    """Stage 2: plan each (scene, quadrant) in detector and in re-ranked order until the first success."""
    args = ev.args
    if args.gt_scenes <= 0 or args.no_plan:
        return
    key = ev.key(map=ev.rmap.meta.get("sweep_id"), n=args.gt_scenes, scene=ev.scene_kw, tries=args.max_tries,
                 settings=asdict(ev.ranker.settings), cam=ev.camera.round(6).tolist())

    def plan_episodes():
        tasks = []
        for s in range(args.gt_scenes):
            for q in QUADRANTS:
                qr = ev.ranks[s].quadrant(q)
                gq = qr.grasps
                seeds = [derived_seed(args.seed, s, q, int(r)) for r in gq.rank]
                orders = {"detector": np.argsort(gq.rank, kind="stable").tolist(), "reranked": list(range(len(qr)))}
                tasks.append(((s, q), gq.poses(ev.ranker.settings.x_ref), seeds, orders, args.max_tries))
        log(f"ground truth: {len(tasks)} episodes on {args.workers} workers")
        episodes, t0 = [], time.time()
        for k, r in enumerate(ev.pool.imap_unordered("episode", tasks)):
            episodes.append(r)
            if (k + 1) % 20 == 0:
                log(f"  {k + 1}/{len(tasks)} episodes, {time.time() - t0:.0f} s")
        episodes.sort(key=lambda e: (e["key"][0], QUADRANTS.index(e["key"][1])))
        return episodes

    episodes = cached_json(os.path.join(ev.out, "cache", f"gt_{key}.json"), plan_episodes, args.fresh, "ground truth")
    gt = ev.res["ground_truth"] = summarize_gt(episodes, args.max_tries, args.seed)
    gt["diagnostics"] = gt_diagnostics(episodes, ev.ranks, ev.rmap)
    plot_gt(gt, ev.figure("ground_truth"))
    s = gt["summary"]
    log(f"ground truth: first try {s['first_try']['detector']:.2f} → {s['first_try']['reranked']:.2f}, "
         f"time {s['time']['detector_mean']:.3f} → {s['time']['reranked_mean']:.3f} s")


def validate_map(ev: Evaluation) -> None:
    """Stage 3: held-out random poses in the bin, each planned once, against every map's prediction (and, as the
    labelled extra rows, the prediction with the other goal-check setting)."""
    args, b = ev.args, ev.rmap.bin_spec()
    if args.validation <= 0 or args.no_plan:
        return
    T = random_bin_poses(b, args.validation, derived_seed(args.seed, "validation"))
    key = ev.key(n=args.validation, bin=b.to_dict())

    def plan_poses():
        seeds = [derived_seed(args.seed, "validation", i) for i in range(len(T))]
        chunks = [[(i, T[i], seeds[i]) for i in range(k, min(k + 25, len(T)))] for k in range(0, len(T), 25)]
        log(f"validation: planning {len(T)} poses on {args.workers} workers")
        recs, t0 = [None] * len(T), time.time()
        for k, batch in enumerate(ev.pool.imap_unordered("plan_batch", chunks)):
            for i, r in batch:
                recs[i] = r
            if (k + 1) % 8 == 0:
                log(f"  {min((k + 1) * 25, len(T))}/{len(T)} poses, {time.time() - t0:.0f} s")
        return recs

    recs = cached_json(os.path.join(ev.out, "cache", f"validation_{key}.json"), plan_poses, args.fresh, "validation")
    truth = np.array([r["outcome"] == "success" for r in recs])
    rmap = ev.rmap
    maps = [(map_label(rmap), rmap)] + [(map_label(m), m) for m in
                                        (load_map(p, rmap.planner, rmap.objective, rmap.region) for p in args.compare_maps)]
    maps.sort(key=lambda t: len(t[1]))
    val = {"n": len(T), "base_rate": float(truth.mean()), "maps": {},
           "outcomes": {o: int(sum(r["outcome"] == o for r in recs)) for o in sorted({r["outcome"] for r in recs})}}
    for lab, m in maps:
        sc = Ranker(m, ev.ranker.settings).score_poses(T)
        pred, tr, a2 = sc.reachable, sc.trusted, np.degrees(sc.phi2)
        by_phi2 = {f"{lo}–{hi}°": binary_metrics(pred[(a2 >= lo) & (a2 < hi)], truth[(a2 >= lo) & (a2 < hi)])
                   for lo, hi in ((0, 20), (20, 40), (40, 181))}
        val["maps"][lab] = {"all": binary_metrics(pred, truth), "trusted": binary_metrics(pred[tr], truth[tr]),
                            "by_phi2": by_phi2, "grid_spacing_m": m.grid_spacing(), "sweep_id": m.meta.get("sweep_id"),
                            "mean_phi1_m": float(sc.phi1.mean()), "mean_phi2_deg": float(np.degrees(sc.phi2).mean())}
        if ev.alt is not None and m.cell_spec() is not None:
            sa = Ranker(m, ev.alt.settings).score_poses(T)
            val["maps"][lab]["alt"] = {"all": binary_metrics(sa.reachable, truth),
                                       "trusted": binary_metrics(sa.reachable[sa.trusted], truth[sa.trusted])}
    val["majority_baseline_accuracy"] = float(max(truth.mean(), 1 - truth.mean()))
    ev.res["validation"] = val
    plot_validation(val, ev.figure("validation"), ev.labels["reranked"])
    for lab, v in val["maps"].items():
        log(f"validation {lab}: acc {v['all']['accuracy']:.3f} prec {v['all']['precision']:.3f} "
             f"rec {v['all']['recall']:.3f}")


def provenance(ev: Evaluation, t_start: float) -> dict:
    args, rmap, ps = ev.args, ev.rmap, ev.spec.planning
    return {"map": os.path.abspath(args.map), "map_label": map_label(rmap), "planner": rmap.planner,
            "objective": rmap.objective, "region": rmap.region, "sweep_id": rmap.meta.get("sweep_id"),
            "time_limit": ps.time_limit, "settings": {k: v for k, v in asdict(ev.ranker.settings).items()
                                                      if k != "x_ref"},
            "scenes": args.scenes, "scene_seeds": f"0..{args.scenes - 1}", "scene_kw": ev.scene_kw,
            "seed": args.seed, "camera": ev.camera.tolist(), "date": time.strftime("%Y-%m-%d %H:%M"),
            "wall_time_s": time.time() - t_start, "argv": sys.argv[1:], "planning_code": planning_code_hash(),
            "git_head": git_head(), "plan_settings": asdict(ps), "ranker": ev.labels["reranked"]}


STAGES = (rank_scenes, ground_truth, validate_map)


def run(args) -> dict:
    t_start = time.time()
    ev = open_evaluation(args)
    try:
        for stage in STAGES:
            stage(ev)
    finally:
        ev.pool.close()
    ev.res["provenance"] = provenance(ev, t_start)
    write_text_atomic(os.path.join(ev.out, "results.json"), json.dumps(ev.res, indent=1, default=float))
    write_html(os.path.join(ev.out, "index.html"), ev.res, ev.figs)
    write_text_atomic(os.path.join(ev.out, "summary.md"), summary_md(ev.res))
    return dict(ev.res, out=ev.out)


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    res, code = run_checked(run, args)
    if code:
        return code
    print(summary_md(res))
    note(f"-> {os.path.join(res['out'], 'index.html')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
