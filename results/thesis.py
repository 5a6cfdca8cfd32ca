"""The figures and tables of the seed thesis's chapters 7–8, from a sweep's map and attempts.

Every function takes the map table (``map.parquet``, one row per test grasp per (planner, objective, region))
and/or the attempts table (``results.reduce.load_attempts``, one row per planning attempt) and returns an
:class:`Artifact`: a PNG written with matplotlib's Agg backend (``path``) or a table (``rows`` = list of dicts,
``markdown``), plus ``data``: the numbers drawn (bar heights, medians, fits, averages), so callers and tests can
check them.

=====================  ==========================================================================================
``reachability_bars``   Fig 8.1: total % path reachability per planner × objective (per region)
``metric_boxplots``     Fig 8.2: box plots of path length / planning time / execution time (rows: planners, one box
                        per objective; the per-grasp means of the saturated map, equal axes per column)
``exec_vs_length``      Fig 8.4: execution time vs path length per path, least-squares line, lower envelope (the
                        lower convex hull) and the kinematic lower bound t ≥ f(L/√n) of our time parameterization
``histograms``          Fig 8.8: histograms of the per-grasp means, linear (top) and logarithmic (bottom)
``nondeterminism``      Fig 7.13/7.14: successes per repetition — histogram and box plot with mean and median
``saturation``          Fig 7.26: reachability after the first repetition vs after all, heatmaps with averages
``level_table``         Table 7.2: per level, % reachable in the left voxel (box 1), right voxel (box 0), total
``ik_vs_path``          Fig 7.21: the path-reachability map next to the IK map of the same level
``combined_levels``     Fig 7.20: per-level heatmaps of the merged map (``results.figures.level_heatmaps``)
``orientation_table``   Table 7.3 / B.1: % reachable per orientation (per voxel and total) on the best level
``placement_study``     §7.4: automated bin placement on the best level (``binpick_core.placement``) + its figure
``best_planner``        §8.1: the planner and objective chosen by a stated rule from the numbers
=====================  ==========================================================================================

The pseudo-planner ``IK`` (IK-only maps) has no paths: it is left out of the path-metric figures.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from binpick_core.map import group_mask, table_columns, table_config
from results.figures import _plt, draw_heatmap, level_grid

IK = "IK"
OBJECTIVE_ORDER = ["length", "clearance", "work", "statecost"]  # the thesis's order (Fig 8.1, 8.2)
METRICS = [("path_length", "path length [rad]"), ("planning_time", "planning time [s]"),
           ("execution_time", "execution time [s]")]


@dataclass
class Artifact:
    title: str
    caption: str = ""
    path: str | None = None  # PNG (figures)
    paths: list = field(default_factory=list)  # several PNGs (Fig 7.20)
    rows: list | None = None  # tables
    markdown: str | None = None
    data: dict = field(default_factory=dict)


# ---- helpers --------------------------------------------------------------------------------------------
def _obj_key(o):
    return (OBJECTIVE_ORDER.index(o) if o in OBJECTIVE_ORDER else len(OBJECTIVE_ORDER), o)


def groups(m, region=None, include_ik=False) -> list[tuple]:
    """(planner, objective, region) groups of a map or attempts table, objectives in the thesis's order."""
    c = table_columns(m, ["planner", "objective", "region"])
    g = set(zip(c["planner"], c["objective"], c["region"]))
    g = [k for k in g if (region is None or k[2] == region) and (include_ik or k[0] != IK)]
    return sorted(g, key=lambda k: (k[2], k[0], _obj_key(k[1])))


def regions(m) -> list[str]:
    return sorted(set(table_columns(m, ["region"])["region"].tolist()))


def _save(fig, out):
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    fig.savefig(out, dpi=100)
    _plt().close(fig)
    return out


def _boxplot(ax, data, labels, **kw):
    """``ax.boxplot`` with tick labels on matplotlib < 3.9 (``labels``) and ≥ 3.9 (``tick_labels``)."""
    try:
        return ax.boxplot(data, tick_labels=labels, **kw)
    except TypeError:
        return ax.boxplot(data, labels=labels, **kw)


def _default_group(m, region=None):
    b = best_planner(m, region)
    return b.data["planner"], b.data["objective"], b.data["region"]


# ---- §8.1: best planner and objective --------------------------------------------------------------------
def planner_stats(m, region=None) -> list[dict]:
    """Per (planner, objective, region), IK pseudo-planner excluded: reachability and the path metrics of the
    reachable grasps (medians and means of the per-grasp means)."""
    c = table_columns(m)
    rows = []
    for p, o, r in groups(m, region):
        s = group_mask(c, p, o, r)
        reach = c["reachable"][s].astype(bool)
        row = {"planner": p, "objective": o, "region": r, "grasps": int(s.sum()), "reachable": int(reach.sum()),
               "reachability_pct": float(100 * reach.mean()), "ik_pct": float(100 * c["ik_exists"][s].astype(bool).mean())}
        for k, _ in METRICS:
            v = c[k][s][reach].astype(float)
            v = v[np.isfinite(v)]
            row[f"median_{k}"] = float(np.median(v)) if v.size else float("nan")
            row[f"mean_{k}"] = float(np.mean(v)) if v.size else float("nan")
        rows.append(row)
    return rows


