"""Test-grasp generators: points (box grids, bin grids) × an orientation set, with stable ids.

A test grasp is a TCP pose T (4×4, base frame) whose z axis is the approach direction (pointing into the
part). ``grasp_id = point_id · n_orientations + orientation_id``; point ids are row-major over the grid
indices (ix, iy, iz) and boxes are numbered in the order given, so ids are stable across runs.

Default orientation set (27 = 9 approach directions × 3 spins): start from "straight down" (tool x along base
x, tool z along −z), tilt the approach about base x and base y by {−30°, 0, +30°} each, then spin about the
approach axis by {0°, 120°, 240°} — the spin matters because our TCP sits off the flange axis (L-shaped
gripper), so the arm meets the same approach in different configurations.

A region is a pydantic section (``binpick_core.typed``): :class:`BinRegion` (``type: bin``) or :class:`BoxesRegion`
(``type: boxes``), each with its :class:`Orientations`. The thesis's named regions are :data:`THESIS_REGIONS`,
the config's ``regions:`` node (``tasks/config.py`` registers them for Hydra, so ``--cfg job`` shows them).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from ..geometry import rot_x, rot_y, rot_z
from ..typed import Float, Int, fail, from_dict, section

DOWN = np.diag([1.0, -1.0, -1.0])


# Physical bounds of a grid's counts (the sweep's total size is the driver's check, tasks/size.py): tilts, 181
# angles (a 1° step over ±90°, the widest a downward approach allows); spins, a 1° step; points, 100,000 along an
# axis (10 µm over a 1 m bin side).
MAX_TILTS = 181
MAX_SPINS = 360
MAX_COUNT = 100_000


Count = Annotated[Int, Field(ge=1, le=MAX_COUNT)]


@section(path="region.orientations")
class Orientations:
    """The orientation set of a region: ``tilts`` × ``tilts`` approach directions (tilted about base x and base y
    by evenly spaced angles in [−tilt_deg, +tilt_deg] from straight down) × the spins about the approach axis."""
    tilt_deg: Annotated[Float, Field(ge=0, lt=90)] = Field(30.0, description="largest tilt of the approach from "
                                                                            "straight down [°] (< 90: the "
                                                                            "approach must point down)")
    tilts: Annotated[Int, Field(ge=1, le=MAX_TILTS)] = Field(3, description="tilt angles per axis, an odd count "
                                                                           "(so 0° is included)")
    spins_deg: tuple[Float, ...] = Field((0.0, 120.0, 240.0), min_length=1, max_length=MAX_SPINS,
                                         description="spins about the approach axis [°] (at most a 1° step)")

    @model_validator(mode="after")
    def _odd(self):
        if self.tilts % 2 == 0:
            fail("tilts", f"must be an odd count ≥ 1 (so 0° is included), got {self.tilts}")
        return self

    def __len__(self) -> int:
        """The number of orientations (without building them)."""
        return self.tilts * self.tilts * len(self.spins_deg)

    def rotations(self) -> np.ndarray:
        """(n, 3, 3) rotations: tilts × tilts approach directions × spins, in that nesting order."""
        angles = np.deg2rad(np.linspace(-self.tilt_deg, self.tilt_deg, self.tilts)) if self.tilts > 1 else np.zeros(1)
        out = []
        for a in angles:  # about base x
            for b in angles:  # about base y
                for g in np.deg2rad(np.asarray(self.spins_deg, float)):
                    out.append(rot_x(a) @ rot_y(b) @ DOWN @ rot_z(g))
        return np.array(out)


def orientation_set(tilt_deg: float = 30.0, tilts: int = 3, spins_deg=(0.0, 120.0, 240.0)) -> np.ndarray:
    """(n, 3, 3) rotations of :class:`Orientations` (checked by its rule)."""
    return Orientations(tilt_deg, tilts, tuple(spins_deg)).rotations()


@section(path="region")
class BinRegion:
    """``type: bin``: a cell-centred grid of ``counts`` points over a bin's inner bottom (no point on the rim),
    ``height`` above it; the bin is the cell's unless ``center``/``yaw``/``inner`` place another rectangle (the
    placement study emits these)."""
    type: Literal["bin"] = Field(description="``bin``")
    counts: Annotated[tuple[Count, ...], Field(min_length=2, max_length=2)] = Field(
        (14, 20), description="points along the short × long side (the thesis: 14 × 20, §7.5.1)")
    height: Annotated[Float, Field(ge=0)] = Field(0.035, description="grasp points this far above the inner "
                                                                    "bottom [m]")
    center: Annotated[tuple[Float, ...], Field(min_length=3, max_length=3)] | None = Field(
        None, description="centre of the inner bottom, base frame [m] (null: the cell's bin)")
    yaw: Float | None = Field(None, description="rotation about base z [rad] (null: the cell's bin)")
    inner: Annotated[tuple[Annotated[Float, Field(gt=0)], ...], Field(min_length=2, max_length=2)] | None = Field(
        None, description="inner bottom, short × long side [m] (null: the cell's bin)")
    orientations: Orientations = Field(Orientations(), description="the orientation set")

    @property
    def n_points(self) -> int:
        """The number of grasp points (without building them)."""
        return self.counts[0] * self.counts[1]


Corner = Annotated[tuple[Float, ...], Field(min_length=3, max_length=3)]


@section(path="region.boxes")
class BoxSpec:
    """A grid including both corners of an axis-aligned box, row-major (ix, iy, iz)."""
    lo: Corner = Field(description="lower corner, base frame [m]")
    hi: Corner = Field(description="upper corner, base frame [m]")
    counts: Annotated[tuple[Count, ...], Field(min_length=3, max_length=3)] = Field(
        description="points per axis (the thesis: 6 × 6 × 11 in a 1 m voxel)")
    index_offset: Annotated[tuple[Int, ...], Field(min_length=3, max_length=3)] = Field(
        (0, 0, 0), description="places the box in a common grid, so that boxes sharing a face share grid indices")


@section(path="region")
class BoxesRegion:
    """``type: boxes``: the grids of one or more boxes, numbered in the order given."""
    type: Literal["boxes"] = Field(description="``boxes``")
    boxes: tuple[BoxSpec, ...] = Field(min_length=1, description="the boxes (at least one: lo, hi, counts)")
    orientations: Orientations = Field(Orientations(), description="the orientation set")

    @property
    def n_points(self) -> int:
        """The number of grasp points (without building them)."""
        return sum(b.counts[0] * b.counts[1] * b.counts[2] for b in self.boxes)


# a region's ``type`` picks its class (pydantic's discriminated union)
Region = Annotated[BinRegion | BoxesRegion, Field(discriminator="type")]

_RIGHT = BoxSpec((0.0, -1.0, -1.0), (1.0, 0.0, 0.0), (6, 6, 11), (0, 0, 0))
_LEFT = BoxSpec((0.0, 0.0, -1.0), (1.0, 1.0, 0.0), (6, 6, 11), (0, 5, 0))
THESIS_REGIONS = {
    "bin": BinRegion("bin"),  # the bin of the cell, 14 × 20 points (seed §7.5.1) × 27 orientations
    "voxel_right": BoxesRegion("boxes", (_RIGHT,)),  # seed §7.3: 1 m voxel, base at a corner, 6 × 6 × 11, z 0..−1
    "voxel_left": BoxesRegion("boxes", (_LEFT,)),
    "workspace": BoxesRegion("boxes", (_RIGHT, _LEFT)),  # both voxels; they share the column y = 0 (§7.3.5.4)
}


def region_from_dict(d, path: str = "region"):
    """A region section from its plain form (``type`` picks the class; errors name ``<path>.<field>``)."""
    if not isinstance(d, dict):
        fail(path, f"expected a mapping with a type (bin, boxes), got {d!r}")
    return from_dict(Region, d, path)


@dataclass(frozen=True)
class Points:
    xyz: np.ndarray  # (n, 3) base frame
    index: np.ndarray  # (n, 3) grid indices ix, iy, iz (global over the region's boxes)
    box: np.ndarray  # (n,) which box (or 0 for a bin)


def box_grid(lo, hi, counts) -> tuple[np.ndarray, np.ndarray]:
    """Grid including both corners (the thesis: 6 points over 1 m), row-major (ix, iy, iz)."""
    lo, hi, counts = np.asarray(lo, float), np.asarray(hi, float), np.asarray(counts, int)
    axes = [np.linspace(lo[k], hi[k], counts[k]) if counts[k] > 1 else np.array([(lo[k] + hi[k]) / 2])
            for k in range(3)]
    idx = np.array(np.meshgrid(*[np.arange(c) for c in counts], indexing="ij")).reshape(3, -1).T
    xyz = np.stack([axes[k][idx[:, k]] for k in range(3)], axis=1)
    return xyz, idx


def bin_grid(bin_pose: np.ndarray, inner, counts=(14, 20), height: float = 0.035) -> tuple[np.ndarray, np.ndarray]:
    """Cell-centred grid over the bin's inner bottom (no point on the rim), ``height`` above the bottom."""
    nx, ny = int(counts[0]), int(counts[1])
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


