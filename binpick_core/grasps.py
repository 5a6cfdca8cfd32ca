"""Test-grasp generators: points (box grids, bin grids) × an orientation set, with stable ids.

A test grasp is a TCP pose T (4×4, base frame) whose z axis is the approach direction (pointing into the
part). ``grasp_id = point_id · n_orientations + orientation_id``; point ids are row-major over the grid
indices (ix, iy, iz) and boxes are numbered in the order given, so ids are stable across runs.

Default orientation set (27 = 9 approach directions × 3 spins): start from "straight down" (tool x along base
x, tool z along −z), tilt the approach about base x and base y by {−30°, 0, +30°} each, then spin about the
approach axis by {0°, 120°, 240°} — the spin matters because our TCP sits off the flange axis (L-shaped
gripper), so the arm meets the same approach in different configurations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import BinpickError, check_keys, checked_number
from .geometry import rot_x, rot_y, rot_z

DOWN = np.diag([1.0, -1.0, -1.0])


def orientation_set(tilt_deg: float = 30.0, tilts: int = 3, spins_deg=(0.0, 120.0, 240.0)) -> np.ndarray:
    """(n, 3, 3) rotations: tilts × tilts approach directions × spins, in that nesting order."""
    if tilts < 1 or tilts % 2 == 0:
        raise BinpickError(f"region.orientations.tilts: must be an odd count ≥ 1 (so 0° is included), got {tilts}")
    if len(spins_deg) < 1:
        raise BinpickError("region.orientations.spins_deg: give at least one spin angle")
    angles = np.deg2rad(np.linspace(-tilt_deg, tilt_deg, tilts)) if tilts > 1 else np.zeros(1)
    out = []
    for a in angles:  # about base x
        for b in angles:  # about base y
            for g in np.deg2rad(np.asarray(spins_deg, float)):
                out.append(rot_x(a) @ rot_y(b) @ DOWN @ rot_z(g))
    return np.array(out)


@dataclass(frozen=True)
class Points:
    xyz: np.ndarray  # (n, 3) base frame
    index: np.ndarray  # (n, 3) grid indices ix, iy, iz (global over the region's boxes)
    box: np.ndarray  # (n,) which box (or 0 for a bin)


def box_grid(lo, hi, counts) -> tuple[np.ndarray, np.ndarray]:
    """Grid including both corners (the thesis: 6 points over 1 m), row-major (ix, iy, iz)."""
    lo, hi, counts = np.asarray(lo, float), np.asarray(hi, float), np.asarray(counts, int)
    if lo.shape != (3,) or hi.shape != (3,) or counts.shape != (3,):
        raise BinpickError("region.boxes: each box needs lo (3), hi (3) and counts (3)")
    if np.any(counts < 1):
        raise BinpickError(f"region.boxes.counts: every count must be ≥ 1, got {counts.tolist()}")
    axes = [np.linspace(lo[k], hi[k], counts[k]) if counts[k] > 1 else np.array([(lo[k] + hi[k]) / 2])
            for k in range(3)]
    idx = np.array(np.meshgrid(*[np.arange(c) for c in counts], indexing="ij")).reshape(3, -1).T
    xyz = np.stack([axes[k][idx[:, k]] for k in range(3)], axis=1)
    return xyz, idx


def bin_grid(bin_pose: np.ndarray, inner, counts=(14, 20), height: float = 0.035) -> tuple[np.ndarray, np.ndarray]:
    """Cell-centred grid over the bin's inner bottom (no point on the rim), ``height`` above the bottom."""
    nx, ny = int(counts[0]), int(counts[1])
    if nx < 1 or ny < 1:
        raise BinpickError(f"region.counts: must be ≥ 1, got {list(counts)}")
    w, l = inner
    xs = -w / 2 + (np.arange(nx) + 0.5) * w / nx
    ys = -l / 2 + (np.arange(ny) + 0.5) * l / ny
    idx = np.array(np.meshgrid(np.arange(nx), np.arange(ny), [0], indexing="ij")).reshape(3, -1).T
    local = np.stack([xs[idx[:, 0]], ys[idx[:, 1]], np.full(len(idx), height), np.ones(len(idx))], axis=1)
    return (np.asarray(bin_pose) @ local.T).T[:, :3], idx


