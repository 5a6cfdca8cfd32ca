"""Chapter 8.1's figures: how the planners and objectives compare on a sweep (see ``results.thesis``).

=====================  ==========================================================================================
``reachability_bars``   Fig 8.1: total % path reachability per planner × objective (per region)
``metric_boxplots``     Fig 8.2: box plots of path length / planning time / execution time (rows: planners, one box
                        per objective; the per-grasp means of the saturated map, equal axes per column)
``exec_vs_length``      Fig 8.4: execution time vs path length per path, least-squares line, lower envelope (the
                        lower convex hull) and the kinematic lower bound t ≥ f(L/√n) of our time parameterization
``histograms``          Fig 8.8: histograms of the per-grasp means, linear (top) and logarithmic (bottom)
=====================  ==========================================================================================
"""

from __future__ import annotations

import math

import numpy as np

from binpick_core.reachability.map import group_mask, table_columns, table_config
from results.figures import _plt
from results.thesis import (METRICS, Artifact, _boxplot, _default_group, _obj_key, _save, best_planner, groups,
                            planner_stats)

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
    (``binpick_core.planning.metrics``), with per-joint limits ``vmax``/``amax`` (arrays over the planned joints, or one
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
    from tasks.spec import SweepRecord
    record = SweepRecord.of_map(m) if table_config(m) else None
    joints = record.spec.resolved_cell.get("joints") if record is not None else None
    if joints:
        planned = [j for j in joints if j["planned"]]
        return np.array([j["velocity"] for j in planned]), np.array([j["acceleration"] for j in planned])
    return math.pi, math.pi  # a map without a record of its joints: the thesis's 180 °/s and 180 °/s²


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
