"""Automated bin placement from a path-reachability map (seed §7.4).

The thesis placed the bin by hand: pick the level with the highest average path reachability (Table 7.2:
z = 0), cover its most reachable patch with the bin's area and move the bin away from the robot base "to
minimize its impact on possible collisions with the end-effector" (§7.4.1). Here the same decisions are
made by explicit rules:

**Level.** The level (grid index ``iz``) whose map rows have the highest mean reachability — the thesis's
"highest average" (Table 7.2, the *Total* column of the merged map). Ties go to the higher level
(binpick_core/reachability/levels.py, with the level map the score interpolates).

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

The result converts to a ``regions.<name>`` config (``type: bin`` with ``center``/``yaw``/``inner``) and to a
``cell.bin`` override (as command-line overrides: ``results.place``); :func:`bin_transform`
(binpick_core/geometry.py) gives the transform from the current placement to the new one (Eq 8.1–8.3) that
carries the detector's grasps along. Table 7.3 / B.1 (per-orientation reachability): binpick_core/reachability/orientation_tables.py. Moving the bin does
not move the table under it: override ``cell.obstacles`` too when the bin leaves the table.

No Ray/Hydra here; tables are pyarrow tables or plain column dicts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from .. import BinpickError
from ..cell.overlaps import OVERLAP_TOL
from ..geometry import bin_transform, rot_z  # noqa: F401  (bin_transform: placement.bin_transform in docs)
from .levels import LevelMap, best_level, highest_level, level_averages  # noqa: F401  (best_level: docs)
from .orientation_tables import DEFAULT_ORIENTATIONS, orientation_table  # noqa: F401  (orientation_table: docs)
from ..typed import Float, Int, from_dict, section

DEFAULT_INNER = (0.26, 0.36)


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

    def to_dict(self) -> dict:
        return {"center": list(map(float, self.center)), "yaw": float(self.yaw), "yaw_deg": math.degrees(self.yaw),
                "inner": list(map(float, self.inner)), "score": self.score, "base_distance": self.base_distance,
                "level_z": self.level_z, "level_iz": self.level_iz, "method": self.method,
                "candidates": self.candidates, "feasible": self.feasible, "rule": self.rule, "params": self.params}


RULE = ("score = mean path reachability over the bin's inner rectangle ({method}); feasible iff the whole "
        "rectangle is mapped and its nearest point is >= {min_base_distance:.3f} m from the base z axis; best "
        "score wins, and among placements within {tie_tol:g} percentage points of it the one farthest from the "
        "base (then higher score, then smaller |yaw|)")


Metres = Annotated[Float, Field(ge=0)]


@section(path="placement")
class PlacementSettings:
    """The bin placement search (:func:`place_bin`'s keyword arguments; the rule: the module doc)."""
    inner: Annotated[tuple[Annotated[Float, Field(gt=0)], ...], Field(min_length=2, max_length=2)] = Field(
        DEFAULT_INNER, description="the bin's inner rectangle, short × long side [m]")
    min_base_distance: Metres = Field(0.30, description="the rectangle's nearest point at least this far from the "
                                                        "base z axis [m]")
    tie_tol: Annotated[Float, Field(ge=0)] = Field(0.5, description="scores within this many percentage points "
                                                                    "of the best tie (the farthest wins)")
    step: Annotated[Float, Field(gt=0)] = Field(0.01, description="centre grid step [m]")
    yaw_step_deg: Annotated[Float, Field(gt=0, le=180)] = Field(5.0, description="yaw step over [−90°, 90°) [°]")
    yaws: tuple[Float, ...] | None = Field(None, description="the yaws to try [rad] (null: by yaw_step_deg)")
    samples: Annotated[tuple[Annotated[Int, Field(ge=1)], ...], Field(min_length=2, max_length=2)] = Field(
        (7, 10), description="interp: the rectangle's sample grid, short × long side")
    method: Literal["interp", "points"] = Field("interp", description="interp (bilinear interpolation at the "
                                                                      "samples) or points (the map's points "
                                                                      "inside the rectangle)")
    grasp_height: Metres = Field(0.035, description="the level's grasps this far above the bin's inner bottom [m]")


def place_bin(level: LevelMap, **settings) -> Placement:
    """Search centre and yaw of the bin's inner rectangle on one level (see the module doc for the rule);
    ``settings`` those of :class:`PlacementSettings`."""
    s = from_dict(PlacementSettings, settings, "placement")
    inner, min_base_distance, tie_tol, step, yaw_step_deg, yaws, samples, method, grasp_height = (
        s.inner, s.min_base_distance, s.tie_tol, s.step, s.yaw_step_deg, s.yaws, s.samples, s.method,
        s.grasp_height)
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
        iz = highest_level(levels)["iz"]
    lm = LevelMap.from_map(table, planner, objective, region, iz)
    return place_bin(lm, **kw), levels


# ---- the placed bin in its cell -------------------------------------------------------------------------
def check_bin(cell, q, tol: float = OVERLAP_TOL) -> dict:
    """The enabled bin of a built cell against every obstacle (signed distance, coal) and against the robot and
    tool at joint configuration ``q`` (exact meshes, no allowed-collision matrix: the bin is new to the cell).

    Returns ``obstacles`` / ``robot``: per other object the nearest bin part and signed distance [m] (< −tol:
    penetration); ``collisions``: the (bin part, object, distance) that collide; ``support``: the box obstacle
    under the bin floor's centre whose top is nearest below it, with the gap [m] (None when nothing is under it)."""
    import coal
    import pinocchio as pin

    from ..cell.overlaps import signed_distance
    spec = cell.spec
    if not spec.bin.enabled:
        raise BinpickError("cell.bin.enabled: the cell has no bin to check")
    gm = cell.mesh_model
    gd = pin.GeometryData(gm)
    pin.updateGeometryPlacements(cell.model, cell.model.createData(), gm, gd, np.asarray(q, float))
    objs = list(gm.geometryObjects)
    bin_names = {s.name for s in spec.bin.shapes()}
    tf = lambda i: coal.Transform3s(gd.oMg[i].rotation, gd.oMg[i].translation)  # noqa: E731
    bins = [i for i, go in enumerate(objs) if go.name in bin_names]
    near = {"obstacles": {}, "robot": {}}
    collisions = []
    for j, other in enumerate(objs):
        if other.name in bin_names:
            continue
        kind = "obstacles" if j in cell.environment else "robot"  # world obstacles and scene objects
        for i in bins:
            if kind == "robot":  # mesh distances are unsigned; the boolean query decides collision
                d = float(coal.distance(objs[i].geometry, tf(i), other.geometry, tf(j), coal.DistanceRequest(),
                                        coal.DistanceResult()))
                hit = coal.collide(objs[i].geometry, tf(i), other.geometry, tf(j), coal.CollisionRequest(),
                                   coal.CollisionResult()) > 0
                d = min(d, 0.0) if hit else max(d, 0.0)
            else:  # the cell's own check of fixed bodies (binpick_core.cell.overlaps)
                d = signed_distance(objs[i].geometry, gd.oMg[i], other.geometry, gd.oMg[j])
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
        if o.link is not None or o.type != "box" or abs(o.rpy[0]) > 1e-12 or abs(o.rpy[1]) > 1e-12:
            continue
        local = rot_z(o.rpy[2])[:2, :2].T @ (np.asarray(b.center[:2]) - np.asarray(o.xyz[:2]))
        if np.all(np.abs(local) <= np.asarray(o.dims[:2]) / 2 + 1e-12):
            top = o.xyz[2] + o.dims[2] / 2
            if top <= floor + tol and (support is None or floor - top < support["gap"]):
                support = {"obstacle": o.name, "top_z": float(top), "gap": float(floor - top)}
    return {"obstacles": {k: {"part": p, "distance": d} for k, (p, d) in near["obstacles"].items()},
            "robot": {k: {"part": p, "distance": d} for k, (p, d) in near["robot"].items()},
            "collisions": collisions, "support": support}