@dataclass(frozen=True)
class GraspSet:
    """All test grasps of a region: ``points`` × ``rotations``."""
    points: Points
    rotations: np.ndarray  # (m, 3, 3)

    @property
    def n_points(self) -> int:
        return len(self.points.xyz)

    @property
    def n_orientations(self) -> int:
        return len(self.rotations)

    def __len__(self) -> int:
        return self.n_points * self.n_orientations

    def split(self, grasp_ids):
        g = np.asarray(grasp_ids, int)
        return g // self.n_orientations, g % self.n_orientations

    def pose(self, grasp_id: int) -> np.ndarray:
        p, o = divmod(int(grasp_id), self.n_orientations)
        T = np.eye(4)
        T[:3, :3] = self.rotations[o]
        T[:3, 3] = self.points.xyz[p]
        return T

    def poses(self, grasp_ids) -> np.ndarray:
        return np.array([self.pose(g) for g in grasp_ids])


_REGION_KEYS = {"bin": ("type", "counts", "height", "center", "yaw", "inner", "orientations"),
                "boxes": ("type", "boxes", "orientations")}


def _numbers(v, n, field, **kw) -> list:
    if not isinstance(v, (list, tuple, np.ndarray)) or len(v) != n:
        raise BinpickError(f"{field}: give {n} {'integers' if kw.get('integer') else 'numbers'}, got {v!r}")
    return [checked_number(x, f"{field}[{i}]", **kw) for i, x in enumerate(v)]


def make_grasp_set(region: dict, cell_spec=None) -> GraspSet:
    """Build from a plain region description (every field checked, unknown ones refused)::

        {type: bin, counts: [14, 20], height: 0.035, [center, yaw, inner]}   # defaults from the cell's bin
        {type: boxes, boxes: [{lo: [...], hi: [...], counts: [6, 6, 11], [index_offset: [0, 0, 0]]}, ...]}
        orientations: {tilt_deg: 30, tilts: 3, spins_deg: [0, 120, 240]}
    """
    region = dict(region or {})
    kind = region.get("type")
    if kind not in _REGION_KEYS:
        raise BinpickError(f"region.type: {kind!r} is not one of bin, boxes")
    check_keys(region, _REGION_KEYS[kind], "region")
    o = region.get("orientations") or {}
    if not isinstance(o, dict):
        raise BinpickError(f"region.orientations: expected a mapping (tilt_deg, tilts, spins_deg), got {o!r}")
    check_keys(o, ("tilt_deg", "tilts", "spins_deg"), "region.orientations")
    spins = o.get("spins_deg", (0.0, 120.0, 240.0))
    if not isinstance(spins, (list, tuple)) or not spins:
        raise BinpickError(f"region.orientations.spins_deg: give a non-empty list of angles, got {spins!r}")
    tilt = checked_number(o.get("tilt_deg", 30.0), "region.orientations.tilt_deg", minimum=0)
    if tilt >= 90:
        raise BinpickError(f"region.orientations.tilt_deg: must be < 90 (the approach must point down), got {tilt}")
    rots = orientation_set(tilt, checked_number(o.get("tilts", 3), "region.orientations.tilts", integer=True),
                           tuple(_numbers(spins, len(spins), "region.orientations.spins_deg")))
    if kind == "bin":
        from .cell import BinSpec
        b = cell_spec.bin if cell_spec is not None else BinSpec()
        b = BinSpec.from_dict({**b.to_dict(), **{k: region[k] for k in ("center", "yaw", "inner") if k in region}},
                              "region")
        counts = _numbers(region.get("counts", (14, 20)), 2, "region.counts", integer=True, minimum=1)
        height = checked_number(region.get("height", 0.035), "region.height")
        xyz, idx = bin_grid(b.pose, b.inner, counts, height)
        pts = Points(xyz, idx, np.zeros(len(xyz), int))
    else:
        boxes = region.get("boxes") or []
        if not isinstance(boxes, (list, tuple)) or not boxes:
            raise BinpickError("region.boxes: give a list of at least one box (lo, hi, counts)")
        xs, ids, which = [], [], []
        for k, bx in enumerate(boxes):
            f = f"region.boxes[{k}]"
            if not isinstance(bx, dict):
                raise BinpickError(f"{f}: expected a mapping (lo, hi, counts), got {bx!r}")
            check_keys(bx, ("lo", "hi", "counts", "index_offset"), f)
            lo, hi = (_numbers(bx.get(a), 3, f"{f}.{a}") for a in ("lo", "hi"))
            xyz, idx = box_grid(lo, hi, _numbers(bx.get("counts"), 3, f"{f}.counts", integer=True, minimum=1))
            # index_offset places the box in a global grid
            off = np.asarray(_numbers(bx.get("index_offset", (0, 0, 0)), 3, f"{f}.index_offset", integer=True), int)
            xs.append(xyz), ids.append(idx + off), which.append(np.full(len(xyz), k))
        pts = Points(np.concatenate(xs), np.concatenate(ids), np.concatenate(which))
    return GraspSet(pts, rots)
