"""Automated bin placement from a path-reachability map (seed §7.4, Eq 8.1–8.3, Table 7.3 / B.1).

The thesis placed the bin by hand: pick the level with the highest average path reachability (Table 7.2:
z = 0), cover its most reachable patch with the bin's area and move the bin away from the robot base "to
minimize its impact on possible collisions with the end-effector" (§7.4.1). Here the same decisions are
made by explicit rules:

**Level.** The level (grid index ``iz``) whose map rows have the highest mean reachability — the thesis's
"highest average" (Table 7.2, the *Total* column of the merged map). Ties go to the higher level.

**Score of a placement.** A placement is the pose (centre x, y and yaw about base z) of the bin's inner
rectangle (``inner`` = short × long side, default 0.26 × 0.36 m, Fig 7.25) on that level. Its score is the
mean path reachability [%] the bin would cover:

* ``method="interp"`` (default): the level map (per point: % of its orientations reachable, Eq 7.2) is
  interpolated bilinearly at ``samples`` cell-centred points of the rectangle (default 7 × 10, the thesis's
  grid of upright parts, §7.5.1), and averaged. Independent of the map's resolution, so a coarse map
  (the thesis's 0.2 m workspace grid) still ranks placements smoothly.
* ``method="points"``: the mean over the map's own grid points inside the rectangle (at least one).

**Feasible placements.** The whole inner rectangle must lie in the mapped area (its corners and every sample
point interpolate from mapped points only — no extrapolation), and the **keep-away rule** must hold: the
rectangle's nearest point to the base's z axis (a corner or an edge point) is at least ``min_base_distance``
(default 0.30 m) away.

**Choice.** The feasible placement with the best score; among all placements within ``tie_tol``
percentage points (default 0.5) of the best, the one whose nearest point is *farthest* from the base (the
thesis moved the bin away from the base while it kept its coverage), then the higher score, then the
smaller |yaw|. The search is exhaustive over centres on a ``step`` grid (default 0.01 m) and yaws in
[−90°, 90°) in ``yaw_step`` steps (default 5°; the rectangle is symmetric under a half turn).

**Height.** Test grasps of a ``type: bin`` region lie ``grasp_height`` (the region's ``height``, 0.035 m)
above the inner bottom, so the bin's inner-bottom centre goes to z = level z − grasp_height.

The result converts to a ``regions.<name>`` config (``type: bin`` with ``center``/``yaw``/``inner``), to a
``cell.bin`` override and to Hydra command-line overrides; :func:`bin_transform` gives the transform from the
current placement to the new one (Eq 8.1–8.3) that carries the detector's grasps along. Moving the bin does
not move the table under it: override ``cell.obstacles`` too when the bin leaves the table.

No Ray/Hydra here; tables are pyarrow tables or plain column dicts.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from . import BinpickError
from .geometry import bin_transform, rot_z, transform_grasp  # noqa: F401  (Eq 8.1–8.3: placement.bin_transform in docs)

DEFAULT_INNER = (0.26, 0.36)
DEFAULT_ORIENTATIONS = {"tilt_deg": 30.0, "tilts": 3, "spins_deg": [0.0, 120.0, 240.0]}
ROUND = 6  # decimals for grouping grid coordinates [m]


# ---- tables ---------------------------------------------------------------------------------------------
def _columns(table, names) -> dict:
    """Columns of a pyarrow table or a dict of sequences as numpy arrays."""
    if hasattr(table, "column_names"):
        return {k: table[k].to_numpy(zero_copy_only=False) for k in names if k in table.column_names}
    return {k: np.asarray(table[k]) for k in names if k in table}


def _metadata(table) -> dict:
    meta = getattr(getattr(table, "schema", None), "metadata", None) or {}
    return {k.decode() if isinstance(k, bytes) else k: v.decode() if isinstance(v, bytes) else v
            for k, v in meta.items()}


def _reachable(c: dict) -> np.ndarray:
    if "reachable" in c:
        return np.asarray(c["reachable"], bool)
    if "success_count" in c:
        return np.asarray(c["success_count"]) > 0
    raise BinpickError("map: needs a 'reachable' (or 'success_count') column")


def _select(table, planner=None, objective=None, region=None) -> tuple[dict, np.ndarray]:
    names = ["planner", "objective", "region", "ix", "iy", "iz", "box", "x", "y", "z", "orientation_id",
             "reachable", "success_count", "ik_exists", "ik_collision_free"]
    c = _columns(table, names)
    n = len(c["x"])
    sel = np.ones(n, bool)
    for k, v in (("planner", planner), ("objective", objective), ("region", region)):
        if v is not None and k in c:
            sel &= c[k] == v
    if not sel.any():
        raise BinpickError(f"map: no rows for planner={planner!r}, objective={objective!r}, region={region!r}")
    return c, sel


def level_averages(table, planner=None, objective=None, region=None, value: str = "reachable") -> list[dict]:
    """Per level (iz): mean z and 100·mean(value) over the level's rows, highest level first."""
    c, sel = _select(table, planner, objective, region)
    v = _reachable(c) if value == "reachable" else np.asarray(c[value], bool)
    iz = np.asarray(c["iz"]) if "iz" in c else np.zeros(len(v), int)
    out = []
    for k in sorted(set(iz[sel].tolist())):
        s = sel & (iz == k)
        out.append({"iz": int(k), "z": float(np.mean(np.asarray(c["z"], float)[s])), "points": int(s.sum()),
                    "mean": float(100.0 * v[s].mean())})
    return sorted(out, key=lambda r: -r["z"])