def make_grasp_set(region, cell_spec=None) -> GraspSet:
    """The test grasps of a region: a section or its plain form (checked by the one rule, errors name
    ``region.<field>``), e.g. ``{type: bin, counts: [14, 20]}`` (the other fields default) or
    ``{type: boxes, boxes: [{lo: [...], hi: [...], counts: [6, 6, 11]}]}``. A bin region without ``center``,
    ``yaw``, ``inner`` lies in ``cell_spec``'s bin (no cell: the thesis bin)."""
    if not isinstance(region, (BinRegion, BoxesRegion)):
        region = region_from_dict(region)
    rots = region.orientations.rotations()
    if isinstance(region, BinRegion):
        from ..cell.build import BinSpec
        b = cell_spec.bin if cell_spec is not None else BinSpec()
        given = {k: getattr(region, k) for k in ("center", "yaw", "inner") if getattr(region, k) is not None}
        b = BinSpec.from_dict({**b.to_dict(), **given}, "region") if given else b
        xyz, idx = bin_grid(b.pose, b.inner, region.counts, region.height)
        return GraspSet(Points(xyz, idx, np.zeros(len(xyz), int)), rots)
    xs, ids, which = [], [], []
    for k, bx in enumerate(region.boxes):
        xyz, idx = box_grid(bx.lo, bx.hi, bx.counts)
        xs.append(xyz), ids.append(idx + np.asarray(bx.index_offset, int)), which.append(np.full(len(xyz), k))
    return GraspSet(Points(np.concatenate(xs), np.concatenate(ids), np.concatenate(which)), rots)
