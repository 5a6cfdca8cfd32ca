"""Evaluate grasp re-ranking with a map: Fig 8.10, planned ground truth, map validation; figures + one HTML page.

    python -m results.evaluate --map outputs/<id>/map.parquet [--compare-maps other/map.parquet ...]
           [--out DIR] [--scenes 40] [--gt-scenes 40] [--validation 1000] [--max-tries 10] [--workers 2]
           [--seed 0] [--fresh] [--no-plan] [--chi --psi --tolerance --alpha --beta --delta --untrusted]

1. **Fig 8.10** (seed §8.2.3): synthetic scenes (``binpick_core.detector``, seeds 0..scenes−1); per quadrant, the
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
from binpick_core.files import write_text_atomic
from results.cli import run_checked
from results.evaluation_report import (N_FIRST, plot_fig810, plot_gt, plot_scene, plot_validation, summary_md,
                                       write_html)



# ---- seeds ------------------------------------------------------------------------------------------------
def derived_seed(*keys) -> int:
    h = hashlib.blake2b("|".join(str(k) for k in ("binpick-evaluate",) + keys).encode(), digest_size=4)
    return int.from_bytes(h.digest(), "big")


def source_hash() -> str:
    """Hash of the planning code (binpick_core sources other than the ranking modules): a changed planner is a
    different ground truth, so it is part of the cache key and of the provenance."""
    import binpick_core
    root = os.path.dirname(binpick_core.__file__)
    h = hashlib.sha256()
    for name in sorted(os.listdir(root)):
        if name.endswith(".py") and name not in ("map.py", "ranking.py", "detector.py"):
            with open(os.path.join(root, name), "rb") as f:
                h.update(name.encode() + f.read())
    return h.hexdigest()[:12]


def git_head() -> str:
    import subprocess
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=os.path.dirname(os.path.abspath(__file__)), timeout=10).stdout.strip()
    except Exception:
        return ""


def _hash(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:12]


def cached_json(path: str, compute, fresh: bool = False, what: str = "result"):
    """``compute()``'s JSON-able result, reused from ``path`` when it is there (and readable) unless ``fresh``;
    written atomically, so an interrupted run leaves no half-written cache behind."""
    if os.path.isfile(path) and not fresh:
        try:
            with open(path) as f:
                out = json.load(f)
            _log(f"{what}: reusing {path}")
            return out
        except (OSError, ValueError):
            _log(f"{what}: {path} is unreadable, recomputing")
    out = compute()
    write_text_atomic(path, json.dumps(out))
    return out


# ---- the planning workers: Ray actors, each with its own cell and planner --------------------------------------
class PlanWorker:
    """Plans test poses with the map's cell, planner and objective (built once per actor)."""

    def __init__(self, raw: dict, planner: str, objective: str):
        from binpick_core.cell import build_cell
        from binpick_core.planning import PathPlanner
        from tasks.spec import SweepSpec
        spec = SweepSpec(raw)
        cell = build_cell(spec.cell_spec())
        self.planner, self.names = PathPlanner(cell, spec.plan_settings()), (planner, objective)
        self.start = cell.scan(raw.get("scan"))

    def plan(self, T, seed) -> dict:
        t0 = time.perf_counter()
        a = self.planner.plan(np.asarray(T, float), *self.names, seed=int(seed), start=self.start)
        wall = time.perf_counter() - t0
        f = lambda x: None if x is None or not math.isfinite(x) else float(x)  # noqa: E731
        return {"outcome": a.outcome, "wall": wall, "planning_time": f(a.planning_time),
                "simplify_time": f(a.simplify_time), "execution_time": f(a.execution_time),
                "path_length": f(a.path_length), "seed": int(seed)}

    def episode(self, task) -> dict:
        """Plan down both orders of one (scene, quadrant) until a success; each grasp planned once."""
        key, poses, seeds, orders, max_tries = task
        cache, tried = {}, {}
        for name, order in orders.items():
            seq = []
            for k in order[:max_tries]:
                if k not in cache:
                    cache[k] = self.plan(poses[k], seeds[k])
                seq.append(k)
                if cache[k]["outcome"] == "success":
                    break
            tried[name] = seq
        return {"key": key, "attempts": {str(k): v for k, v in cache.items()}, "tried": tried}

    def plan_batch(self, task) -> list:
        return [(i, self.plan(T, s)) for i, T, s in task]


