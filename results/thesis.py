"""The seed thesis's chapters 7–8 from a sweep: the shared vocabulary and §8.1's choice of the best pair.

Every figure or table function (``results.thesis_ch7``, ``results.thesis_ch8``) takes the map table
(``map.parquet``, one row per test grasp per (planner, objective, region)) and/or the attempts table
(``results.reduce.load_attempts``, one row per planning attempt) and returns an :class:`Artifact`: a PNG written
with matplotlib's Agg backend (``path``) or a table (``rows`` = list of dicts, ``markdown``), plus ``data``: the
numbers drawn (bar heights, medians, fits, averages), so callers and tests can check them. Here:
``planner_stats`` and ``best_planner`` (§8.1: the planner and objective chosen by a stated rule from the numbers),
which the other chapters' functions use as their default group.

The pseudo-planner ``IK`` (IK-only maps) has no paths: it is left out of the path-metric figures.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from binpick_core.reachability.map import group_mask, table_columns
from results.figures import _plt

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
