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
import base64
import hashlib
import html
import json
import math
import os
import sys
import time
from dataclasses import asdict

import numpy as np

from binpick_core import BinpickError
from binpick_core.files import write_text_atomic
from results.cli import run_checked

N_FIRST = 10  # Fig 8.10: the first 10 grasps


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


# ---- the planning workers -------------------------------------------------------------------------------------
_W: dict = {}


def _init_worker(raw: dict):
    from binpick_core.cell import build_cell
    from binpick_core.planning import PathPlanner
    from tasks.spec import SweepSpec
    spec = SweepSpec(raw)
    cell = build_cell(spec.cell_spec())
    _W["planner"] = PathPlanner(cell, spec.plan_settings())
    _W["start"] = cell.scan(raw.get("scan"))
    _W["names"] = (raw["_planner"], raw["_objective"])


def _plan_one(T, seed) -> dict:
    pl = _W["planner"]
    t0 = time.perf_counter()
    a = pl.plan(np.asarray(T, float), _W["names"][0], _W["names"][1], seed=int(seed), start=_W["start"])
    wall = time.perf_counter() - t0
    f = lambda x: None if x is None or not math.isfinite(x) else float(x)  # noqa: E731
    return {"outcome": a.outcome, "wall": wall, "planning_time": f(a.planning_time),
            "simplify_time": f(a.simplify_time), "execution_time": f(a.execution_time),
            "path_length": f(a.path_length), "seed": int(seed)}


def _episode(task) -> dict:
    """Plan down both orders of one (scene, quadrant) until a success; each grasp planned once."""
    key, poses, seeds, orders, max_tries = task
    cache = {}
    tried = {}
    for name, order in orders.items():
        seq = []
        for k in order[:max_tries]:
            if k not in cache:
                cache[k] = _plan_one(poses[k], seeds[k])
            seq.append(k)
            if cache[k]["outcome"] == "success":
                break
        tried[name] = seq
    return {"key": key, "attempts": {str(k): v for k, v in cache.items()}, "tried": tried}


def _plan_batch(task) -> list:
    return [(i, _plan_one(T, s)) for i, T, s in task]


def _pool(raw, workers):
    import multiprocessing as mp
    return mp.get_context("spawn").Pool(workers, initializer=_init_worker, initargs=(raw,))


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


def fig810_stats(rankings, detections) -> dict:
    """Per quadrant: mean φ3, φ4, φ5, J over the finite-cost grasps among the first 10, and the ∞ count."""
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