BEST_RULE = ("highest total path reachability; planner/objective pairs within {tol:g} percentage points of the "
             "best count as tied and are ranked by the lowest median execution time, then the lowest median "
             "planning time, then the lowest median path length")


def best_planner(m, region=None, tol_pp: float = 0.5) -> Artifact:
    """The thesis chose RRTConnect + clearance (§8.1) by weighing reachability (all within 95–96 %) against the
    box plots. Our stated rule: :data:`BEST_RULE`. With several regions and no ``region``, the region with most
    test grasps is used."""
    rows = planner_stats(m, region)
    if not rows:
        raise ValueError("best_planner: the map has no path-planner rows (only the IK pseudo-planner)")
    if region is None:
        sizes = {}
        for r in rows:
            sizes[r["region"]] = max(sizes.get(r["region"], 0), r["grasps"])
        region = max(sorted(sizes), key=lambda k: sizes[k])
        rows = [r for r in rows if r["region"] == region]
    top = max(r["reachability_pct"] for r in rows)

    def key(r):
        nanbig = lambda v: v if math.isfinite(v) else math.inf  # noqa: E731
        return (nanbig(r["median_execution_time"]), nanbig(r["median_planning_time"]),
                nanbig(r["median_path_length"]), r["planner"], _obj_key(r["objective"]))

    tied = [r for r in rows if r["reachability_pct"] >= top - tol_pp - 1e-12]
    best = min(tied, key=key)
    for r in rows:
        r["tied"] = r in tied
        r["chosen"] = r is best
    rule = BEST_RULE.format(tol=tol_pp)
    head = ["planner", "objective", "reachable %", "median exec [s]", "median plan [s]", "median length [rad]", ""]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in sorted(rows, key=lambda r: (-r["reachability_pct"],) + key(r)):
        lines.append(f"| {r['planner']} | {r['objective']} | {r['reachability_pct']:.2f} | "
                     f"{r['median_execution_time']:.3f} | {r['median_planning_time']:.3f} | "
                     f"{r['median_path_length']:.3f} | {'**chosen**' if r['chosen'] else ('tied' if r['tied'] else '')} |")
    return Artifact(title="Best planner and objective (§8.1)",
                    caption=f"Chosen for region {region}: {best['planner']} + {best['objective']}. Rule: {rule}.",
                    rows=rows, markdown="\n".join(lines),
                    data={"planner": best["planner"], "objective": best["objective"], "region": region,
                          "rule": rule, "tol_pp": tol_pp})