class PlanPool:
    """``workers`` PlanWorker actors on Ray (the project's one parallel back end), started on first use; Ray is
    started here (and stopped at the end) only when the caller has not started it."""

    def __init__(self, raw: dict, planner: str, objective: str, workers: int):
        self.args, self.workers, self.pool, self.started = (raw, planner, objective), workers, None, False

    def imap_unordered(self, method: str, tasks):
        import ray
        from ray.util import ActorPool
        if self.pool is None:
            if not ray.is_initialized():
                ray.init(num_cpus=self.workers, include_dashboard=False, configure_logging=False, log_to_driver=False)
                self.started = True
            actor = ray.remote(num_cpus=1)(PlanWorker)
            self.pool = ActorPool([actor.remote(*self.args) for _ in range(self.workers)])
        return self.pool.map_unordered(lambda a, t: getattr(a, method).remote(t), list(tasks))

    def close(self):
        if self.started:
            import ray
            ray.shutdown()


# ---- statistics ---------------------------------------------------------------------------------------------
def cluster_bootstrap(values_a, values_b, clusters, stat, n=10000, seed=0):
    """95% percentile interval of stat(a) − stat(b), resampling clusters (scenes) with replacement."""
    rng = np.random.default_rng(seed)
    a, b, c = np.asarray(values_a, float), np.asarray(values_b, float), np.asarray(clusters)
    ids = np.unique(c)
    members = [np.flatnonzero(c == i) for i in ids]
    diffs = np.empty(n)
    for k in range(n):
        pick = rng.integers(0, len(ids), len(ids))
        idx = np.concatenate([members[i] for i in pick])
        diffs[k] = stat(a[idx]) - stat(b[idx])
    return float(np.percentile(diffs, 2.5)), float(np.percentile(diffs, 97.5))


def paired_t(a, b) -> dict:
    from scipy import stats
    d = np.asarray(a, float) - np.asarray(b, float)
    n = len(d)
    m, s = float(d.mean()), float(d.std(ddof=1)) if n > 1 else 0.0
    half = float(stats.t.ppf(0.975, n - 1) * s / math.sqrt(n)) if n > 1 and s > 0 else 0.0
    p = float(stats.ttest_rel(a, b).pvalue) if n > 1 and s > 0 else float("nan")
    return {"mean_diff": m, "ci95": [m - half, m + half], "p": p, "n": n}


def binary_metrics(pred, truth) -> dict:
    pred, truth = np.asarray(pred, bool), np.asarray(truth, bool)
    tp, fp = int((pred & truth).sum()), int((pred & ~truth).sum())
    fn, tn = int((~pred & truth).sum()), int((~pred & ~truth).sum())
    n = len(pred)
    return {"n": n, "accuracy": (tp + tn) / n if n else float("nan"),
            "precision": tp / (tp + fp) if tp + fp else float("nan"),
            "recall": tp / (tp + fn) if tp + fn else float("nan"),
            "tp": tp, "fp": fp, "fn": fn, "tn": tn, "base_rate": (tp + fn) / n if n else float("nan")}


# ---- parts of the evaluation ----------------------------------------------------------------------------------
def map_label(rmap) -> str:
    reg = (rmap.config.get("regions") or {}).get(rmap.region) or {}
    c = reg.get("counts")
    grid = f"{c[0]}×{c[1]}" if c and len(c) == 2 else f"{rmap.n_points} points"
    return f"{grid} × {len(rmap) // max(rmap.n_points, 1)} ({len(rmap)} test grasps)"


def camera_position(cell, scan=None) -> np.ndarray:
    """The camera: the housing centre (6 cm below the flange along tool0 z) at the scan configuration."""
    import pinocchio as pin
    d = cell.model.createData()
    pin.framesForwardKinematics(cell.model, d, cell.scan(scan))
    T = (cell.base_pose.inverse() * d.oMf[cell.tip_frame_id]).homogeneous
    return (T @ np.array([0.0, 0.0, 0.06, 1.0]))[:3]


def first_grasps_stats(rankings, detections) -> dict:
    """Fig 8.10. Per quadrant: mean φ3, φ4, φ5, J over the finite-cost grasps among the first 10, and the ∞ count."""
    from binpick_core.ranking import QUADRANTS
    out = {}
    for q in QUADRANTS:
        acc = {"detector": [], "reranked": []}
        for rk, sc in zip(rankings, detections):
            qr = rk.quadrant(q)
            first_rr = np.arange(min(N_FIRST, len(qr)))
            det_order = np.argsort(qr.grasps.rank, kind="stable")[:N_FIRST]
            for name, idx in (("detector", det_order), ("reranked", first_rr)):
                s = qr.scores
                acc[name].append(np.column_stack([s.phi3[idx], s.phi4[idx], s.phi5[idx], s.cost[idx]]))
        out[q] = {}
        for name, arrs in acc.items():
            a = np.concatenate(arrs) if arrs else np.zeros((0, 4))
            fin = np.isfinite(a[:, 3])
            out[q][name] = {"phi3": float(np.mean(a[fin, 0])) if fin.any() else float("nan"),
                            "phi4": float(np.mean(a[fin, 1])) if fin.any() else float("nan"),
                            "phi5": float(np.mean(a[fin, 2])) if fin.any() else float("nan"),
                            "cost": float(np.mean(a[fin, 3])) if fin.any() else float("nan"),
                            "n": int(len(a)), "n_inf": int((~fin).sum())}
    return out


