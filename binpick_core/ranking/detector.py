"""A SYNTHETIC grasp detector: seeded bin scenes of cylinders and suction-grasp candidates on them.

The thesis's grasp network (Dyrstad et al. 2018, seed §7.1.1) is not available, so this module stands in for it
to exercise and evaluate the re-ranking. It is *not* a grasp-quality model and makes no claim about which grasps
a real network would return; it reproduces the interface and the ordering rule the seed describes:

* **Scenes** (:func:`make_scene`): ``n_parts`` cylinders (3.2 cm diameter as the seed's parts, §9.2; length
  configurable), each standing (axis vertical, probability ``standing_fraction``) or lying (axis horizontal,
  random yaw), at uniform random positions inside the bin. Each part is *dropped* onto what is already there: it
  rests on the highest point of the height map under its footprint (no physics), so parts pile up and overlap in
  x, y and height; a standing part whose support is not flat within 3 mm topples and is placed lying instead. Deterministic for a seed (``numpy.random.default_rng(seed)``).
* **Candidates** (:func:`detect`): points sampled every ``spacing`` on each part's surface (standing: top disc
  and side; lying: the upper half of the curved surface and the end caps), with the *outward surface normal* as
  the approach vector ``v`` (README/ranking convention: the TCP's z axis is −v, into the part). A candidate is
  *exposed* when the camera sees it (it faces the camera and the line of sight is above the height map) and the
  gripper can come in along its normal (the first ``approach_clearance`` m along v stay above the height map and
  inside the bin walls). Normals get ``normal_noise_deg`` of seeded noise, as a network's estimate would.
* **Pruning** (§8.2.1): grasps outside the bin or within ``edge_margin`` of its walls are removed.
* **Order** (§7.1.1: "ordered based on their closeness to the world z-axis ... and in the direction of the
  camera frame"): by ``score = ½·(v·z_world) + ½·(v·u_cam)`` descending, u_cam the unit vector from the grasp
  point to the camera; the first ``per_quadrant`` (100 as in §8.2.1) of each bin quadrant are returned, ranked
  1..100. Quadrants as ``ranking.quadrant_of`` (bin frame: N = +y, E = +x).

Coordinates: scenes are built in the bin frame (origin at the inner-bottom centre, z up); detections are
returned in the robot base frame (through ``bin.pose``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from typing import Annotated

import numpy as np
from pydantic import Field

from .. import BinpickError
from ..cell.build import BinSpec
from ..typed import Float, Int, from_dict, section
from .grasp_io import QUADRANTS, Grasps, quadrant_of

DIAMETER = 0.032  # m, the seed's parts (§9.2: "the objects are 3.2cm in diameter")


@dataclass(frozen=True)
class Cylinder:
    center: np.ndarray  # (3,) bin frame
    axis: np.ndarray  # (3,) unit
    radius: float
    length: float
    standing: bool


@dataclass(frozen=True)
class Scene:
    seed: int
    bin: BinSpec
    parts: tuple
    heightmap: np.ndarray  # (nx, ny) height above the inner bottom of the pile's top surface [m]
    owner: np.ndarray  # (nx, ny) index of the part forming that surface, −1 = floor
    resolution: float

    @property
    def xs(self) -> np.ndarray:
        return -self.bin.inner[0] / 2 + (np.arange(self.heightmap.shape[0]) + 0.5) * self.resolution

    @property
    def ys(self) -> np.ndarray:
        return -self.bin.inner[1] / 2 + (np.arange(self.heightmap.shape[1]) + 0.5) * self.resolution

    def height_at(self, xy) -> np.ndarray:
        """Height-map value at bin-frame xy (..., 2); −inf outside the bin (nothing there blocks a ray)."""
        xy = np.asarray(xy, float)
        w, l = self.bin.inner
        i = np.floor((xy[..., 0] + w / 2) / self.resolution).astype(np.int64)
        j = np.floor((xy[..., 1] + l / 2) / self.resolution).astype(np.int64)
        ok = (i >= 0) & (i < self.heightmap.shape[0]) & (j >= 0) & (j < self.heightmap.shape[1])
        out = np.full(xy.shape[:-1], -np.inf)
        out[ok] = self.heightmap[i[ok], j[ok]]
        return out


Positive = Annotated[Float, Field(gt=0)]


@section(path="detector")
class SceneSettings:
    """The seeded pile of parts (:func:`make_scene`'s keyword arguments)."""
    n_parts: Annotated[Int, Field(ge=1)] = Field(30, description="parts dropped into the bin")
    length: Positive = Field(0.06, description="part length [m]")
    diameter: Positive = Field(DIAMETER, description="part diameter [m] (the seed's 3.2 cm, §9.2)")
    standing_fraction: Annotated[Float, Field(ge=0, le=1)] = Field(0.25, description="share of standing parts")
    resolution: Positive = Field(0.002, description="height map cell [m]")
    max_height: Positive = Field(0.07, description="parts whose top would be higher are re-placed [m] (7 cm: two "
                                                   "layers of 3.2 cm parts, or one standing 6 cm part)")


@section(path="detector")
class DetectSettings:
    """The synthetic detector (:func:`detect`'s keyword arguments)."""
    per_quadrant: Annotated[Int, Field(ge=1)] = Field(100, description="candidates kept per quadrant")
    camera: Annotated[tuple[Float, ...], Field(min_length=3, max_length=3)] | None = Field(
        None, description="camera position, base frame [m] (null: 0.55 m above the bin centre, seed §7.1.1)")
    spacing: Positive = Field(0.006, description="surface sample spacing [m]")
    edge_margin: Annotated[Float, Field(ge=0)] = Field(
        0.01, description="grasps outside the bin or this close to its walls are removed [m]")
    approach_clearance: Annotated[Float, Field(ge=0)] = Field(
        0.05, description="the first this many metres along the approach stay above the height map and inside "
                          "the walls [m]")
    normal_noise_deg: Annotated[Float, Field(ge=0)] = Field(
        2.0, description="seeded noise of the normals, as a network's estimate would have [°]")
    seed: Annotated[Int, Field(ge=0)] | None = Field(None, description="the noise's seed (null: the scene's)")


def make_scene(seed: int, bin_spec: BinSpec | None = None, **settings) -> Scene:
    """A seeded pile of cylinders in the bin (module doc), ``settings`` those of :class:`SceneSettings`. Parts
    whose top would be above ``max_height`` or above the rim are re-placed, up to 50 tries each, then skipped."""
    b = bin_spec or BinSpec()
    s = from_dict(SceneSettings, settings, "detector")
    n_parts, length, diameter, standing_fraction, resolution, max_height = (
        s.n_parts, s.length, s.diameter, s.standing_fraction, s.resolution, s.max_height)
    w, l = b.inner
    r = diameter / 2
    if max(length, diameter) >= min(w, l):
        raise BinpickError(f"detector.length: a {length} m part does not fit the {w} × {l} × {b.wall_height} m bin")
    rng = np.random.default_rng(seed)
    nx, ny = int(round(w / resolution)), int(round(l / resolution))
    xs = -w / 2 + (np.arange(nx) + 0.5) * resolution
    ys = -l / 2 + (np.arange(ny) + 0.5) * resolution
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    H = np.zeros((nx, ny))
    owner = np.full((nx, ny), -1, np.int64)
    parts = []
    top_limit = min(b.wall_height - 0.005, float(max_height))
    if length > top_limit and standing_fraction > 0 or diameter > top_limit:
        raise BinpickError(f"detector.max_height: {max_height} m is lower than a part ({length} × {diameter} m)")
    for _ in range(int(n_parts)):
        standing = bool(rng.random() < standing_fraction)
        for _try in range(50):
            if standing:
                cx = rng.uniform(-w / 2 + r, w / 2 - r)
                cy = rng.uniform(-l / 2 + r, l / 2 - r)
                fp = (X - cx) ** 2 + (Y - cy) ** 2 <= r * r
                base = float(H[fp].max()) if fp.any() else 0.0
                if fp.any() and base - float(H[fp].min()) > 0.003:
                    standing = False  # no flat support under it: it topples and lies down (placed below)
                    continue
                if base + length > top_limit:
                    continue
                H[fp], owner[fp] = base + length, len(parts)
                parts.append(Cylinder(np.array([cx, cy, base + length / 2]), np.array([0.0, 0.0, 1.0]), r, length, True))
                break
            th = rng.uniform(0, math.pi)
            c, s = math.cos(th), math.sin(th)
            ex, ey = abs(c) * length / 2 + abs(s) * r, abs(s) * length / 2 + abs(c) * r
            cx = rng.uniform(-w / 2 + ex, w / 2 - ex)
            cy = rng.uniform(-l / 2 + ey, l / 2 - ey)
            sa = (X - cx) * c + (Y - cy) * s
            ta = -(X - cx) * s + (Y - cy) * c
            fp = (np.abs(sa) <= length / 2) & (np.abs(ta) <= r)
            prof = np.sqrt(np.maximum(r * r - ta[fp] ** 2, 0.0))
            zc = max(r, float((H[fp] + prof).max()) if fp.any() else r)
            if zc + r > top_limit:
                continue
            H[fp], owner[fp] = zc + prof, len(parts)
            parts.append(Cylinder(np.array([cx, cy, zc]), np.array([c, s, 0.0]), r, length, False))
            break
    return Scene(seed=int(seed), bin=b, parts=tuple(parts), heightmap=H, owner=owner, resolution=resolution)


def _surface_samples(p: Cylinder, spacing: float, inset: float):
    """(points (k, 3), normals (k, 3), kind (k,)) on the part's upward/outward surfaces, bin frame."""
    pts, nrm, kind = [], [], []
    r, L = p.radius, p.length
    if p.standing:
        top = p.center + np.array([0, 0, L / 2])
        rr = np.arange(0.0, r - inset + 1e-12, spacing)
        for ring in rr:
            n_ang = max(1, int(round(2 * math.pi * ring / spacing))) if ring > 0 else 1
            for a in np.arange(n_ang) * 2 * math.pi / n_ang:
                pts.append(top + ring * np.array([math.cos(a), math.sin(a), 0])), nrm.append([0, 0, 1.0])
                kind.append("top")
        n_ang = max(6, int(round(2 * math.pi * r / spacing)))
        for zz in np.arange(-L / 2 + inset, L / 2 - inset + 1e-12, spacing):
            for a in np.arange(n_ang) * 2 * math.pi / n_ang:
                radial = np.array([math.cos(a), math.sin(a), 0.0])
                pts.append(p.center + np.array([0, 0, zz]) + r * radial), nrm.append(radial), kind.append("side")
    else:
        a = p.axis
        lat = np.array([-a[1], a[0], 0.0])
        z = np.array([0.0, 0.0, 1.0])
        n_ang = max(3, int(round(math.pi * r / spacing)) + 1)
        for s in np.arange(-L / 2 + inset, L / 2 - inset + 1e-12, spacing):
            for phi in np.linspace(-math.pi / 2, math.pi / 2, n_ang):
                n = math.cos(phi) * z + math.sin(phi) * lat
                pts.append(p.center + s * a + r * n), nrm.append(n), kind.append("side")
        for sgn in (-1.0, 1.0):  # end caps: the upper half disc
            for t in np.arange(-r + inset, r - inset + 1e-12, spacing):
                for h in np.arange(0.0, r - inset + 1e-12, spacing):
                    if t * t + h * h <= (r - inset) ** 2:
                        pts.append(p.center + sgn * L / 2 * a + t * lat + h * z), nrm.append(sgn * a), kind.append("cap")
    return np.array(pts).reshape(-1, 3), np.array(nrm, float).reshape(-1, 3), np.array(kind, object)


def _clear(scene: Scene, start, direction, dist, step, tol, walls: bool):
    """True where the segment start + t·direction, t ∈ (0, dist], stays above the height map (− tol) and, with
    ``walls``, inside the bin's inner walls while below the rim."""
    t = np.arange(step, dist + 1e-12, step)
    P = start[:, None, :] + t[None, :, None] * direction[:, None, :]  # (n, s, 3)
    ok = P[..., 2] > scene.height_at(P[..., :2]) - tol
    if walls:
        w, l = scene.bin.inner
        inside = (np.abs(P[..., 0]) <= w / 2) & (np.abs(P[..., 1]) <= l / 2)
        ok &= inside | (P[..., 2] >= scene.bin.wall_height)
    return ok.all(1)


def detect(scene: Scene, **settings) -> Grasps:
    """Grasp candidates on the scene (module doc), the best ``per_quadrant`` per quadrant in the base frame;
    ``settings`` those of :class:`DetectSettings`."""
    s = from_dict(DetectSettings, settings, "detector")
    per_quadrant, camera, spacing, edge_margin, approach_clearance, normal_noise_deg, seed = (
        s.per_quadrant, s.camera, s.spacing, s.edge_margin, s.approach_clearance, s.normal_noise_deg, s.seed)
    b = scene.bin
    P = b.pose
    Pinv = np.linalg.inv(P)
    cam = (P @ np.array([0, 0, 0.55, 1.0]))[:3] if camera is None else np.asarray(camera, float)
    cam_local = Pinv[:3, :3] @ cam + Pinv[:3, 3]
    rng = np.random.default_rng(scene.seed if seed is None else seed)
    pts, nrm, kind, part = [], [], [], []
    for k, p in enumerate(scene.parts):
        a, n, kd = _surface_samples(p, spacing, inset=0.003)
        pts.append(a), nrm.append(n), kind.append(kd), part.append(np.full(len(a), k))
    if not pts:
        raise BinpickError("detector: the scene holds no parts")
    pts, nrm = np.concatenate(pts), np.concatenate(nrm)
    kind, part = np.concatenate(kind), np.concatenate(part)
    w, l = b.inner
    m = edge_margin
    keep = (np.abs(pts[:, 0]) <= w / 2 - m) & (np.abs(pts[:, 1]) <= l / 2 - m) & (pts[:, 2] < b.wall_height)
    to_cam = cam_local - pts
    dist_cam = np.linalg.norm(to_cam, axis=1)
    u_cam = to_cam / dist_cam[:, None]
    keep &= np.einsum("ij,ij->i", nrm, u_cam) > 0.05  # faces the camera
    idx = np.flatnonzero(keep)
    res = scene.resolution
    top = float(scene.heightmap.max()) + 0.01
    start = pts[idx] + 0.003 * nrm[idx]
    # line of sight: only the part of the ray below the pile's top can be blocked
    sight = np.minimum(dist_cam[idx], (top - start[:, 2]).clip(0) / np.maximum(u_cam[idx, 2], 1e-3) + res)
    vis = np.ones(len(idx), bool)
    for chunk in np.array_split(np.arange(len(idx)), max(1, len(idx) // 2000)):
        dmax = float(sight[chunk].max())
        vis[chunk] = _clear(scene, start[chunk], u_cam[idx[chunk]], dmax, res, 0.001, walls=False) | \
            (sight[chunk] <= res)
    free = _clear(scene, start, nrm[idx], approach_clearance, res, 0.001, walls=True)
    idx = idx[vis & free]
    v = nrm[idx].copy()
    if normal_noise_deg > 0:
        v += rng.normal(0.0, math.radians(normal_noise_deg), v.shape)
        v /= np.linalg.norm(v, axis=1, keepdims=True)
    d = pts[idx]
    uc = (cam_local - d) / np.linalg.norm(cam_local - d, axis=1, keepdims=True)
    score = 0.5 * v[:, 2] + 0.5 * np.einsum("ij,ij->i", v, uc)
    d_base = d @ P[:3, :3].T + P[:3, 3]
    v_base = v @ P[:3, :3].T
    quad = quadrant_of(d_base, b)
    chosen, ranks = [], []
    for q in QUADRANTS:
        sel = np.flatnonzero(quad == q)
        sel = sel[np.lexsort((sel, -score[sel]))][:per_quadrant]
        chosen.append(sel), ranks.append(np.arange(1, len(sel) + 1))
    chosen, ranks = np.concatenate(chosen), np.concatenate(ranks)
    return Grasps.from_arrays(d_base[chosen], v_base[chosen], quad[chosen], ranks,
                              labels=[f"scene {scene.seed} candidate {i}" for i in idx[chosen]],
                              extra={"part": part[idx][chosen], "surface": kind[idx][chosen],
                                     "score": score[chosen]})


class SyntheticDetector:
    """``SyntheticDetector(seed).grasps()``: a scene and its detections in one object (module doc)."""

    def __init__(self, seed: int, bin_spec: BinSpec | None = None, camera=None, scene_kw: dict | None = None,
                 detect_kw: dict | None = None):
        self.scene = make_scene(seed, bin_spec=bin_spec, **(scene_kw or {}))
        self.camera = camera
        self.detect_kw = dict(detect_kw or {})

    def grasps(self) -> Grasps:
        return detect(self.scene, camera=self.camera, **self.detect_kw)