# ---- Fig 8.1 ---------------------------------------------------------------------------------------------
def reachability_bars(m, out: str, region=None) -> Artifact:
    """Fig 8.1: one bar per planner × objective (per region subplot), total % path reachability of the map; the
    y axis is zoomed on the bars as in the thesis (95–96 %)."""
    plt = _plt()
    stats = planner_stats(m, region)
    if not stats:
        raise ValueError("reachability_bars: no path-planner rows")
    regs = sorted({r["region"] for r in stats})
    fig, axes = plt.subplots(1, len(regs), figsize=(max(6.5, 1.1 * len(stats) / len(regs) + 2.5) * len(regs), 4.4),
                             squeeze=False)
    heights = {}
    cmap = plt.get_cmap("tab10")
    objs = sorted({r["objective"] for r in stats}, key=_obj_key)
    for ax, reg in zip(axes[0], regs):
        rs = [r for r in stats if r["region"] == reg]
        labels = [f"{r['planner']}\n{r['objective']}" for r in rs]
        vals = [r["reachability_pct"] for r in rs]
        bars = ax.bar(range(len(rs)), vals, color=[cmap(objs.index(r["objective"]) % 10) for r in rs],
                      edgecolor="black", linewidth=0.5)
        for b, r in zip(bars, rs):
            heights[(r["planner"], r["objective"], r["region"])] = float(b.get_height())
            ax.text(b.get_x() + b.get_width() / 2, b.get_height(), f"{b.get_height():.2f}", ha="center",
                    va="bottom", fontsize=8)
        lo, hi = min(vals), max(vals)
        pad = max(0.5, 0.3 * (hi - lo))
        ax.set_ylim(max(0.0, lo - pad), min(100.0, hi + pad) + (0.25 * pad if hi + pad >= 100 else 0))
        ax.set_xticks(range(len(rs)))
        ax.set_xticklabels(labels, fontsize=8)
        ax.set_ylabel("path reachability [%]")
        ax.set_title(f"region {reg}", fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle("Total path reachability per planner and objective (Fig 8.1)", fontsize=10)
    fig.tight_layout()
    _save(fig, out)
    return Artifact(title="Fig 8.1: total path reachability", path=out,
                    caption="Bar height = % of the region's test grasps that are path reachable (OR over repetitions);"
                            " note the zoomed y axis.",
                    rows=stats, data={"heights": heights})


# ---- Fig 8.2 ---------------------------------------------------------------------------------------------
def metric_boxplots(m, out: str, region=None) -> Artifact:
    """Fig 8.2: rows = planners, columns = path length / planning time / execution time, one box per objective,
    over the reachable grasps' mean values (the saturated map). Equal axes per column. Median line, box = quartiles,
    whiskers 1.5 IQR, outliers as red '+' (MATLAB's boxplot, as the thesis)."""
    plt = _plt()
    c = table_columns(m)
    gs = groups(m, region)
    if not gs:
        raise ValueError("metric_boxplots: no path-planner rows")
    if region is None:
        region = best_planner(m).data["region"]
        gs = [g for g in gs if g[2] == region]
    planners = sorted({g[0] for g in gs})
    objs = sorted({g[1] for g in gs}, key=_obj_key)
    fig, axes = plt.subplots(len(planners), 3, figsize=(12, 2.8 * len(planners) + 0.6), squeeze=False,
                             sharey="col")
    stats = {}
    for i, p in enumerate(planners):
        for j, (k, label) in enumerate(METRICS):
            ax = axes[i, j]
            data, names = [], []
            for o in objs:
                s = group_mask(c, p, o, region) & c["reachable"].astype(bool)
                v = c[k][s].astype(float)
                v = v[np.isfinite(v)]
                data.append(v if v.size else np.array([np.nan]))
                names.append(o)
                if v.size:
                    q1, med, q3 = np.percentile(v, [25, 50, 75])
                    stats[(p, o, k)] = {"median": float(med), "q1": float(q1), "q3": float(q3), "n": int(v.size),
                                        "mean": float(v.mean())}
            _boxplot(ax, data, names, sym="r+", medianprops={"color": "red"}, boxprops={"color": "tab:blue"},
                     whiskerprops={"color": "tab:blue", "linestyle": "--"})
            ax.tick_params(axis="x", labelsize=8)
            if i == 0:
                ax.set_title(label, fontsize=10)
            if j == 0:
                ax.set_ylabel(p, fontsize=10)
            ax.grid(axis="y", alpha=0.3)
    fig.suptitle(f"Path metrics of the reachable test grasps per planner and objective, region {region} (Fig 8.2)",
                 fontsize=11)
    fig.tight_layout()
    _save(fig, out)
    return Artifact(title="Fig 8.2: box plots of path length, planning time and execution time", path=out,
                    caption="Per-grasp means over the successful repetitions; rows are planners, one box per objective.",
                    data={"stats": stats, "region": region})


# ---- Fig 8.4 ---------------------------------------------------------------------------------------------
def lower_hull(x, y) -> np.ndarray:
    """Lower convex hull (monotone chain) of the points, left to right: the lower envelope of the cloud."""
    pts = sorted(set(zip(np.asarray(x, float).tolist(), np.asarray(y, float).tolist())))
    hull = []
    for p in pts:
        while len(hull) >= 2 and ((hull[-1][0] - hull[-2][0]) * (p[1] - hull[-2][1])
                                  - (hull[-1][1] - hull[-2][1]) * (p[0] - hull[-2][0])) <= 0:
            hull.pop()
        hull.append(p)
    return np.array(hull)


def min_execution_time(L, nq: int = 6, vmax=math.pi, amax=math.pi) -> np.ndarray:
    """The fastest possible execution of a path of joint-space length L under our parameterization
    (``binpick_core.metrics``), with per-joint limits ``vmax``/``amax`` (arrays over the planned joints, or one
    value for ``nq`` joints). A straight segment in direction u (unit) runs at path speed ≤ min_j vmax_j/|u_j|
    ≤ ‖vmax‖ and path acceleration ≤ ‖amax‖, so it takes at least the rest-to-rest trapezoid time f(L) with
    V = ‖vmax‖, A = ‖amax‖; f is concave with f(0) = 0, so splitting a path into segments only adds time.
    (Equal limits v, a: V = v√nq, A = a√nq, the bound of a path whose joints all move L/√nq.)"""
    V = float(np.linalg.norm(vmax)) if np.ndim(vmax) else vmax * math.sqrt(nq)
    A = float(np.linalg.norm(amax)) if np.ndim(amax) else amax * math.sqrt(nq)
    L = np.asarray(L, float)
    return np.where(L >= V * V / A, L / V + V / A, 2.0 * np.sqrt(np.maximum(L, 0) / A))


def _robot_limits(m):
    """The planned joints' velocity and acceleration limits from the map's resolved cell (``_cell.joints``);
    maps from before per-joint limits: their single ``max_velocity``/``max_acceleration``, else 180 °/s, 180 °/s²."""
    cfg = table_config(m)
    joints = (cfg.get("_cell") or {}).get("joints")
    if joints:
        planned = [j for j in joints if j["planned"]]
        return np.array([j["velocity"] for j in planned]), np.array([j["acceleration"] for j in planned])
    rob = (cfg.get("cell") or {}).get("robot") or {}
    return float(rob.get("max_velocity", math.pi)), float(rob.get("max_acceleration", math.pi))


def exec_vs_length(source, out: str, region=None, planner=None, objective=None, nq: int = 6,
                   limits=None) -> Artifact:
    """Fig 8.4: execution time vs path length, one panel per (planner, objective) (rows planners, columns
    objectives); every successful attempt when ``source`` is the attempts table, the per-grasp means when it is
    the map. Blue: the least-squares line; red: the lower envelope (lower convex hull); grey dashed: the kinematic
    lower bound :func:`min_execution_time` (the robot's limits from the map config, else 180 °/s and 180 °/s²).
    ``region=None``: the first region (sorted) with path-planner rows."""
    plt = _plt()
    c = table_columns(source)
    ok = (c["outcome"] == "success") if "outcome" in c else c["reachable"].astype(bool)
    gs = [g for g in groups(source, region) if (planner is None or g[0] == planner)
          and (objective is None or g[1] == objective)]
    if not gs:
        raise ValueError("exec_vs_length: no path-planner rows")
    if region is None:
        region = gs[0][2]
        gs = [g for g in gs if g[2] == region]
    vmax, amax = limits or _robot_limits(source)
    planners = sorted({g[0] for g in gs})
    objs = sorted({g[1] for g in gs}, key=_obj_key)
    fig, axes = plt.subplots(len(planners), len(objs), figsize=(max(6.0, 4.2 * len(objs)), 3.6 * len(planners)),
                             squeeze=False)
    fits = {}
    for i, p in enumerate(planners):
        for j, o in enumerate(objs):
            ax = axes[i, j]
            s = group_mask(c, p, o, region) & ok
            L, T = c["path_length"][s].astype(float), c["execution_time"][s].astype(float)
            f = np.isfinite(L) & np.isfinite(T)
            L, T = L[f], T[f]
            ax.scatter(L, T, s=6, alpha=0.5, color="black", label="paths")
            fit = {"n": int(L.size)}
            if L.size >= 2 and np.ptp(L) > 0:
                a, b = np.polyfit(L, T, 1)
                pred = a * L + b
                ss = float(((T - T.mean()) ** 2).sum())
                r2 = 1 - float(((T - pred) ** 2).sum()) / ss if ss > 0 else 1.0
                xx = np.linspace(0, L.max() * 1.05, 50)
                ax.plot(xx, a * xx + b, color="tab:blue", label=f"fit t = {a:.3f}·L + {b:.3f} (R² {r2:.2f})")
                hull = lower_hull(L, T)
                ax.plot(hull[:, 0], hull[:, 1], color="red", lw=1.4, label="lower envelope")
                ax.plot(xx, min_execution_time(xx, nq, vmax, amax), color="grey", ls="--", lw=1,
                        label="kinematic bound")
                fit.update(slope=float(a), intercept=float(b), r2=r2, envelope=hull.tolist(),
                           min_margin=float(np.min(T - min_execution_time(L, nq, vmax, amax))))
            fits[(p, o)] = fit
            ax.set_title(f"{p} / {o} ({L.size} paths)", fontsize=9)
            ax.set_xlabel("path length [rad]")
            ax.set_ylabel("execution time [s]")
            ax.legend(fontsize=6, loc="upper left")
            ax.grid(alpha=0.3)
    fig.suptitle(f"Execution time vs path length, region {region} (Fig 8.4)", fontsize=11)
    fig.tight_layout()
    _save(fig, out)
    return Artifact(title="Fig 8.4: execution time vs path length", path=out,
                    caption="Not a linear relation: a lower envelope bounds how fast a path of a given length can be "
                            "run (joint speed/acceleration limits).", data={"fits": fits, "region": region})


# ---- Fig 8.8 ---------------------------------------------------------------------------------------------
def _skew(v):
    v = np.asarray(v, float)
    s = v.std()
    return float(((v - v.mean()) ** 3).mean() / s ** 3) if v.size > 2 and s > 0 else float("nan")


def histograms(m, out: str, planner=None, objective=None, region=None, bins: int = 30) -> Artifact:
    """Fig 8.8: histograms of the per-grasp mean path length, planning time and execution time of one
    (planner, objective, region) — top row linear, bottom row on a logarithmic axis with log-spaced bins. The
    data's skewness per row shows why Eq 8.5 normalizes logarithms."""
    plt = _plt()
    if planner is None or objective is None or region is None:
        p, o, r = _default_group(m, region)
        planner, objective, region = planner or p, objective or o, region or r
    c = table_columns(m)
    s = group_mask(c, planner, objective, region) & c["reachable"].astype(bool)
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.5))
    skew = {}
    for j, (k, label) in enumerate(METRICS):
        v = c[k][s].astype(float)
        v = v[np.isfinite(v)]
        axes[0, j].hist(v, bins=bins, color="tab:blue", edgecolor="white")
        axes[0, j].set_xlabel(label)
        pos = v[v > 0]
        if pos.size:
            lb = np.logspace(np.log10(pos.min()), np.log10(pos.max()) + 1e-9, bins + 1)
            axes[1, j].hist(pos, bins=lb, color="tab:green", edgecolor="white")
        axes[1, j].set_xscale("log")
        axes[1, j].set_xlabel(label + " (log scale)")
        skew[k] = {"linear": _skew(v), "log": _skew(np.log(pos)) if pos.size else float("nan"), "n": int(v.size)}
        axes[0, j].set_title(f"skewness {skew[k]['linear']:.2f}", fontsize=9)
        axes[1, j].set_title(f"skewness of log {skew[k]['log']:.2f}", fontsize=9)
    axes[0, 0].set_ylabel("test grasps")
    axes[1, 0].set_ylabel("test grasps")
    fig.suptitle(f"Per-grasp mean metrics, {planner} / {objective} / {region} (Fig 8.8)", fontsize=11)
    fig.tight_layout()
    _save(fig, out)
    return Artifact(title="Fig 8.8: histograms, linear and logarithmic", path=out,
                    caption="Top: linear scale (right skew). Bottom: logarithmic scale, closer to a normal "
                            "distribution.", data={"skewness": skew, "group": (planner, objective, region)})