def best_level(table, planner=None, objective=None, region=None) -> dict:
    """The thesis's rule (§7.4, Table 7.2): the level with the highest average reachability; ties → higher z."""
    levels = level_averages(table, planner, objective, region)
    return max(levels, key=lambda r: (round(r["mean"], 9), r["z"]))


# ---- the level map --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LevelMap:
    """A regular grid of per-point reachability [%] on one level: ``values[i, j]`` at ``(xs[i], ys[j])``,
    NaN where the grid has no mapped point."""
    xs: np.ndarray
    ys: np.ndarray
    values: np.ndarray
    z: float = 0.0
    iz: int | None = None

    @staticmethod
    def from_points(x, y, value, z: float = 0.0, iz: int | None = None) -> "LevelMap":
        """Rows (x, y, value): value is a bool (one orientation) or a %; averaged per (x, y) point; bools → %."""
        x, y = np.round(np.asarray(x, float), ROUND), np.round(np.asarray(y, float), ROUND)
        v = np.asarray(value)
        v = 100.0 * v.astype(float) if v.dtype == bool else v.astype(float)
        xs, xi = np.unique(x, return_inverse=True)
        ys, yi = np.unique(y, return_inverse=True)
        s = np.zeros((len(xs), len(ys)))
        n = np.zeros_like(s)
        np.add.at(s, (xi.ravel(), yi.ravel()), v)
        np.add.at(n, (xi.ravel(), yi.ravel()), 1)
        vals = np.full_like(s, np.nan)
        vals[n > 0] = s[n > 0] / n[n > 0]
        return LevelMap(xs, ys, vals, float(z), iz)

    @staticmethod
    def from_map(table, planner=None, objective=None, region=None, iz=None, value: str = "reachable") -> "LevelMap":
        """One level of a map table (``iz=None``: the best level by :func:`best_level`)."""
        if iz is None:
            iz = best_level(table, planner, objective, region)["iz"]
        c, sel = _select(table, planner, objective, region)
        sel = sel & (np.asarray(c["iz"]) == iz)
        if not sel.any():
            raise BinpickError(f"map: no rows at level iz={iz}")
        v = _reachable(c) if value == "reachable" else np.asarray(c[value], bool)
        return LevelMap.from_points(np.asarray(c["x"])[sel], np.asarray(c["y"])[sel], v[sel],
                                    float(np.mean(np.asarray(c["z"], float)[sel])), int(iz))

    @property
    def mean(self) -> float:
        """Mean over the mapped points [%]."""
        return float(np.nanmean(self.values))

    def _axis(self, grid, p):
        """Lower index and weight of the upper neighbour per coordinate; NaN weight outside the axis."""
        if len(grid) == 1:
            ok = np.abs(p - grid[0]) <= 1e-9
            return np.zeros(p.shape, int), np.where(ok, 0.0, np.nan)
        tol = 1e-9
        i = np.clip(np.searchsorted(grid, p, side="right") - 1, 0, len(grid) - 2)
        w = (p - grid[i]) / (grid[i + 1] - grid[i])
        w = np.where((p < grid[0] - tol) | (p > grid[-1] + tol), np.nan, np.clip(w, 0.0, 1.0))
        return i, w

    def interpolate(self, px, py) -> np.ndarray:
        """Bilinear interpolation; NaN outside the grid or where a neighbour with non-zero weight is unmapped."""
        px, py = np.asarray(px, float), np.asarray(py, float)
        i, wx = self._axis(self.xs, px)
        j, wy = self._axis(self.ys, py)
        V = self.values
        i1 = np.minimum(i + 1, len(self.xs) - 1)
        j1 = np.minimum(j + 1, len(self.ys) - 1)
        out = np.zeros(px.shape)
        bad = ~(np.isfinite(wx) & np.isfinite(wy))
        wx0, wy0 = np.nan_to_num(wx), np.nan_to_num(wy)
        for ii, jj, w in ((i, j, (1 - wx0) * (1 - wy0)), (i1, j, wx0 * (1 - wy0)),
                          (i, j1, (1 - wx0) * wy0), (i1, j1, wx0 * wy0)):
            v = V[ii, jj]
            used = w > 1e-12
            bad |= used & ~np.isfinite(v)
            out += np.where(used, np.nan_to_num(v) * w, 0.0)
        return np.where(bad, np.nan, out)

    def extent(self):
        return float(self.xs[0]), float(self.xs[-1]), float(self.ys[0]), float(self.ys[-1])