def random_bin_poses(bin_spec, n, seed, height=(0.015, 0.065), tilt_deg=30.0):
    """n random TCP poses in the bin (see the module doc), base frame."""
    from binpick_core.grasps import DOWN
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
    return p


def _log(msg):
    print(f"[evaluate {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


@dataclass
class Evaluation:
    """What the stages of one evaluation share: its inputs, the map and ranker, and what it has found so far."""
    args: argparse.Namespace
    rmap: object
    spec: object
    ranker: object
    cell: object
    camera: np.ndarray
    out: str
    pool: PlanPool
    res: dict = field(default_factory=dict)
    figs: dict = field(default_factory=dict)
    ranks: list = field(default_factory=list)

    @property
    def scene_kw(self) -> dict:
        return {"n_parts": self.args.n_parts, "length": self.args.length}

    def key(self, **what) -> str:
        """A cache key: what the planned attempts depend on (cell, planner, settings, the planning code)."""
        return _hash({**what, "seed": self.args.seed, "plan": asdict(self.spec.plan_settings()), "cell": self.cell.hash,
                      "pl": [self.rmap.planner, self.rmap.objective], "code": source_hash()})

    def figure(self, name: str) -> str:
        self.figs[name] = os.path.join(self.out, f"{name}.png")
        return self.figs[name]


def open_evaluation(args) -> Evaluation:
    from binpick_core.cell import build_cell
    from binpick_core.map import load_map
    from binpick_core.ranking import Ranker, RankSettings
    from tasks.spec import SweepSpec
    rmap = load_map(args.map, args.planner, args.objective, args.region)
    raw = rmap.config
    if not raw:
        raise BinpickError("map: no config metadata; the evaluation needs a map written by the sweep")
    if rmap.bin_spec() is None:
        raise BinpickError("map: the evaluation needs a bin region map")
    spec = SweepSpec(raw)
    settings = RankSettings(chi=args.chi, psi=args.psi, alpha=args.alpha, beta=args.beta, delta=args.delta,
                            tolerance=args.tolerance, untrusted=args.untrusted)
    map_dir = os.path.dirname(os.path.abspath(args.map if args.map.endswith(".parquet")
                                              else os.path.join(args.map, "map.parquet")))
    out = args.out or os.path.join(map_dir, "evaluation")
    os.makedirs(os.path.join(out, "cache"), exist_ok=True)
    cell = build_cell(spec.cell_spec())
    ev = Evaluation(args, rmap, spec, Ranker(rmap, settings), cell, camera_position(cell, raw.get("scan")), out,
                    PlanPool(raw, rmap.planner, rmap.objective, args.workers))
    _log(f"map {rmap.planner}/{rmap.objective}/{rmap.region}: {map_label(rmap)}; "
         f"camera at {np.round(ev.camera, 3).tolist()}")
    return ev


def rank_scenes(ev: Evaluation) -> None:
    """Stage 1, Fig 8.10: synthetic scenes, their detections and rankings; the first-10 statistics."""
    from binpick_core.detector import detect, make_scene
    args, b = ev.args, ev.rmap.bin_spec()
    scenes, dets = [], []
    for s in range(max(args.scenes, args.gt_scenes)):
        sc = make_scene(s, bin_spec=b, **ev.scene_kw)
        g = detect(sc, camera=ev.camera)
        scenes.append(sc), dets.append(g), ev.ranks.append(ev.ranker.rank(g))
    ranks = ev.ranks
    ev.res["fig810"] = {"scene0": first_grasps_stats(ranks[:1], dets[:1]),
                        "all": first_grasps_stats(ranks[:args.scenes], dets[:args.scenes])}
    flagged = [int((~r.scores.trusted).sum()) for r in ranks[:args.scenes]]
    unreach = [int((~r.scores.reachable).sum()) for r in ranks[:args.scenes]]
    ev.res["detections"] = {"per_scene": 400, "untrusted_mean": float(np.mean(flagged)),
                            "unreachable_mean": float(np.mean(unreach)),
                            "height_above_bottom_pct": np.percentile(np.concatenate([
                                g.d[:, 2] - b.center[2] for g in dets[:args.scenes]]), [5, 50, 95]).round(4).tolist()}
    _log(f"Fig 8.10 on {args.scenes} scenes done; per scene {np.mean(unreach):.0f} of 400 unreachable, "
         f"{np.mean(flagged):.0f} untrusted")
    plot_fig810(ev.res["fig810"]["scene0"], ev.figure("fig810_scene0"), "Fig 8.10 (synthetic scene 0)")
    plot_fig810(ev.res["fig810"]["all"], ev.figure("fig810_all"), f"Fig 8.10 pooled over {args.scenes} synthetic scenes")
    plot_scene(scenes[0], ranks[0], ev.figure("scene0"))


def ground_truth(ev: Evaluation) -> None:
    """Stage 2: plan each (scene, quadrant) in detector and in re-ranked order until the first success."""
    from binpick_core.ranking import QUADRANTS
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
        _log(f"ground truth: {len(tasks)} episodes on {args.workers} workers")
        episodes, t0 = [], time.time()
        for k, r in enumerate(ev.pool.imap_unordered("episode", tasks)):
            episodes.append(r)
            if (k + 1) % 20 == 0:
                _log(f"  {k + 1}/{len(tasks)} episodes, {time.time() - t0:.0f} s")
        episodes.sort(key=lambda e: (e["key"][0], QUADRANTS.index(e["key"][1])))
        return episodes

    episodes = cached_json(os.path.join(ev.out, "cache", f"gt_{key}.json"), plan_episodes, args.fresh, "ground truth")
    gt = ev.res["ground_truth"] = summarize_gt(episodes, args.max_tries, args.seed)
    gt["diagnostics"] = gt_diagnostics(episodes, ev.ranks, ev.rmap)
    plot_gt(gt, ev.figure("ground_truth"))
    s = gt["summary"]
    _log(f"ground truth: first try {s['first_try']['detector']:.2f} → {s['first_try']['reranked']:.2f}, "
         f"time {s['time']['detector_mean']:.3f} → {s['time']['reranked_mean']:.3f} s")


def validate_map(ev: Evaluation) -> None:
    """Stage 3: held-out random poses in the bin, each planned once, against every map's prediction."""
    from binpick_core.map import load_map
    from binpick_core.ranking import Ranker
    args, b = ev.args, ev.rmap.bin_spec()
    if args.validation <= 0 or args.no_plan:
        return
    T = random_bin_poses(b, args.validation, derived_seed(args.seed, "validation"))
    key = ev.key(n=args.validation, bin=b.to_dict())

    def plan_poses():
        seeds = [derived_seed(args.seed, "validation", i) for i in range(len(T))]
        chunks = [[(i, T[i], seeds[i]) for i in range(k, min(k + 25, len(T)))] for k in range(0, len(T), 25)]
        _log(f"validation: planning {len(T)} poses on {args.workers} workers")
        recs, t0 = [None] * len(T), time.time()
        for k, batch in enumerate(ev.pool.imap_unordered("plan_batch", chunks)):
            for i, r in batch:
                recs[i] = r
            if (k + 1) % 8 == 0:
                _log(f"  {min((k + 1) * 25, len(T))}/{len(T)} poses, {time.time() - t0:.0f} s")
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
    val["majority_baseline_accuracy"] = float(max(truth.mean(), 1 - truth.mean()))
    ev.res["validation"] = val
    plot_validation(val, ev.figure("validation"))
    for lab, v in val["maps"].items():
        _log(f"validation {lab}: acc {v['all']['accuracy']:.3f} prec {v['all']['precision']:.3f} "
             f"rec {v['all']['recall']:.3f}")


def provenance(ev: Evaluation, t_start: float) -> dict:
    args, rmap, ps = ev.args, ev.rmap, ev.spec.plan_settings()
    return {"map": os.path.abspath(args.map), "map_label": map_label(rmap), "planner": rmap.planner,
            "objective": rmap.objective, "region": rmap.region, "sweep_id": rmap.meta.get("sweep_id"),
            "time_limit": ps.time_limit, "settings": {k: v for k, v in asdict(ev.ranker.settings).items()
                                                      if k != "x_ref"},
            "scenes": args.scenes, "scene_seeds": f"0..{args.scenes - 1}", "scene_kw": ev.scene_kw,
            "seed": args.seed, "camera": ev.camera.tolist(), "date": time.strftime("%Y-%m-%d %H:%M"),
            "wall_time_s": time.time() - t_start, "argv": sys.argv[1:], "planning_code": source_hash(),
            "git_head": git_head(), "plan_settings": asdict(ps)}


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


def summarize_gt(episodes, max_tries, seed) -> dict:
    rows = []
    for e in episodes:
        att = e["attempts"]
        row = {"scene": e["key"][0], "quadrant": e["key"][1]}
        for name, seq in e["tried"].items():
            t, ok, ex = 0.0, False, 0.0
            for k in seq:
                a = att[str(k)]
                t += a["wall"]
                if a["outcome"] == "success":
                    ex = a["execution_time"] or 0.0
                    ok = True
            row[name] = {"time": t + ex, "planning": t, "execution": ex, "tries": len(seq), "success": ok,
                         "first_try": att[str(seq[0])]["outcome"] == "success" if seq else False}
        rows.append(row)
    det = lambda k: np.array([r["detector"][k] for r in rows], float)  # noqa: E731
    rr = lambda k: np.array([r["reranked"][k] for r in rows], float)  # noqa: E731
    clusters = [r["scene"] for r in rows]
    ft_ci = cluster_bootstrap(rr("first_try"), det("first_try"), clusters, np.mean, seed=derived_seed(seed, "boot1"))
    t_ci = cluster_bootstrap(det("time"), rr("time"), clusters, np.mean, seed=derived_seed(seed, "boot2"))
    n_plans = sum(len(e["attempts"]) for e in episodes)
    from scipy import stats
    disc_rr = int(((rr("first_try") == 1) & (det("first_try") == 0)).sum())
    disc_det = int(((rr("first_try") == 0) & (det("first_try") == 1)).sum())
    mcnemar = float(stats.binomtest(disc_rr, disc_rr + disc_det, 0.5).pvalue) if disc_rr + disc_det else float("nan")
    outcomes = {}
    for e in episodes:
        for a in e["attempts"].values():
            outcomes[a["outcome"]] = outcomes.get(a["outcome"], 0) + 1
    return {"n_episodes": len(rows), "n_scenes": len(set(clusters)), "max_tries": max_tries, "n_plans": n_plans,
            "outcomes": outcomes, "episodes": rows,
            "summary": {"first_try": {"detector": float(det("first_try").mean()), "reranked": float(rr("first_try").mean()),
                                      "diff_ci95": list(ft_ci), "mcnemar_p": mcnemar,
                                      "discordant": {"reranked_only": disc_rr, "detector_only": disc_det}},
                        "time": {"detector_mean": float(det("time").mean()), "reranked_mean": float(rr("time").mean()),
                                 "detector_median": float(np.median(det("time"))),
                                 "reranked_median": float(np.median(rr("time"))),
                                 "diff_ci95_bootstrap": list(t_ci), "paired_t": paired_t(det("time"), rr("time"))},
                        "tries": {"detector": float(det("tries").mean()), "reranked": float(rr("tries").mean())},
                        "parts": {k: {"detector": float(det(k).mean()), "reranked": float(rr(k).mean())}
                                  for k in ("planning", "execution")},
                        "no_success": {"detector": int((det("success") == 0).sum()),
                                       "reranked": int((rr("success") == 0).sum())}}}


def gt_diagnostics(episodes, ranks, rmap) -> dict:
    """Planned success of every ground-truth attempt by what the map says of its matched test grasp
    (success_count of repetitions), and how often the detector's first grasp is unreachable in the map."""
    sc_col = np.asarray(rmap.columns.get("success_count", rmap.reachable.astype(int)), int)
    rep_col = np.asarray(rmap.columns.get("repetitions", np.ones(len(rmap), int)), int)
    by = {}
    first_unreach = []
    for e in episodes:
        s, q = e["key"]
        qr = ranks[s].quadrant(q)
        for k, a in e["attempts"].items():
            row = int(qr.scores.row[int(k)])
            key = f"{sc_col[row]}/{rep_col[row]}"
            n, ok = by.get(key, (0, 0))
            by[key] = (n + 1, ok + (a["outcome"] == "success"))
        first_unreach.append(not qr.scores.reachable[int(np.argmin(qr.grasps.rank))])
    return {"by_map_success_count": {k: {"attempts": n, "planned_success": ok / n} for k, (n, ok) in sorted(by.items())},
            "detector_first_unreachable_in_map": float(np.mean(first_unreach))}


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    res, code = run_checked(run, args)
    if code:
        return code
    print(summary_md(res))
    print(f"-> {os.path.join(res['out'], 'index.html')}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