# ---- Fig 7.13 / 7.14 -------------------------------------------------------------------------------------
def successes_per_rep(attempts, planner, objective, region) -> tuple[np.ndarray, np.ndarray]:
    """(reps, number of successful attempts in each repetition) of one group."""
    c = table_columns(attempts, ["planner", "objective", "region", "rep", "outcome"])
    s = group_mask(c, planner, objective, region)
    reps = np.unique(c["rep"][s])
    ok = c["outcome"] == "success"
    return reps, np.array([int((s & ok & (c["rep"] == k)).sum()) for k in reps])


def nondeterminism(attempts, out: str, planner=None, objective=None, region=None, m=None) -> Artifact:
    """Fig 7.13 (histogram of the number of paths found per repetition) and Fig 7.14 (its box plot with mean and
    median marked) for one group; needs ≥ 2 repetitions. Default group: the one with most repetitions (ties: the
    best planner of ``m`` if given, else the first)."""
    plt = _plt()
    if planner is None or objective is None or region is None:
        cands = groups(attempts, region)
        nrep = {g: len(successes_per_rep(attempts, *g)[0]) for g in cands}
        pref = _default_group(m, region) if m is not None else None
        g = max(cands, key=lambda k: (nrep[k], k == pref))
        planner, objective, region = planner or g[0], objective or g[1], region or g[2]
    reps, counts = successes_per_rep(attempts, planner, objective, region)
    if len(reps) < 2:
        raise ValueError(f"nondeterminism: needs >= 2 repetitions, {planner}/{objective}/{region} has {len(reps)}")
    c = table_columns(attempts, ["planner", "objective", "region", "rep"])
    per_rep = int((group_mask(c, planner, objective, region) & (c["rep"] == reps[0])).sum())
    mean, median = float(counts.mean()), float(np.median(counts))
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [2, 1]})
    lo, hi = counts.min(), counts.max()
    a1.hist(counts, bins=np.arange(lo - 0.5, hi + 1.5, max(1, int(math.ceil((hi - lo + 1) / 40)))),
            color="tab:blue", edgecolor="white")
    from matplotlib.ticker import MaxNLocator
    if hi - lo < 6:  # (nearly) identical repetitions: show the bar as a bar, not as the whole axis
        a1.set_xlim(lo - 5, hi + 5)
    a1.xaxis.set_major_locator(MaxNLocator(integer=True))
    a1.yaxis.set_major_locator(MaxNLocator(integer=True))
    a1.set_xlabel(f"paths found in one repetition (of {per_rep} test grasps)")
    a1.set_ylabel("occurrences")
    a1.set_title(f"Fig 7.13: {len(reps)} repetitions", fontsize=10)
    _boxplot(a2, [counts], [planner], sym="r+", medianprops={"color": "red"})
    a2.plot([1], [mean], marker="D", color="green", label=f"mean {mean:.1f}")
    a2.plot([], [], color="red", label=f"median {median:.1f}")
    a2.legend(fontsize=8)
    a2.set_ylabel("paths found")
    a2.set_title("Fig 7.14", fontsize=10)
    fig.suptitle(f"Non-deterministic planning: {planner} / {objective} / {region}", fontsize=11)
    fig.tight_layout()
    _save(fig, out)
    return Artifact(title="Fig 7.13 / 7.14: non-determinism of the planner", path=out,
                    caption=f"Successes per repetition over the same {per_rep} test grasps: mean {mean:.1f}, "
                            f"median {median:.1f}, min {lo}, max {hi}.",
                    data={"counts": counts.tolist(), "reps": reps.tolist(), "mean": mean, "median": median,
                          "std": float(counts.std()), "attempts_per_rep": per_rep,
                          "group": (planner, objective, region)})