# ---- placements -----------------------------------------------------------------------------------------
def rect_corners(center_xy, yaw: float, inner) -> np.ndarray:
    """(4, 2) corners counter-clockwise from (−w/2, −l/2), as ``BinSpec.corners``."""
    w, l = inner
    local = np.array([[-w / 2, -l / 2], [w / 2, -l / 2], [w / 2, l / 2], [-w / 2, l / 2]])
    return local @ rot_z(yaw)[:2, :2].T + np.asarray(center_xy, float)[:2]


def rect_distance_to_origin(center_xy, yaw: float, inner) -> float:
    """Distance from the base z axis (x = y = 0) to the nearest point of the rectangle (0 if it covers it)."""
    local = rot_z(yaw)[:2, :2].T @ (-np.asarray(center_xy, float)[:2])
    d = np.maximum(np.abs(local) - np.asarray(inner, float) / 2, 0.0)
    return float(np.linalg.norm(d))


def _sample_offsets(inner, samples) -> np.ndarray:
    w, l = inner
    ns, nl = int(samples[0]), int(samples[1])
    xs = -w / 2 + (np.arange(ns) + 0.5) * w / ns
    ys = -l / 2 + (np.arange(nl) + 0.5) * l / nl
    return np.array(np.meshgrid(xs, ys, indexing="ij")).reshape(2, -1).T


