"""The evaluation's figures, tables and its one HTML page (``results.evaluate`` computes what they show)."""

from __future__ import annotations

import base64
import html
import json
import math
import os

import numpy as np

from results.figures import _plt

N_FIRST = 10  # Fig 8.10: the first 10 grasps of each quadrant

# ---- figures --------------------------------------------------------------------------------------------------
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
            if math.isfinite(v["cost"]):  # the ranker's own J' (the φ stack's sum for the thesis's estimate)
                ax.plot([x - 0.3, x + 0.3], [v["cost"]] * 2, color="black", lw=2,
                        label="J′ (the ranker's estimate)" if x == 0 else None)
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


def plot_validation(val: dict, path: str, label: str = "map"):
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
    ax.set_title(f"{label} prediction vs planned reachability, {val['n']} held-out poses", fontsize=10)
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


def _labels(res: dict) -> dict:
    """Which ranker made the re-ranked columns (``results.evaluate.RANKERS``); older results: the map."""
    return res.get("rankers") or {"reranked": "map"}


def fig810_table(stats: dict, md: bool, labels: dict | None = None) -> str:
    labels = labels or {"reranked": "map"}
    head = ["quadrant", "order", "φ3", "φ4", "φ5", "mean J (finite)", "∞ (of first 10s)"]
    names = {"detector": "detector first 10", "reranked": f"re-ranked by the {labels['reranked']}, first 10"}
    if "alt" in labels:
        names["alt"] = f"(extra) re-ranked by the {labels['alt']}, first 10"
    rows = []
    for q, st in stats.items():
        for name, text in names.items():
            if name in st:
                v = st[name]
                rows.append([q, text, _fmt(v["phi3"]), _fmt(v["phi4"]), _fmt(v["phi5"]), _fmt(v["cost"]),
                             f"{v['n_inf']} / {v['n']}"])
    return _table(head, rows, md)


def _table(head, rows, md: bool) -> str:
    if md:
        out = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
        out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
        return "\n".join(out)
    h = "".join(f"<th>{html.escape(str(c))}</th>" for c in head)
    b = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{h}</tr></thead><tbody>{b}</tbody></table>"


def gt_table(gt: dict, md: bool, label: str = "map") -> str:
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
    return _table(["metric", "detector order", f"re-ranked ({label})", "re-ranked − detector", "95% CI"], rows, md)


def validation_table(val: dict, md: bool, labels: dict | None = None) -> str:
    labels = labels or {"reranked": "map"}
    rows = []
    for lab, v in val["maps"].items():
        for pred, res in ((labels["reranked"], v), (f"(extra) {labels.get('alt')}", v.get("alt"))):
            for sub in ("all", "trusted") if res else ():
                m = res[sub]
                rows.append([lab, pred, "all" if sub == "all" else "trusted only", m["n"], _fmt(m["accuracy"]),
                             _fmt(m["precision"]), _fmt(m["recall"]), f"{m['tp']}/{m['fp']}/{m['fn']}/{m['tn']}"])
    return _table(["map", "predicted by", "poses", "n", "accuracy", "precision", "recall", "TP/FP/FN/TN"], rows, md)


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
             f"Grasps from the <b>synthetic</b> detector (<code>binpick_core.ranking.detector</code>; the thesis's network is not "
             f"available): {p['scenes']} scenes (seeds {p['scene_seeds']}), {p['scene_kw']}. Generated "
             f"{html.escape(p['date'])} in {p['wall_time_s']:.0f} s (git {html.escape(p['git_head'])}, planning code "
             f"{html.escape(p['planning_code'])}).</p>"]
    parts += ["<h2>Fig 8.10: mean cost of the first 10 grasps per quadrant</h2>",
              "<p class='note'>Stacked φ3 (path length), φ4 (planning time), φ5 (execution time), averaged over the "
              "grasps of finite cost; grey: the number of unreachable (∞) grasps among the first 10. The re-ranked "
              f"list (by the {html.escape(_labels(res)['reranked'])}) is on the left of each pair, as in the thesis; "
              "the tables add the other ranker's first 10 as an extra row when the map carries its cell.</p>",
              "<h3>Scene 0</h3>", img("fig810_scene0"), fig810_table(res["fig810"]["scene0"], False, _labels(res)),
              f"<h3>All {p['scenes']} scenes pooled</h3>", img("fig810_all"), fig810_table(res["fig810"]["all"], False, _labels(res)),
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
                  gt_table(gt, False, _labels(res)["reranked"]), img("ground_truth"),
                  "<p class='note'>Why first tries fail: planned success of every attempt by the map's verdict on its "
                  "matched test grasp (successes of the map's repetitions).</p>", diagnostics_table(gt, False)]
    if res.get("validation"):
        val = res["validation"]
        parts += ["<h2>Map validation: predicted vs planned reachability</h2>",
                  f"<p class='note'>{val['n']} random held-out poses in the bin (uniform over the inner bottom, "
                  "1.5–6.5 cm above it, approach within 30° of straight down, uniform spin), each planned once "
                  f"({p['planner']}, {p['time_limit']} s). Positive = reachable. Planned reachable rate "
                  f"{val['base_rate']:.3f}. 'trusted only': the poses each map vouches for (inside the region, "
                  "φ1 ≤ tolerance).</p>", validation_table(val, False, _labels(res)), img("validation"),
                  "<p class='note'>By how far the pose's rotation is from its matched test grasp (φ2):</p>",
                  phi2_table(val, False)]
    parts.append("</body></html>")
    with open(path, "w") as f:
        f.write("\n".join(parts))


def summary_md(res: dict) -> str:
    p = res["provenance"]
    out = [f"Map: {p['map_label']}, {p['planner']}/{p['objective']}/{p['region']}, sweep {p['sweep_id']}, "
           f"time limit {p['time_limit']} s; {p['scenes']} synthetic scenes; re-ranked by the "
           f"{_labels(res)['reranked']}; settings {json.dumps(p['settings'])}; "
           f"git {p['git_head']}, planning code {p['planning_code']}.",
           "", "### Fig 8.10, scene 0", "", fig810_table(res["fig810"]["scene0"], True, _labels(res)), "",
           f"### Fig 8.10, {p['scenes']} scenes pooled", "", fig810_table(res["fig810"]["all"], True, _labels(res)), ""]
    if res.get("ground_truth"):
        gt = res["ground_truth"]
        out += [f"### Ground truth ({gt['n_episodes']} episodes, {gt['n_plans']} plans)", "", gt_table(gt, True, _labels(res)["reranked"]), "",
                f"McNemar p (first try) = {gt['summary']['first_try']['mcnemar_p']:.2g}; attempt outcomes "
                f"{gt['outcomes']}", "", diagnostics_table(gt, True), ""]
    if res.get("validation"):
        val = res["validation"]
        out += [f"### Map validation ({val['n']} held-out poses, planned reachable {val['base_rate']:.3f}, "
                f"majority baseline accuracy {val['majority_baseline_accuracy']:.3f})", "",
                validation_table(val, True, _labels(res)), "", phi2_table(val, True), ""]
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