# ---- Fig 7.26 --------------------------------------------------------------------------------------------
def saturation(attempts, out: str, planner=None, objective=None, region=None, first: int = 1, iz=None,
               weights=None, m=None) -> Artifact:
    """Fig 7.26: the map after the first ``first`` repetition(s) (OR over reps < first) next to the map after all
    repetitions, as heatmaps of one level (default: the best level of the full map), with the region's average
    path reachability of each (overlapping boxes merged by the reducer)."""
    import pyarrow.compute as pc

    from binpick_core.placement import best_level
    from binpick_core.reduce import build_map
    plt = _plt()
    if planner is None or objective is None or region is None:
        p, o, r = _default_group(m, region) if m is not None else groups(attempts, region)[0]
        planner, objective, region = planner or p, objective or o, region or r
    a = attempts.filter(pc.and_(pc.and_(pc.equal(attempts["planner"], planner),
                                        pc.equal(attempts["objective"], objective)),
                                pc.equal(attempts["region"], region)))
    nrep = len(set(a["rep"].to_pylist()))
    if nrep <= first:
        raise ValueError(f"saturation: needs more than {first} repetition(s), the group has {nrep}")
    w = weights or {}
    m1 = build_map(a.filter(pc.less(a["rep"], first)), w)
    mn = build_map(a, w)
    if iz is None:
        iz = best_level(mn, planner, objective, region)["iz"]
    avg1 = float(100 * np.mean(m1["reachable"].to_numpy(zero_copy_only=False)))
    avgn = float(100 * np.mean(mn["reachable"].to_numpy(zero_copy_only=False)))
    g1, gn = level_grid(m1, planner, objective, region, iz), level_grid(mn, planner, objective, region, iz)
    fig, axes = plt.subplots(1, 2, figsize=(2 * max(3.5, 0.42 * g1.shape[1] + 1.5), max(3.2, 0.42 * g1.shape[0] + 1.4)))
    draw_heatmap(axes[0], g1, f"{first} repetition{'s' if first > 1 else ''}: average {avg1:.2f} %")
    im = draw_heatmap(axes[1], gn, f"{nrep} repetitions: average {avgn:.2f} %")
    fig.colorbar(im, ax=list(axes), shrink=0.8)
    fig.suptitle(f"Saturation over repetitions, {planner} / {objective} / {region}, level iz={iz} (Fig 7.26)",
                 fontsize=10)
    _save(fig, out)
    return Artifact(title="Fig 7.26: one repetition vs all repetitions", path=out,
                    caption=f"Average path reachability {avg1:.2f} % after {first} repetition(s), {avgn:.2f} % after "
                            f"{nrep} (OR over repetitions).",
                    data={"avg_first": avg1, "avg_all": avgn, "first": first, "repetitions": nrep, "iz": int(iz),
                          "level_first": float(np.nanmean(g1)), "level_all": float(np.nanmean(gn)),
                          "group": (planner, objective, region)})