@dataclass(frozen=True)
class Placement:
    center: tuple  # inner-bottom centre (x, y, z) in the base frame
    yaw: float  # rad, bin x (short side) from base x
    inner: tuple
    score: float  # mean path reachability covered [%]
    base_distance: float  # m, nearest point of the inner rectangle to the base z axis
    level_z: float
    level_iz: int | None
    method: str
    candidates: int = 0
    feasible: int = 0
    rule: str = ""
    params: dict = field(default_factory=dict)

    def corners(self) -> np.ndarray:
        """Inner-bottom corners (4 × 3), ordered as ``BinSpec.corners``."""
        c = rect_corners(self.center, self.yaw, self.inner)
        return np.column_stack([c, np.full(4, self.center[2])])

    def cell_bin(self) -> dict:
        """``cell.bin`` override (merged over the cell's bin: walls etc. stay)."""
        return {"center": [float(v) for v in self.center], "yaw": float(self.yaw),
                "inner": [float(v) for v in self.inner]}

    def region(self, counts=(14, 20), height: float | None = None, orientations: dict | None = None) -> dict:
        """A ``regions.<name>`` config: ``type: bin`` with the new pose (independent of the cell's bin)."""
        h = self.params.get("grasp_height", 0.035) if height is None else height
        return {"type": "bin", **self.cell_bin(), "counts": [int(counts[0]), int(counts[1])], "height": float(h),
                "orientations": dict(orientations or DEFAULT_ORIENTATIONS)}

    def overrides(self, region_name: str = "placed", counts=(14, 20)) -> list[str]:
        """Hydra command-line overrides that put the cell's bin here (enabled) and map the new bin area as region
        ``region_name``. ``++`` (add or override): the cell presets do not spell out ``cell.bin``, so a plain
        ``cell.bin.yaw=…`` is refused by Hydra. Obstacles (the table) are not moved."""
        b = self.cell_bin()
        r = self.region(counts)
        return ["++cell.bin.enabled=true", f"++cell.bin.center=[{','.join(f'{v:.6f}' for v in b['center'])}]",
                f"++cell.bin.yaw={b['yaw']:.9f}",
                f"++cell.bin.inner=[{','.join(f'{v:.6f}' for v in b['inner'])}]",
                f"++regions.{region_name}={_hydra_value(r)}", f"sweep.regions=[{region_name}]"]

    def to_dict(self) -> dict:
        return {"center": list(map(float, self.center)), "yaw": float(self.yaw), "yaw_deg": math.degrees(self.yaw),
                "inner": list(map(float, self.inner)), "score": self.score, "base_distance": self.base_distance,
                "level_z": self.level_z, "level_iz": self.level_iz, "method": self.method,
                "candidates": self.candidates, "feasible": self.feasible, "rule": self.rule, "params": self.params}