# ---- figures --------------------------------------------------------------------------------------------------
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_fig810(stats: dict, path: str, title: str):
    plt = _plt()
    fig, axes = plt.subplots(1, 4, figsize=(13, 3.8), sharey=True)
    colors = {"phi3": "#4C72B0", "phi4": "#DD8452", "phi5": "#55A868"}
    labels = {"phi3": "φ3 path length", "phi4": "φ4 planning time", "phi5": "φ5 execution time"}
    top = max([v["cost"] for q in stats.values() for v in q.values() if math.isfinite(v["cost"])] + [1.0])
    for ax, (q, st) in zip(axes, stats.items()):
        for x, name in ((0, "reranked"), (1, "detector")):  # the thesis: re-ranked left, network right
            v = st[name]
            bottom = 0.0
            for part in ("phi3", "phi4", "phi5"):
                val = v[part] if math.isfinite(v[part]) else 0.0
                ax.bar(x, val, bottom=bottom, color=colors[part], width=0.6, label=labels[part] if x == 0 else None)
                bottom += val
            if v["n_inf"]:
                ax.bar(x, top * 0.12, bottom=bottom, color="#999999", width=0.6, hatch="//")
                ax.text(x, bottom + top * 0.13, f"∞ × {v['n_inf']}", ha="center", fontsize=9)
        ax.set_xticks([0, 1], ["re-ranked\nfirst 10", "detector\nfirst 10"])
        ax.set_title(q)
    axes[0].set_ylabel("mean cost J (finite ones)")
    axes[0].legend(fontsize=8, loc="upper left")
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_gt(gt: dict, path: str):
    plt = _plt()
    ep = gt["episodes"]
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    ax = axes[0]
    s = gt["summary"]
    vals = [s["first_try"]["detector"], s["first_try"]["reranked"]]
    ax.bar([0, 1], vals, color=["#999999", "#4C72B0"], width=0.6)
    for x, v in enumerate(vals):
        ax.text(x, v + 0.02, f"{100 * v:.0f}%", ha="center")
    ax.set_xticks([0, 1], ["detector order", "re-ranked"])
    ax.set_ylim(0, 1.1)
    ax.set_ylabel("first-try success rate")
    lo, hi = s["first_try"]["diff_ci95"]
    ax.set_title(f"Δ = {100 * (vals[1] - vals[0]):+.0f} pp [{100 * lo:+.0f}, {100 * hi:+.0f}]", fontsize=10)
    ax = axes[1]
    for name, c in (("detector", "#999999"), ("reranked", "#4C72B0")):
        t = np.sort([e[name]["time"] for e in ep])
        ax.step(t, np.arange(1, len(t) + 1) / len(t), where="post", color=c,
                label=f"{'detector order' if name == 'detector' else 're-ranked'} (mean {np.mean(t):.2f} s)")
    ax.set_xlabel("time to the first successful pick [s] (planning of every try + execution)")
    ax.set_ylabel("fraction of episodes")
    ax.legend(fontsize=8, loc="lower right")
    ax = axes[2]
    d = np.array([e["detector"]["time"] - e["reranked"]["time"] for e in ep])
    ax.hist(d, bins=30, color="#4C72B0")
    ax.axvline(0, color="k", lw=0.8)
    lo, hi = s["time"]["diff_ci95_bootstrap"]
    ax.set_title(f"detector − re-ranked: mean {d.mean():+.2f} s [{lo:+.2f}, {hi:+.2f}]", fontsize=10)
    ax.set_xlabel("paired difference per episode [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_validation(val: dict, path: str):
    plt = _plt()
    labels = list(val["maps"])
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    w = 0.25
    for k, (m, c) in enumerate((("accuracy", "#4C72B0"), ("precision", "#55A868"), ("recall", "#DD8452"))):
        v = [val["maps"][lab]["all"][m] for lab in labels]
        ax.bar(np.arange(len(labels)) + (k - 1) * w, v, w, color=c, label=m)
        for x, y in zip(np.arange(len(labels)) + (k - 1) * w, v):
            ax.text(x, y + 0.01, f"{y:.2f}", ha="center", fontsize=8)
    ax.axhline(val["base_rate"], color="k", ls=":", lw=1, label=f"planned reachable rate {val['base_rate']:.2f}")
    ax.set_xticks(np.arange(len(labels)), labels, fontsize=8)
    ax.set_ylim(0, 1.25)
    ax.legend(fontsize=8, loc="upper center", ncol=4)
    ax.set_title(f"map prediction vs planned reachability, {val['n']} held-out poses", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_scene(scene, ranking, path: str):
    plt = _plt()
    b = scene.bin
    w, l = b.inner
    fig, ax = plt.subplots(figsize=(5.2, 6.5))
    ax.imshow(scene.heightmap.T * 100, origin="lower", extent=(-w / 2, w / 2, -l / 2, l / 2), cmap="Greys")
    inv = np.linalg.inv(b.pose)
    for q in ("NW", "NE", "SW", "SE"):
        qr = ranking.quadrant(q)
        loc = qr.grasps.d @ inv[:3, :3].T + inv[:3, 3]
        det = np.argsort(qr.grasps.rank, kind="stable")[:N_FIRST]
        ax.scatter(loc[det, 0], loc[det, 1], s=40, facecolors="none", edgecolors="#DD8452",
                   label="detector first 10" if q == "NW" else None)
        rr = np.arange(min(N_FIRST, len(qr)))
        ax.scatter(loc[rr, 0], loc[rr, 1], s=30, marker="x", color="#4C72B0",
                   label="re-ranked first 10" if q == "NW" else None)
        unreach = ~qr.scores.reachable
        ax.scatter(loc[unreach, 0], loc[unreach, 1], s=6, color="#C44E52",
                   label="unreachable (map)" if q == "NW" else None)
    ax.axhline(0, color="k", lw=0.5), ax.axvline(0, color="k", lw=0.5)
    ax.set_xlabel("bin x [m] (short side, E = +x)"), ax.set_ylabel("bin y [m] (long side, N = +y)")
    ax.set_title(f"synthetic scene {scene.seed}: {len(scene.parts)} cylinders (darker = higher)", fontsize=10)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---- report ---------------------------------------------------------------------------------------------------
def _fmt(x, nd=3):
    if x is None:
        return "–"
    if isinstance(x, float):
        if math.isnan(x):
            return "–"
        return f"{x:.{nd}f}"
    return str(x)


def fig810_table(stats: dict, md: bool) -> str:
    head = ["quadrant", "order", "φ3", "φ4", "φ5", "mean J (finite)", "∞ (of first 10s)"]
    rows = []
    for q, st in stats.items():
        for name in ("detector", "reranked"):
            v = st[name]
            rows.append([q, "detector first 10" if name == "detector" else "re-ranked first 10", _fmt(v["phi3"]),
                         _fmt(v["phi4"]), _fmt(v["phi5"]), _fmt(v["cost"]), f"{v['n_inf']} / {v['n']}"])
    return _table(head, rows, md)


def _table(head, rows, md: bool) -> str:
    if md:
        out = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
        out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
        return "\n".join(out)
    h = "".join(f"<th>{html.escape(str(c))}</th>" for c in head)
    b = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{h}</tr></thead><tbody>{b}</tbody></table>"


def gt_table(gt: dict, md: bool) -> str:
    s = gt["summary"]
    ft, tm = s["first_try"], s["time"]
    rows = [["first-try success", f"{100 * ft['detector']:.1f}%", f"{100 * ft['reranked']:.1f}%",
             f"{100 * (ft['reranked'] - ft['detector']):+.1f} pp", f"[{100 * ft['diff_ci95'][0]:+.1f}, "
             f"{100 * ft['diff_ci95'][1]:+.1f}] pp (bootstrap)"],
            ["mean time to first pick", f"{tm['detector_mean']:.3f} s", f"{tm['reranked_mean']:.3f} s",
             f"{-tm['paired_t']['mean_diff']:+.3f} s", f"[{-tm['diff_ci95_bootstrap'][1]:+.3f}, "
             f"{-tm['diff_ci95_bootstrap'][0]:+.3f}] s (bootstrap); paired t [{-tm['paired_t']['ci95'][1]:+.3f}, "
             f"{-tm['paired_t']['ci95'][0]:+.3f}], p = {tm['paired_t']['p']:.2g}"],
            ["median time to first pick", f"{tm['detector_median']:.3f} s", f"{tm['reranked_median']:.3f} s", "", ""],
            ["  of which planning (all tries)", f"{s['parts']['planning']['detector']:.3f} s",
             f"{s['parts']['planning']['reranked']:.3f} s",
             f"{s['parts']['planning']['reranked'] - s['parts']['planning']['detector']:+.3f} s", ""],
            ["  of which execution", f"{s['parts']['execution']['detector']:.3f} s",
             f"{s['parts']['execution']['reranked']:.3f} s",
             f"{s['parts']['execution']['reranked'] - s['parts']['execution']['detector']:+.3f} s", ""],
            ["mean tries until a success", f"{s['tries']['detector']:.2f}", f"{s['tries']['reranked']:.2f}", "", ""],
            [f"episodes without a success in {gt['max_tries']} tries", str(s["no_success"]["detector"]),
             str(s["no_success"]["reranked"]), "", ""]]
    return _table(["metric", "detector order", "re-ranked", "re-ranked − detector", "95% CI"], rows, md)


def validation_table(val: dict, md: bool) -> str:
    rows = []
    for lab, v in val["maps"].items():
        for sub in ("all", "trusted"):
            m = v[sub]
            rows.append([lab, "all" if sub == "all" else "trusted only", m["n"], _fmt(m["accuracy"]),
                         _fmt(m["precision"]), _fmt(m["recall"]), f"{m['tp']}/{m['fp']}/{m['fn']}/{m['tn']}"])
    return _table(["map", "poses", "n", "accuracy", "precision", "recall", "TP/FP/FN/TN"], rows, md)


def write_html(path, res: dict, figures: dict):
    def img(name):
        p = figures.get(name)
        if not p or not os.path.isfile(p):
            return ""
        with open(p, "rb") as f:
            return f'<img src="data:image/png;base64,{base64.b64encode(f.read()).decode()}" alt="{name}"/>'
    css = ("body{font-family:system-ui,sans-serif;max-width:1180px;margin:2em auto;padding:0 1em;color:#222}"
           "table{border-collapse:collapse;margin:0.6em 0 1.2em}td,th{border:1px solid #ccc;padding:3px 8px;"
           "font-size:13px;text-align:right}th{background:#f2f2f2}td:first-child,td:nth-child(2){text-align:left}"
           "img{max-width:100%;border:1px solid #eee;margin:0.4em 0}code{background:#f5f5f5;padding:0 3px}"
           ".note{color:#555;font-size:13px}")
    p = res["provenance"]
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>binpick: grasp re-ranking evaluation</title>"
             f"<style>{css}</style></head><body>",
             "<h1>Grasp re-ranking with the path-reachability map</h1>",
             f"<p class='note'>Map <code>{html.escape(p['map'])}</code> ({html.escape(p['map_label'])}; planner "
             f"{html.escape(p['planner'])}, objective {html.escape(p['objective'])}, region {html.escape(p['region'])}, "
             f"time limit {p['time_limit']} s). Ranking settings: <code>{html.escape(json.dumps(p['settings']))}</code>. "
             f"Grasps from the <b>synthetic</b> detector (<code>binpick_core.detector</code>; the thesis's network is not "
             f"available): {p['scenes']} scenes (seeds {p['scene_seeds']}), {p['scene_kw']}. Generated "
             f"{html.escape(p['date'])} in {p['wall_time_s']:.0f} s (git {html.escape(p['git_head'])}, planning code "
             f"{html.escape(p['planning_code'])}).</p>"]
    parts += ["<h2>Fig 8.10: mean cost of the first 10 grasps per quadrant</h2>",
              "<p class='note'>Stacked φ3 (path length), φ4 (planning time), φ5 (execution time), averaged over the "
              "grasps of finite cost; grey: the number of unreachable (∞) grasps among the first 10. The re-ranked "
              "list is on the left of each pair, as in the thesis.</p>",
              "<h3>Scene 0</h3>", img("fig810_scene0"), fig810_table(res["fig810"]["scene0"], False),
              f"<h3>All {p['scenes']} scenes pooled</h3>", img("fig810_all"), fig810_table(res["fig810"]["all"], False),
              img("scene0")]
    if res.get("ground_truth"):
        gt = res["ground_truth"]
        parts += ["<h2>Ground truth: planning to the grasps in both orders</h2>",
                  f"<p class='note'>{gt['n_episodes']} episodes = {gt['n_scenes']} scenes × 4 quadrants. Each episode "
                  f"tries the quadrant's grasps in order with PathPlanner ({p['planner']}, {p['time_limit']} s) until "
                  f"one succeeds (at most {gt['max_tries']}). Time to the first pick = wall time of every planning call "
                  "(IK, planning, simplification, dense re-check) + the execution time of the successful path. Each "
                  "grasp is planned once with a seed derived from (seed, scene, quadrant, detector rank): both orders "
                  f"see the same outcome for the same grasp. {gt['n_plans']} plans.</p>",
                  gt_table(gt, False), img("ground_truth"),
                  "<p class='note'>Why first tries fail: planned success of every attempt by the map's verdict on its "
                  "matched test grasp (successes of the map's repetitions).</p>", diagnostics_table(gt, False)]
    if res.get("validation"):
        val = res["validation"]
        parts += ["<h2>Map validation: predicted vs planned reachability</h2>",
                  f"<p class='note'>{val['n']} random held-out poses in the bin (uniform over the inner bottom, "
                  "1.5–6.5 cm above it, approach within 30° of straight down, uniform spin), each planned once "
                  f"({p['planner']}, {p['time_limit']} s). Positive = reachable. Planned reachable rate "
                  f"{val['base_rate']:.3f}. 'trusted only': the poses each map vouches for (inside the region, "
                  "φ1 ≤ tolerance).</p>", validation_table(val, False), img("validation"),
                  "<p class='note'>By how far the pose's rotation is from its matched test grasp (φ2):</p>",
                  phi2_table(val, False)]
    parts.append("</body></html>")
    with open(path, "w") as f:
        f.write("\n".join(parts))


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


def run(args) -> dict:
    from binpick_core.cell import build_cell
    from binpick_core.detector import detect, make_scene
    from binpick_core.map import load_map
    from binpick_core.ranking import QUADRANTS, Ranker, RankSettings
    from tasks.spec import SweepSpec

    t_start = time.time()
    rmap = load_map(args.map, args.planner, args.objective, args.region)
    raw = rmap.config
    if not raw:
        raise BinpickError("map: no config metadata; the evaluation needs a map written by the sweep")
    b = rmap.bin_spec()
    if b is None:
        raise BinpickError("map: the evaluation needs a bin region map")
    spec = SweepSpec(raw)
    settings = RankSettings(chi=args.chi, psi=args.psi, alpha=args.alpha, beta=args.beta, delta=args.delta,
                            tolerance=args.tolerance, untrusted=args.untrusted)
    ranker = Ranker(rmap, settings)
    out = args.out or os.path.join(os.path.dirname(os.path.abspath(args.map if args.map.endswith(".parquet")
                                                                   else os.path.join(args.map, "map.parquet"))),
                                   "evaluation")
    os.makedirs(os.path.join(out, "cache"), exist_ok=True)
    cell = build_cell(spec.cell_spec())
    cam = camera_position(cell, raw.get("scan"))
    plan_raw = dict(raw, _planner=rmap.planner, _objective=rmap.objective)
    ps = spec.plan_settings()
    src = source_hash()
    scene_kw = {"n_parts": args.n_parts, "length": args.length}
    _log(f"map {rmap.planner}/{rmap.objective}/{rmap.region}: {map_label(rmap)}; camera at {np.round(cam, 3).tolist()}")

    # 1. scenes, detections, rankings, Fig 8.10
    n_sc = max(args.scenes, args.gt_scenes)
    scenes, dets, ranks = [], [], []
    for s in range(n_sc):
        sc = make_scene(s, bin_spec=b, **scene_kw)
        g = detect(sc, camera=cam)
        scenes.append(sc), dets.append(g), ranks.append(ranker.rank(g))
    res = {"fig810": {"scene0": fig810_stats(ranks[:1], dets[:1]),
                      "all": fig810_stats(ranks[:args.scenes], dets[:args.scenes])}}
    flagged = [int((~r.scores.trusted).sum()) for r in ranks[:args.scenes]]
    unreach = [int((~r.scores.reachable).sum()) for r in ranks[:args.scenes]]
    res["detections"] = {"per_scene": 400, "untrusted_mean": float(np.mean(flagged)),
                         "unreachable_mean": float(np.mean(unreach)),
                         "height_above_bottom_pct": np.percentile(np.concatenate([
                             g.d[:, 2] - b.center[2] for g in dets[:args.scenes]]), [5, 50, 95]).round(4).tolist()}
    _log(f"Fig 8.10 on {args.scenes} scenes done; per scene {np.mean(unreach):.0f} of 400 unreachable, "
         f"{np.mean(flagged):.0f} untrusted")
    figs = {}
    figs["fig810_scene0"] = os.path.join(out, "fig810_scene0.png")
    plot_fig810(res["fig810"]["scene0"], figs["fig810_scene0"], "Fig 8.10 (synthetic scene 0)")
    figs["fig810_all"] = os.path.join(out, "fig810_all.png")
    plot_fig810(res["fig810"]["all"], figs["fig810_all"], f"Fig 8.10 pooled over {args.scenes} synthetic scenes")
    figs["scene0"] = os.path.join(out, "scene0.png")
    plot_scene(scenes[0], ranks[0], figs["scene0"])

    pool = None
    try:
        # 2. ground truth
        if args.gt_scenes > 0 and not args.no_plan:
            key = _hash({"map": rmap.meta.get("sweep_id"), "n": args.gt_scenes, "seed": args.seed, "scene": scene_kw,
                         "tries": args.max_tries, "settings": asdict(ranker.settings), "plan": asdict(ps),
                         "cell": cell.hash, "pl": [rmap.planner, rmap.objective], "cam": cam.round(6).tolist(),
                         "code": src})
            def ground_truth():
                nonlocal pool
                tasks = []
                for s in range(args.gt_scenes):
                    for q in QUADRANTS:
                        qr = ranks[s].quadrant(q)
                        gq = qr.grasps
                        poses = gq.poses(ranker.settings.x_ref)
                        seeds = [derived_seed(args.seed, s, q, int(r)) for r in gq.rank]
                        det_order = np.argsort(gq.rank, kind="stable").tolist()
                        rr_order = list(range(len(qr)))
                        tasks.append(((s, q), poses, seeds, {"detector": det_order, "reranked": rr_order},
                                      args.max_tries))
                _log(f"ground truth: {len(tasks)} episodes on {args.workers} workers")
                pool = pool or _pool(plan_raw, args.workers)
                episodes, t0 = [], time.time()
                for k, r in enumerate(pool.imap_unordered(_episode, tasks)):
                    episodes.append(r)
                    if (k + 1) % 20 == 0:
                        _log(f"  {k + 1}/{len(tasks)} episodes, {time.time() - t0:.0f} s")
                episodes.sort(key=lambda e: (e["key"][0], QUADRANTS.index(e["key"][1])))
                return episodes

            episodes = cached_json(os.path.join(out, "cache", f"gt_{key}.json"), ground_truth, args.fresh,
                                   "ground truth")
            res["ground_truth"] = summarize_gt(episodes, args.max_tries, args.seed)
            res["ground_truth"]["diagnostics"] = gt_diagnostics(episodes, ranks, rmap)
            figs["ground_truth"] = os.path.join(out, "ground_truth.png")
            plot_gt(res["ground_truth"], figs["ground_truth"])
            s = res["ground_truth"]["summary"]
            _log(f"ground truth: first try {s['first_try']['detector']:.2f} → {s['first_try']['reranked']:.2f}, "
                 f"time {s['time']['detector_mean']:.3f} → {s['time']['reranked_mean']:.3f} s")

        # 3. map validation
        if args.validation > 0 and not args.no_plan:
            T = random_bin_poses(b, args.validation, derived_seed(args.seed, "validation"))
            key = _hash({"n": args.validation, "seed": args.seed, "plan": asdict(ps), "cell": cell.hash,
                         "pl": [rmap.planner, rmap.objective], "bin": b.to_dict(), "code": src})
            def validation():
                nonlocal pool
                seeds = [derived_seed(args.seed, "validation", i) for i in range(len(T))]
                chunks = [[(i, T[i], seeds[i]) for i in range(k, min(k + 25, len(T)))] for k in range(0, len(T), 25)]
                _log(f"validation: planning {len(T)} poses on {args.workers} workers")
                pool = pool or _pool(plan_raw, args.workers)
                recs, t0 = [None] * len(T), time.time()
                for k, batch in enumerate(pool.imap_unordered(_plan_batch, chunks)):
                    for i, r in batch:
                        recs[i] = r
                    if (k + 1) % 8 == 0:
                        _log(f"  {min((k + 1) * 25, len(T))}/{len(T)} poses, {time.time() - t0:.0f} s")
                return recs

            recs = cached_json(os.path.join(out, "cache", f"validation_{key}.json"), validation, args.fresh,
                               "validation")
            truth = np.array([r["outcome"] == "success" for r in recs])
            maps = [(map_label(rmap), rmap)]
            for mp in args.compare_maps:
                m2 = load_map(mp, rmap.planner, rmap.objective, rmap.region)
                maps.append((map_label(m2), m2))
            maps.sort(key=lambda t: len(t[1]))
            val = {"n": len(T), "base_rate": float(truth.mean()), "maps": {},
                   "outcomes": {o: int(sum(r["outcome"] == o for r in recs)) for o in sorted({r["outcome"] for r in recs})}}
            for lab, m in maps:
                sc = Ranker(m, settings).score_poses(T)
                pred = sc.reachable
                tr = sc.trusted
                a2 = np.degrees(sc.phi2)
                by_phi2 = {f"{lo}–{hi}°": binary_metrics(pred[(a2 >= lo) & (a2 < hi)], truth[(a2 >= lo) & (a2 < hi)])
                           for lo, hi in ((0, 20), (20, 40), (40, 181))}
                val["maps"][lab] = {"all": binary_metrics(pred, truth), "trusted": binary_metrics(pred[tr], truth[tr]),
                                    "by_phi2": by_phi2,
                                    "grid_spacing_m": m.grid_spacing(), "sweep_id": m.meta.get("sweep_id"),
                                    "mean_phi1_m": float(sc.phi1.mean()), "mean_phi2_deg": float(np.degrees(sc.phi2).mean())}
            val["majority_baseline_accuracy"] = float(max(truth.mean(), 1 - truth.mean()))
            res["validation"] = val
            figs["validation"] = os.path.join(out, "validation.png")
            plot_validation(val, figs["validation"])
            for lab, v in val["maps"].items():
                _log(f"validation {lab}: acc {v['all']['accuracy']:.3f} prec {v['all']['precision']:.3f} "
                     f"rec {v['all']['recall']:.3f}")
    finally:
        if pool is not None:
            pool.close()
            pool.join()

    res["provenance"] = {"map": os.path.abspath(args.map), "map_label": map_label(rmap), "planner": rmap.planner,
                         "objective": rmap.objective, "region": rmap.region, "sweep_id": rmap.meta.get("sweep_id"),
                         "time_limit": ps.time_limit, "settings": {k: v for k, v in asdict(ranker.settings).items()
                                                                   if k != "x_ref"},
                         "scenes": args.scenes, "scene_seeds": f"0..{args.scenes - 1}", "scene_kw": scene_kw,
                         "seed": args.seed, "camera": cam.tolist(), "date": time.strftime("%Y-%m-%d %H:%M"),
                         "wall_time_s": time.time() - t_start, "argv": sys.argv[1:], "planning_code": src,
                         "git_head": git_head(), "plan_settings": asdict(ps)}
    with open(os.path.join(out, "results.json"), "w") as f:
        json.dump(res, f, indent=1, default=float)
    write_html(os.path.join(out, "index.html"), res, figs)
    with open(os.path.join(out, "summary.md"), "w") as f:
        f.write(summary_md(res))
    res["out"] = out
    return res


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


def summary_md(res: dict) -> str:
    p = res["provenance"]
    out = [f"Map: {p['map_label']}, {p['planner']}/{p['objective']}/{p['region']}, sweep {p['sweep_id']}, "
           f"time limit {p['time_limit']} s; {p['scenes']} synthetic scenes; settings {json.dumps(p['settings'])}; "
           f"git {p['git_head']}, planning code {p['planning_code']}.",
           "", "### Fig 8.10, scene 0", "", fig810_table(res["fig810"]["scene0"], True), "",
           f"### Fig 8.10, {p['scenes']} scenes pooled", "", fig810_table(res["fig810"]["all"], True), ""]
    if res.get("ground_truth"):
        gt = res["ground_truth"]
        out += [f"### Ground truth ({gt['n_episodes']} episodes, {gt['n_plans']} plans)", "", gt_table(gt, True), "",
                f"McNemar p (first try) = {gt['summary']['first_try']['mcnemar_p']:.2g}; attempt outcomes "
                f"{gt['outcomes']}", "", diagnostics_table(gt, True), ""]
    if res.get("validation"):
        val = res["validation"]
        out += [f"### Map validation ({val['n']} held-out poses, planned reachable {val['base_rate']:.3f}, "
                f"majority baseline accuracy {val['majority_baseline_accuracy']:.3f})", "",
                validation_table(val, True), "", phi2_table(val, True), ""]
    return "\n".join(out) + "\n"


def diagnostics_table(gt: dict, md: bool) -> str:
    d = gt.get("diagnostics") or {}
    rows = [[k, v["attempts"], f"{100 * v['planned_success']:.1f}%"] for k, v in d.get("by_map_success_count", {}).items()]
    t = _table(["map success_count / repetitions of the matched test grasp", "planned attempts", "planned success"],
               rows, md)
    return t + ("\n\n" if md else "") + (f"Detector's first grasp unreachable in the map: "
                                          f"{100 * d.get('detector_first_unreachable_in_map', float('nan')):.1f}% of episodes.")


def phi2_table(val: dict, md: bool) -> str:
    rows = []
    for lab, v in val["maps"].items():
        for b, m in v.get("by_phi2", {}).items():
            rows.append([lab, b, m["n"], _fmt(m["accuracy"]), _fmt(m["precision"]), _fmt(m["recall"])])
    return _table(["map", "φ2 of the match", "n", "accuracy", "precision", "recall"], rows, md)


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