# ---- Table 7.2 -------------------------------------------------------------------------------------------
def level_table(m, attempts, planner=None, objective=None, region=None) -> Artifact:
    """Table 7.2: per level, average path reachability of the left voxel (box 1) and the right voxel (box 0),
    each over all its own test grasps (a face shared by both boxes counts in both: unmerged saturated attempts),
    and of the total merged map (shared grasps once — so the total is not the mean of left and right)."""
    import pyarrow.compute as pc

    from binpick_core.reduce import saturate
    if planner is None or objective is None or region is None:
        p, o, r = _default_group(m, region)
        planner, objective, region = planner or p, objective or o, region or r
    c = table_columns(m)
    s = group_mask(c, planner, objective, region)
    boxes_cfg = ((table_config(m).get("regions") or {}).get(region) or {}).get("boxes")
    a = attempts.filter(pc.and_(pc.and_(pc.equal(attempts["planner"], planner),
                                        pc.equal(attempts["objective"], objective)),
                                pc.equal(attempts["region"], region)))
    sat = table_columns(saturate(a), ["box", "iz", "z", "success_count"])
    boxes = sorted(set(sat["box"].tolist()))
    if len(boxes) != 2 or (boxes_cfg is not None and len(boxes_cfg) != 2):
        raise ValueError(f"level_table: needs a boxes region with 2 boxes, {region} has {len(boxes)}")
    rows = []
    for iz in sorted(set(c["iz"][s].tolist())):
        t = s & (c["iz"] == iz)
        row = {"iz": int(iz), "z": float(np.mean(c["z"][t].astype(float)))}
        for name, b in (("left", 1), ("right", 0)):
            u = (sat["box"] == b) & (sat["iz"] == iz)
            row[f"{name}_pct"] = float(100 * (sat["success_count"][u] > 0).mean()) if u.any() else float("nan")
        row["total_pct"] = float(100 * c["reachable"][t].astype(bool).mean())
        row["grasps"] = int(t.sum())
        rows.append(row)
    rows.sort(key=lambda r: -r["z"])
    lines = ["| level z [m] | left (box 1) [%] | right (box 0) [%] | total [%] |", "|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['z']:+.3f} | {r['left_pct']:.2f} | {r['right_pct']:.2f} | {r['total_pct']:.2f} |")
    return Artifact(title="Table 7.2: average path reachability per level, left/right voxel and total",
                    caption=f"{planner} / {objective} / {region}. Total over the merged map (the shared face once).",
                    rows=rows, markdown="\n".join(lines), data={"group": (planner, objective, region)})