def _hydra_value(v) -> str:
    if isinstance(v, dict):
        return "{" + ",".join(f"{k}:{_hydra_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(_hydra_value(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(round(v, 9))
    return str(v)


RULE = ("score = mean path reachability over the bin's inner rectangle ({method}); feasible iff the whole "
        "rectangle is mapped and its nearest point is >= {min_base_distance:.3f} m from the base z axis; best "
        "score wins, and among placements within {tie_tol:g} percentage points of it the one farthest from the "
        "base (then higher score, then smaller |yaw|)")


def place_bin(level: LevelMap, inner=DEFAULT_INNER, min_base_distance: float = 0.30, tie_tol: float = 0.5,
              step: float = 0.01, yaw_step_deg: float = 5.0, yaws=None, samples=(7, 10), method: str = "interp",
              grasp_height: float = 0.035) -> Placement:
    """Search centre and yaw of the bin's inner rectangle on one level (see the module doc for the rule)."""
    if method not in ("interp", "points"):
        raise BinpickError(f"placement.method: {method!r} is not one of interp, points")
    inner = tuple(float(v) for v in inner)
    if len(inner) != 2 or min(inner) <= 0:
        raise BinpickError(f"placement.inner: two positive side lengths, got {inner}")
    if not step > 0:
        raise BinpickError(f"placement.step: must be > 0, got {step}")
    if yaws is None:
        n = max(1, int(round(180.0 / yaw_step_deg)))
        yaws = np.deg2rad(-90.0 + np.arange(n) * 180.0 / n)
    yaws = np.asarray(yaws, float)
    x0, x1, y0, y1 = level.extent()
    cx = np.arange(x0, x1 + 1e-9, step)
    cy = np.arange(y0, y1 + 1e-9, step)
    CX, CY = np.meshgrid(cx, cy, indexing="ij")
    CX, CY = CX.ravel(), CY.ravel()
    offsets = _sample_offsets(inner, samples)
    half = np.asarray(inner) / 2
    if method == "points":
        finite = np.isfinite(level.values)
        GX, GY = np.meshgrid(level.xs, level.ys, indexing="ij")
        gx, gy, gv = GX[finite], GY[finite], level.values[finite]
    best = []  # (score, dist, yaw, cx, cy) of every feasible candidate
    for a in yaws:
        R = rot_z(a)[:2, :2]
        corners = rect_corners((0, 0), a, inner)
        cc = level.interpolate(CX[:, None] + corners[None, :, 0], CY[:, None] + corners[None, :, 1])
        ok = np.all(np.isfinite(cc), axis=1)
        # distance of the base axis to the rectangle, vectorized
        loc = np.stack([-CX, -CY], 1) @ R  # R^T (0 - c)
        dist = np.linalg.norm(np.maximum(np.abs(loc) - half, 0.0), axis=1)
        ok &= dist >= min_base_distance - 1e-12
        if not ok.any():
            continue
        idx = np.flatnonzero(ok)
        if method == "interp":
            off = offsets @ R.T
            v = level.interpolate(CX[idx, None] + off[None, :, 0], CY[idx, None] + off[None, :, 1])
            good = np.all(np.isfinite(v), axis=1)
            score = np.where(good, np.nanmean(np.where(np.isfinite(v), v, 0.0), axis=1), np.nan)
        else:
            rel = np.stack([gx[None, :] - CX[idx, None], gy[None, :] - CY[idx, None]], -1) @ R  # bin frame
            inside = np.all(np.abs(rel) <= half + 1e-9, axis=-1)
            n_in = inside.sum(1)
            score = np.where(n_in > 0, (inside * gv[None, :]).sum(1) / np.maximum(n_in, 1), np.nan)
        keep = np.isfinite(score)
        for k, s in zip(idx[keep], score[keep]):
            best.append((float(s), float(dist[k]), float(a), float(CX[k]), float(CY[k])))
    rule = RULE.format(method="bilinear interpolation at a {}x{} sample grid".format(*samples) if method == "interp"
                       else "map points inside the rectangle", min_base_distance=min_base_distance, tie_tol=tie_tol)
    params = {"inner": list(inner), "min_base_distance": min_base_distance, "tie_tol": tie_tol, "step": step,
              "yaws": len(yaws), "samples": list(samples), "method": method, "grasp_height": grasp_height}
    n_cand = len(CX) * len(yaws)
    if not best:
        raise BinpickError(f"placement: no feasible placement of a {inner[0]} x {inner[1]} m bin on level "
                           f"z = {level.z:+.3f} (map x {x0:.2f}..{x1:.2f}, y {y0:.2f}..{y1:.2f}) at >= "
                           f"{min_base_distance} m from the base; lower placement.min_base_distance or map a "
                           f"larger region")
    arr = np.array(best)
    top = arr[:, 0].max()
    tied = arr[arr[:, 0] >= top - tie_tol - 1e-9]
    order = np.lexsort((np.abs(tied[:, 2]), -tied[:, 0], -np.round(tied[:, 1], 9)))
    s, d, a, x, y = (float(v) for v in tied[order[0]])
    x, y = round(x, 9), round(y, 9)  # centres are on the step grid; drop the arange round-off
    return Placement(center=(x, y, round(float(level.z - grasp_height), 9)), yaw=a, inner=inner, score=s, base_distance=d,
                     level_z=level.z, level_iz=level.iz, method=method, candidates=n_cand, feasible=len(arr),
                     rule=rule, params=params)


def place_from_map(table, planner=None, objective=None, region=None, iz=None, **kw) -> tuple[Placement, list[dict]]:
    """Best level (thesis rule) of a map's (planner, objective, region), then :func:`place_bin` on it.
    Returns the placement and the per-level averages."""
    levels = level_averages(table, planner, objective, region)
    if iz is None:
        iz = max(levels, key=lambda r: (round(r["mean"], 9), r["z"]))["iz"]
    lm = LevelMap.from_map(table, planner, objective, region, iz)
    return place_bin(lm, **kw), levels


# ---- Table 7.3 / B.1: per-orientation reachability -------------------------------------------------------
def orientation_params(table=None, region=None, orientations=None) -> dict:
    """The region's orientation set: given, else from the map's ``config`` metadata, else the default."""
    if orientations:
        return dict(orientations)
    meta = _metadata(table) if table is not None else {}
    if "config" in meta:
        try:
            cfg = json.loads(meta["config"])
            regs = cfg.get("regions") or {}
            r = regs.get(region) if region else (next(iter(regs.values())) if len(regs) == 1 else None)
            if r and r.get("orientations"):
                return dict(r["orientations"])
        except (ValueError, AttributeError):
            pass
    return dict(DEFAULT_ORIENTATIONS)


def describe_orientations(orientations: dict | None = None) -> list[dict]:
    """Per orientation id (the order of ``grasps.orientation_set``): tilts about base x / y, spin, the approach
    vector (tool z, into the part) and where the gripper comes from."""
    from .grasps import orientation_set
    o = dict(DEFAULT_ORIENTATIONS, **(orientations or {}))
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


# ---- the placed bin in its cell -------------------------------------------------------------------------
CONTACT_TOL = 1e-6  # m: a bin resting on the table touches it (signed distance ~0); deeper is a collision


def check_bin(cell, q, tol: float = CONTACT_TOL) -> dict:
    """The enabled bin of a built cell against every obstacle (signed distance, coal) and against the robot and
    tool at joint configuration ``q`` (exact meshes, no allowed-collision matrix: the bin is new to the cell).

    Returns ``obstacles`` / ``robot``: per other object the nearest bin part and signed distance [m] (< −tol:
    penetration); ``collisions``: the (bin part, object, distance) that collide; ``support``: the box obstacle
    under the bin floor's centre whose top is nearest below it, with the gap [m] (None when nothing is under it)."""
    import coal
    import pinocchio as pin
    spec = cell.spec
    if not spec.bin.enabled:
        raise BinpickError("cell.bin.enabled: the cell has no bin to check")
    gm = cell.mesh_model
    gd = pin.GeometryData(gm)
    pin.updateGeometryPlacements(cell.model, cell.model.createData(), gm, gd, np.asarray(q, float))
    objs = list(gm.geometryObjects)
    bin_names = {s.name for s in spec.bin.shapes()}
    obstacle_names = {o.name for o in spec.obstacles}
    tf = lambda i: coal.Transform3s(gd.oMg[i].rotation, gd.oMg[i].translation)  # noqa: E731
    bins = [i for i, go in enumerate(objs) if go.name in bin_names]
    near = {"obstacles": {}, "robot": {}}
    collisions = []
    for j, other in enumerate(objs):
        if other.name in bin_names:
            continue
        kind = "obstacles" if other.name in obstacle_names else "robot"
        for i in bins:
            res = coal.DistanceResult()
            d = float(coal.distance(objs[i].geometry, tf(i), other.geometry, tf(j), coal.DistanceRequest(), res))
            if kind == "robot":  # mesh distances are unsigned; the boolean query decides collision
                hit = coal.collide(objs[i].geometry, tf(i), other.geometry, tf(j), coal.CollisionRequest(),
                                   coal.CollisionResult()) > 0
                d = min(d, 0.0) if hit else max(d, 0.0)
            else:
                hit = d < -tol
            key = other.name
            if key not in near[kind] or d < near[kind][key][1]:
                near[kind][key] = (objs[i].name, d)
            if hit:
                collisions.append((objs[i].name, other.name, d))
    b = spec.bin
    floor = b.center[2] - b.floor_thickness
    support = None
    for o in spec.obstacles:
        if o.type != "box" or abs(o.rpy[0]) > 1e-12 or abs(o.rpy[1]) > 1e-12:
            continue
        local = rot_z(o.rpy[2])[:2, :2].T @ (np.asarray(b.center[:2]) - np.asarray(o.xyz[:2]))
        if np.all(np.abs(local) <= np.asarray(o.dims[:2]) / 2 + 1e-12):
            top = o.xyz[2] + o.dims[2] / 2
            if top <= floor + tol and (support is None or floor - top < support["gap"]):
                support = {"obstacle": o.name, "top_z": float(top), "gap": float(floor - top)}
    return {"obstacles": {k: {"part": p, "distance": d} for k, (p, d) in near["obstacles"].items()},
            "robot": {k: {"part": p, "distance": d} for k, (p, d) in near["robot"].items()},
            "collisions": collisions, "support": support}
