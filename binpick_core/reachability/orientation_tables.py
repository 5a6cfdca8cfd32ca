"""Table 7.3 / B.1 of the seed thesis: per test orientation, the % of a level's points where it is path
reachable, per box (voxel) and in total, with a description of each orientation (tilts, spin, approach vector,
the side the gripper comes from)."""

from __future__ import annotations

import math

import numpy as np

from ..typed import from_dict, to_dict
from .grasps import Orientations, orientation_set
from .levels import _reachable, _select, best_level
from .map import recorded_regions, table_config

DEFAULT_ORIENTATIONS = to_dict(Orientations())  # (their home: grasps.Orientations)


# ---- Table 7.3 / B.1: per-orientation reachability -------------------------------------------------------
def orientation_params(table=None, region=None, orientations=None) -> dict:
    """The region's orientation set: given, else from the map's ``config`` metadata, else the default."""
    if orientations:
        return dict(orientations)
    regs = recorded_regions(table_config(table)) if table is not None else {}
    r = regs.get(region) if region else (next(iter(regs.values())) if len(regs) == 1 else None)
    return to_dict(r.orientations) if r is not None else dict(DEFAULT_ORIENTATIONS)


def describe_orientations(orientations: dict | None = None) -> list[dict]:
    """Per orientation id (the order of ``grasps.orientation_set``): tilts about base x / y, spin, the approach
    vector (tool z, into the part) and where the gripper comes from."""
    o = to_dict(from_dict(Orientations, orientations, "orientations"))
    tilts, tilt = int(o["tilts"]), float(o["tilt_deg"])
    spins = [float(s) for s in o["spins_deg"]]
    R = orientation_set(tilt, tilts, tuple(spins))
    angles = np.linspace(-tilt, tilt, tilts) if tilts > 1 else np.zeros(1)
    out = []
    for k, Rk in enumerate(R):
        ia, rest = divmod(k, tilts * len(spins))
        ib, ig = divmod(rest, len(spins))
        a, b, g = float(angles[ia]), float(angles[ib]), spins[ig]
        v = Rk[:, 2]
        tilt_from_down = math.degrees(math.acos(max(-1.0, min(1.0, -v[2]))))
        if tilt_from_down < 1e-6:
            src = "from above"
        else:  # the gripper moves along v, so it comes from the side -v points to
            parts = []
            for comp, pos, neg in ((-v[0], "+x", "-x"), (-v[1], "+y", "-y")):
                if abs(comp) > 1e-6:
                    parts.append(pos if comp > 0 else neg)
            src = "from above, " + " ".join(parts) + " side"
        desc = ("straight down" if a == 0 and b == 0 else f"tilt {a:+.0f}° about x, {b:+.0f}° about y") + \
            f", spin {g:.0f}°"
        out.append({"orientation_id": k, "tilt_x_deg": a, "tilt_y_deg": b, "spin_deg": g,
                    "tilt_from_down_deg": tilt_from_down, "approach": [float(x) for x in v], "comes": src,
                    "description": desc})
    return out


def orientation_table(table, planner=None, objective=None, region=None, iz="best", orientations=None,
                      per_box_table=None) -> tuple[list[dict], str]:
    """Table 7.3 / B.1: per orientation id, % of the level's points where it is path reachable, per box (voxel)
    and in total. ``iz``: a level index, ``"best"`` (the thesis's optimal level, :func:`best_level`) or None (all
    levels). Totals come from ``table`` (the merged map); per-box numbers from ``per_box_table`` when given (the
    unmerged saturated rows, so a face shared by two boxes counts in both, as in the thesis), else ``table``.
    Returns (rows, markdown)."""
    if iz == "best":
        iz = best_level(table, planner, objective, region)["iz"]
    desc = describe_orientations(orientation_params(table, region, orientations))

    def per_orientation(t):
        c, sel = _select(t, planner, objective, region)
        if iz is not None:
            sel = sel & (np.asarray(c["iz"]) == iz)
        return c, sel, _reachable(c), np.asarray(c["orientation_id"]), np.asarray(c.get("box", np.zeros(len(sel))))

    c, sel, reach, oid, _ = per_orientation(table)
    cb, selb, reachb, oidb, boxb = per_orientation(per_box_table if per_box_table is not None else table)
    boxes = sorted(set(boxb[selb].tolist()))
    rows = []
    for d in desc:
        k = d["orientation_id"]
        s = sel & (oid == k)
        if not s.any():
            continue
        r = dict(d)
        r["points"] = int(s.sum())
        r["total_pct"] = float(100.0 * reach[s].mean())
        for b in boxes:
            sb = selb & (oidb == k) & (boxb == b)
            r[f"box{b}_pct"] = float(100.0 * reachb[sb].mean()) if sb.any() else float("nan")
        rows.append(r)
    head = ["id", "approach", "comes", *[f"box {b} %" for b in boxes], "total %"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        vals = [str(r["orientation_id"]), r["description"], r["comes"],
                *[_fmt(r[f"box{b}_pct"]) for b in boxes], _fmt(r["total_pct"])]
        lines.append("| " + " | ".join(vals) + " |")
    return rows, "\n".join(lines)


def _fmt(v, nd=1) -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{nd}f}"