# ---- Fig 7.21 --------------------------------------------------------------------------------------------
def ik_vs_path(m, out: str, planner=None, objective=None, region=None, iz=None) -> Artifact:
    """Fig 7.21: the path-reachability map (a) next to the IK map (b) of one level (default: the best level). The
    IK map of the thesis ignores collisions: ``ik_exists`` (a branch inside the joint limits). When the sweep ran
    the ``IK`` pseudo-planner, its collision-free IK map is drawn as a third panel."""
    from binpick_core.placement import best_level
    plt = _plt()
    if planner is None or objective is None or region is None:
        p, o, r = _default_group(m, region)
        planner, objective, region = planner or p, objective or o, region or r
    if iz is None:
        iz = best_level(m, planner, objective, region)["iz"]
    c = table_columns(m, ["planner", "objective", "region", "iz", "z"])
    zlev = float(np.mean(c["z"][group_mask(c, planner, objective, region) & (c["iz"] == iz)].astype(float)))
    panels = [(f"(a) path reachability\n{planner} / {objective}", level_grid(m, planner, objective, region, iz))]
    panels.append(("(b) IK map\njoint limits, no collision check", level_grid(m, planner, objective, region, iz,
                                                                           "ik_exists")))
    ik_groups = [g for g in groups(m, region, include_ik=True) if g[0] == IK]
    if ik_groups:
        g = next((k for k in ik_groups if k[1] == objective), ik_groups[0])
        panels.append((f"(c) collision-free IK\n(planner {IK})", level_grid(m, IK, g[1], region, iz)))
    sh = panels[0][1].shape
    fig, axes = plt.subplots(1, len(panels), figsize=(len(panels) * max(4.2, 0.42 * sh[1] + 1.6),
                                                      max(3.6, 0.42 * sh[0] + 1.8)))
    avgs = {}
    for ax, (title, g) in zip(np.ravel(axes), panels):
        avgs[title] = float(np.nanmean(g))
        im = draw_heatmap(ax, g, f"{title}\naverage {avgs[title]:.1f} %")
    fig.colorbar(im, ax=list(np.ravel(axes)), shrink=0.8)
    fig.suptitle(f"Path reachability map vs IK map, region {region}, z = {zlev:+.3f} m (Fig 7.21)", fontsize=10)
    _save(fig, out)
    keys = list(avgs)
    return Artifact(title="Fig 7.21: path reachability map vs IK map", path=out,
                    caption="The path map is the more conservative estimate of the accessible workspace.",
                    data={"averages": avgs, "path_avg": avgs[keys[0]], "ik_avg": avgs[keys[1]],
                          "ik_free_avg": avgs[keys[2]] if len(keys) > 2 else None, "iz": int(iz), "z": zlev,
                          "group": (planner, objective, region)})


# ---- Fig 7.20 --------------------------------------------------------------------------------------------
def combined_levels(m, out_dir: str, planner=None, objective=None, region=None) -> Artifact:
    """Fig 7.20: per-level heatmaps of the merged map of one group (the sheet with all levels when > 1)."""
    import pyarrow.compute as pc

    from results.figures import level_heatmaps
    if planner is None or objective is None or region is None:
        p, o, r = _default_group(m, region)
        planner, objective, region = planner or p, objective or o, region or r
    sub = m.filter(pc.and_(pc.and_(pc.equal(m["planner"], planner), pc.equal(m["objective"], objective)),
                           pc.equal(m["region"], region)))
    paths = level_heatmaps(sub, out_dir)
    sheet = [p for p in paths if os.path.basename(p).startswith("levels_")]
    return Artifact(title="Fig 7.20: path reachability map, all levels", path=(sheet or paths)[0], paths=paths,
                    caption=f"{planner} / {objective} / {region}: % reachable orientations per point and level "
                            "(overlapping boxes merged, the best of coinciding test grasps kept).",
                    data={"group": (planner, objective, region), "levels": len(paths) - len(sheet)})


# ---- Table 7.3 / B.1 -------------------------------------------------------------------------------------
def orientation_table(m, attempts=None, planner=None, objective=None, region=None, iz="best") -> Artifact:
    """Table 7.3 / B.1 on the best level: per orientation, % path reachable per voxel (box) and in total."""
    import pyarrow.compute as pc

    from binpick_core import placement
    from binpick_core.reduce import saturate
    if planner is None or objective is None or region is None:
        p, o, r = _default_group(m, region)
        planner, objective, region = planner or p, objective or o, region or r
    per_box = None
    if attempts is not None:
        a = attempts.filter(pc.and_(pc.and_(pc.equal(attempts["planner"], planner),
                                            pc.equal(attempts["objective"], objective)),
                                    pc.equal(attempts["region"], region)))
        per_box = saturate(a)
    level = placement.best_level(m, planner, objective, region) if iz == "best" else None
    rows, md = placement.orientation_table(m, planner, objective, region, iz=iz, per_box_table=per_box)
    where = f"level z = {level['z']:+.3f} m" if level else ("all levels" if iz is None else f"level iz={iz}")
    return Artifact(title="Table 7.3 / B.1: path reachability per approach direction", rows=rows, markdown=md,
                    caption=f"{planner} / {objective} / {region}, {where}: % of the points where the orientation is "
                            "path reachable; 'comes' = the side the gripper approaches from.",
                    data={"group": (planner, objective, region), "level": level})


# ---- §7.4 placement --------------------------------------------------------------------------------------
def placement_study(m, out: str, planner=None, objective=None, region=None, current_bin=None, **kw) -> Artifact:
    """§7.4: the best level (highest average, Table 7.2 total), the automated bin placement on it
    (``binpick_core.placement.place_bin``; rule in its doc) and the Eq 8.1–8.3 transform from the current bin
    (``current_bin``: a BinSpec/dict; default the map config's cell bin). Figure: the level map in base
    coordinates with the current and the new bin, the base and the keep-away circle."""
    from matplotlib.patches import Circle, Polygon

    from binpick_core import placement
    from binpick_core.cell import BinSpec
    plt = _plt()
    if planner is None or objective is None or region is None:
        p, o, r = _default_group(m, region)
        planner, objective, region = planner or p, objective or o, region or r
    if current_bin is None:
        current_bin = BinSpec.from_dict((table_config(m).get("cell") or {}).get("bin"), "cell.bin")
    pl, levels = placement.place_from_map(m, planner, objective, region, **kw)
    tr = placement.bin_transform(current_bin, pl)
    lm = placement.LevelMap.from_map(m, planner, objective, region, pl.level_iz)
    fig, ax = plt.subplots(figsize=(7, 6))
    # the field the score uses: bilinear interpolation over the mapped area, with the map's points on top
    x0, x1, y0, y1 = lm.extent()
    fx = np.linspace(x0, x1, 241) if x1 > x0 else np.array([x0])
    fy = np.linspace(y0, y1, 241) if y1 > y0 else np.array([y0])
    FX, FY = np.meshgrid(fx, fy, indexing="ij")
    field_ = lm.interpolate(FX, FY)
    im = ax.imshow(field_.T, origin="lower", extent=(x0, x1, y0, y1), cmap="RdYlGn", vmin=0, vmax=100,
                   interpolation="nearest", aspect="equal")
    GX, GY = np.meshgrid(lm.xs, lm.ys, indexing="ij")
    ok = np.isfinite(lm.values)
    ax.scatter(GX[ok], GY[ok], s=10, c="black", zorder=3)
    if ok.sum() <= 400:
        for x, y, v in zip(GX[ok], GY[ok], lm.values[ok]):
            ax.annotate(f"{v:.0f}", (x, y), textcoords="offset points", xytext=(3, 3), fontsize=6)
    fig.colorbar(im, ax=ax, label="% reachable orientations (interpolated)")
    cur = placement._bin_like(current_bin)[0]
    ax.add_patch(Polygon(cur[:, :2], closed=True, fill=False, ec="black", ls="--", lw=1.5, label="current bin"))
    ax.add_patch(Polygon(pl.corners()[:, :2], closed=True, fill=False, ec="blue", lw=2.2,
                         label=f"new bin ({pl.score:.1f} %)"))
    ax.add_patch(Circle((0, 0), pl.params["min_base_distance"], fill=False, ec="grey", ls=":",
                        label=f"keep-away {pl.params['min_base_distance']:.2f} m"))
    ax.plot([0], [0], "k^", ms=8, label="robot base")
    r0 = pl.params["min_base_distance"]
    allx = np.r_[x0, x1, -r0, r0, cur[:, 0]]
    ally = np.r_[y0, y1, -r0, r0, cur[:, 1]]
    ax.set_xlim(allx.min() - 0.05, allx.max() + 0.05)
    ax.set_ylim(ally.min() - 0.05, ally.max() + 0.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (base frame)")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.12), ncol=4, frameon=False)
    ax.set_title(f"Bin placement on level z = {pl.level_z:+.3f} m, {planner}/{objective}/{region}", fontsize=10)
    fig.tight_layout()
    _save(fig, out)
    rows = [{"quantity": "level z [m] (best average)", "value": f"{pl.level_z:+.3f}"},
            {"quantity": "bin centre (inner bottom) [m]", "value": ", ".join(f"{v:.3f}" for v in pl.center)},
            {"quantity": "bin yaw [deg]", "value": f"{math.degrees(pl.yaw):.1f}"},
            {"quantity": "covered path reachability [%]", "value": f"{pl.score:.2f}"},
            {"quantity": "nearest bin point to base axis [m]", "value": f"{pl.base_distance:.3f}"},
            {"quantity": "Eq 8.1 alpha [deg]", "value": f"{tr['alpha_deg']:.2f}"},
            {"quantity": "Eq 8.2 p [m]", "value": ", ".join(f"{v:.3f}" for v in tr["p"])}]
    md = "| quantity | value |\n|---|---|\n" + "\n".join(f"| {r['quantity']} | {r['value']} |" for r in rows)
    return Artifact(title="§7.4: bin placement from the map", path=out, rows=rows, markdown=md,
                    caption=f"Rule: {pl.rule}.",
                    data={"placement": pl.to_dict(), "region_config": pl.region(), "cell_bin": pl.cell_bin(),
                          "overrides": pl.overrides(), "levels": levels, "transform": {
                              k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in tr.items()},
                          "group": (planner, objective, region)})
