"""The allowed-collision matrix (ACM) of a cell, and the checks that refuse a broken cell.

It is computed by sampling as MoveIt's setup assistant does — adjacent links, pairs in collision at the default
pose, pairs always in collision, pairs never in collision in N random configurations — written and read as SRDF
``<disable_collisions link1 link2 reason/>`` and cached on disk by the cell hash and the version of the code that
computes it (:func:`acm_path`). Robot-vs-obstacle pairs are only ever disabled when they are *always* in
collision: "never in N samples" is no proof of safety against the scene. The same samples find the robot–
environment pairs whose distance never changes (left out of the clearance). Installing the active pairs on the
cell's collision models is here too (:func:`activate_pairs`); the checker is :mod:`binpick_core.collision.checker`.
"""

from __future__ import annotations

import functools
import hashlib
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import BinpickError
from ..files import core_sources, source_hash, version_stamp, write_text_atomic


CONSTANT_SAMPLES = 100  # of the ACM's samples, the first this many also measure robot–environment distances
CONSTANT_TOL = 1e-6  # m: a pair whose distance spreads less than this over them has a constant distance


@dataclass
class AllowedCollisionMatrix:
    """Disabled link pairs with the reason (Adjacent, Default, Always, Never, User), and the robot–environment
    pairs whose distance is the same in every sampled configuration (e.g. shoulder_link–pedestal: the shoulder
    turns about the pedestal's axis). Those stay collision-checked but are left out of the clearance, which they
    would otherwise cap at their constant value. Written as ``<constant_distance link1 link2 distance/>``."""
    disabled: dict = field(default_factory=dict)  # frozenset({a, b}) -> reason
    constant: dict = field(default_factory=dict)  # frozenset({robot link, obstacle}) -> distance [m]

    def constant_distance(self, a: str, b: str) -> bool:
        return frozenset((a, b)) in self.constant

    def allowed(self, a: str, b: str) -> bool:
        return frozenset((a, b)) in self.disabled

    def content_hash(self, inputs: str = "") -> str:
        """sha256 of the matrix (its pairs, reasons and distances) and of ``inputs``: what a cache file carries to
        prove it is whole and unedited (a file of the right name with other pairs in it is not trusted)."""
        pairs = ([sorted(p) + [r] for p, r in self.disabled.items()]
                 + [sorted(p) + [repr(float(d))] for p, d in self.constant.items()])
        return hashlib.sha256(repr((inputs, sorted(pairs))).encode()).hexdigest()

    def to_srdf(self, robot_name: str = "robot", inputs: str | None = None) -> str:
        """SRDF text; with ``inputs`` (the hash of what the matrix was computed from), a cache file: the root also
        carries ``inputs`` and ``content`` (:meth:`content_hash`), checked by :func:`read_cached_acm`."""
        root = ET.Element("robot", name=robot_name, constant_samples=str(CONSTANT_SAMPLES))
        if inputs is not None:
            root.set("inputs", inputs)
            root.set("content", self.content_hash(inputs))
        for pair, reason in sorted(self.disabled.items(), key=lambda kv: sorted(kv[0])):
            a, b = sorted(pair)
            ET.SubElement(root, "disable_collisions", link1=a, link2=b, reason=reason)
        for pair, d in sorted(self.constant.items(), key=lambda kv: sorted(kv[0])):
            a, b = sorted(pair)
            ET.SubElement(root, "constant_distance", link1=a, link2=b, distance=repr(float(d)))
        ET.indent(root)
        return ET.tostring(root, encoding="unicode") + "\n"

    @staticmethod
    def from_srdf(text: str, known_links=None, where: str = "srdf") -> "AllowedCollisionMatrix":
        try:
            root = ET.fromstring(text)
        except ET.ParseError as e:
            raise BinpickError(f"{where}: not valid XML ({e})") from None
        acm = AllowedCollisionMatrix()
        for el in root.iter("disable_collisions"):
            a, b = el.get("link1"), el.get("link2")
            if not a or not b:
                raise BinpickError(f"{where}: <disable_collisions> needs link1 and link2")
            for n in (a, b):
                if known_links is not None and n not in known_links:
                    raise BinpickError(f"{where}: link {n!r} in <disable_collisions> is not in the cell; "
                                       f"links are {sorted(known_links)}")
            acm.disabled[frozenset((a, b))] = el.get("reason", "User")
        for el in root.iter("constant_distance"):
            a, b = el.get("link1"), el.get("link2")
            try:
                acm.constant[frozenset((a, b))] = float(el.get("distance"))
            except (TypeError, ValueError):
                raise BinpickError(f"{where}: <constant_distance> needs link1, link2 and a numeric distance") from None
        return acm


def hull_model(mesh_model):
    """Copy of ``mesh_model`` with every BVH mesh replaced by its convex hull (primitives kept)."""
    import coal
    import pinocchio as pin
    hm = pin.GeometryModel()
    for go in mesh_model.geometryObjects:
        g = go.geometry
        if isinstance(g, coal.BVHModelBase):
            g.buildConvexHull(True, "Qt")
            g = g.convex
            g.computeLocalAABB()
        hm.addGeometryObject(pin.GeometryObject(go.name, go.parentJoint, go.parentFrame, go.placement, g))
    return hm


def candidate_pairs(cell) -> list[tuple[int, int]]:
    """Geometry pairs worth testing at all: different links, not both fixed in the world."""
    n = len(cell.geom_links)
    return [(i, j) for i in range(n) for j in range(i + 1, n)
            if cell.geom_links[i] != cell.geom_links[j]
            and not (i in cell.static_geoms and j in cell.static_geoms)]


def robot_geoms(cell) -> set[int]:
    return set(range(len(cell.geom_links))) - set(cell.environment)


def _adjacent(cell, i, j, robot) -> bool:
    if i not in robot or j not in robot:
        return False
    gi, gj = cell.mesh_model.geometryObjects[i], cell.mesh_model.geometryObjects[j]
    if gi.parentJoint == gj.parentJoint:  # one rigid body (e.g. wrist_3_link and the tool parts)
        return True
    if cell.geom_links[i] in cell.attached or cell.geom_links[j] in cell.attached:
        return False
    parents = cell.model.parents
    return parents[gi.parentJoint] == gj.parentJoint or parents[gj.parentJoint] == gi.parentJoint


def compute_acm(cell, samples: int | None = None, seed: int | None = None) -> AllowedCollisionMatrix:
    """Sample the ACM the way MoveIt's setup assistant does (on the exact meshes)."""
    import pinocchio as pin
    samples = samples or cell.spec.acm_samples
    seed = cell.spec.acm_seed if seed is None else seed
    pairs = candidate_pairs(cell)
    robot = robot_geoms(cell)
    acm = AllowedCollisionMatrix()
    if cell.spec.srdf:
        if not os.path.isfile(cell.spec.srdf):
            raise BinpickError(f"cell.robot.srdf: file {cell.spec.srdf!r} does not exist")
        user = AllowedCollisionMatrix.from_srdf(Path(cell.spec.srdf).read_text(),
                                                set(cell.geom_links) | {f.name for f in cell.model.frames},
                                                "cell.robot.srdf")
        acm.disabled.update(user.disabled)

    def link_pair(i, j):
        return frozenset((cell.geom_links[i], cell.geom_links[j]))

    for i, j in pairs:
        if _adjacent(cell, i, j, robot):
            acm.disabled.setdefault(link_pair(i, j), "Adjacent")
    gm = cell.mesh_model.copy()
    gm.removeAllCollisionPairs()
    todo = [(i, j) for i, j in pairs if link_pair(i, j) not in acm.disabled]
    for i, j in todo:
        gm.addCollisionPair(pin.CollisionPair(i, j))
    gd = pin.GeometryData(gm)
    data = cell.model.createData()

    def hits(q):
        pin.computeCollisions(cell.model, data, gm, gd, q, False)
        return np.fromiter((r.isCollision() for r in gd.collisionResults), bool, len(todo))

    default = hits(pin.neutral(cell.model))
    rng = np.random.default_rng(seed)
    count = np.zeros(len(todo), int)
    env = [(i, j) for i, j in pairs if (i in robot) != (j in robot)]
    dm = cell.mesh_model.copy()
    dm.removeAllCollisionPairs()
    for i, j in env:
        dm.addCollisionPair(pin.CollisionPair(i, j))
    dd = pin.GeometryData(dm)
    lo, hi = np.full(len(env), np.inf), np.full(len(env), -np.inf)
    for n in range(samples):
        q = rng.uniform(cell.lower, cell.upper)
        count += hits(q)
        if n < CONSTANT_SAMPLES:  # the same samples measure the robot–environment distances
            pin.computeDistances(cell.model, data, dm, dd, q)
            d = np.fromiter((r.min_distance for r in dd.distanceResults), float, len(env))
            lo, hi = np.minimum(lo, d), np.maximum(hi, d)
    for k, (i, j) in enumerate(env):
        if hi[k] - lo[k] < CONSTANT_TOL and lo[k] > 0:
            acm.constant[link_pair(i, j)] = float(lo[k])
    check_environment_pairs(cell, [link_pair(i, j) for k, (i, j) in enumerate(todo)
                                   if count[k] == samples and (i in robot) != (j in robot)], samples)
    for k, (i, j) in enumerate(todo):
        both_robot = i in robot and j in robot
        if count[k] == samples:
            acm.disabled.setdefault(link_pair(i, j), "Always")
        elif both_robot and default[k]:
            acm.disabled.setdefault(link_pair(i, j), "Default")
        elif both_robot and count[k] == 0:
            acm.disabled.setdefault(link_pair(i, j), "Never")
    return acm


def _field_of(cell, name: str) -> str:
    """The config field an environment shape comes from, for the hint of an error."""
    for i, s in enumerate(cell.spec.obstacles):
        if s.name == name:
            return f"cell.obstacles[{i}]"
    if cell.spec.bin.enabled and name in {s.name for s in cell.spec.bin.shapes()}:
        return "cell.bin.center / cell.bin.inner"
    return "cell.scene"


def check_environment_pairs(cell, always, samples=None) -> None:
    """A robot link that collides with an obstacle or the bin in *every* sampled configuration is a broken cell
    (the obstacle cuts through the robot), not a pair to allow: refuse it, naming the pair."""
    robot_links = {cell.geom_links[i] for i in robot_geoms(cell)}
    for pair in always:
        a, b = sorted(pair, key=lambda n: n in robot_links)  # (environment, robot link)
        raise BinpickError(f"cell: {a} collides with the robot's {b} in every one of {samples or 'the'} sampled "
                           f"configurations: the obstacle or bin cuts through the robot; move or resize it "
                           f"({_field_of(cell, a)})")


# m: how deep an obstacle may overlap the robot's fixed base and still be the surface it is mounted on (the UR5's
# base mesh reaches 3 mm below its base frame, into a pedestal whose top is at z = 0)
MOUNT_TOL = 5e-3


def check_fixed_base(cell) -> None:
    """An obstacle, scene object or bin part that overlaps a robot geometry no joint moves (the base link, a
    pedestal link of the URDF, a part fixed to them) is a broken cell: no configuration is free of it, and no
    sampled pair shows it, as two fixed objects are never checked against each other. Refused with one line
    naming both, unless it only touches (≤ ``MOUNT_TOL`` deep: the surface the robot is mounted on). Overlap is
    the checker's: the meshes' (surfaces) decide whether they touch, the convex hulls' penetration how deep."""
    import coal
    gos = cell.mesh_model.geometryObjects
    hulls = cell.hull_model.geometryObjects
    fixed = sorted(set(cell.static_geoms) - set(cell.environment))
    for e in sorted(cell.environment):
        for f in fixed:
            T = [coal.Transform3s(gos[i].placement.rotation, gos[i].placement.translation) for i in (e, f)]
            res = coal.CollisionResult()
            if not coal.collide(gos[e].geometry, T[0], gos[f].geometry, T[1], coal.CollisionRequest(), res):
                continue
            depth = -coal.distance(hulls[e].geometry, T[0], hulls[f].geometry, T[1], coal.DistanceRequest(),
                                   coal.DistanceResult())
            if depth > MOUNT_TOL:
                obstacle, link = cell.geom_links[e], cell.geom_links[f]
                raise BinpickError(f"cell: {obstacle} overlaps the robot's fixed {link} by {depth * 1000:.1f} mm "
                                   f"(no joint moves {link}, so every configuration collides): the obstacle cuts "
                                   f"through the robot's base; move or resize it ({_field_of(cell, obstacle)}); a "
                                   f"surface the robot stands on may touch its base, not cut into it")


def cache_root(cache_dir=None) -> Path:
    return Path(cache_dir or os.environ.get("BINPICK_CACHE") or Path.home() / ".cache" / "binpick")


# What an ACM is a function of besides the cell: the code that builds the cell's geometry and samples the matrix,
# and the libraries that compute the collisions and distances.
ACM_CODE = ("cell",)  # the wing that builds the cell's geometry (with the core's base), and this module
ACM_PACKAGES = ("pin", "coal")


@functools.lru_cache(maxsize=None)
def acm_version() -> str:
    """8 hex digits naming the ACM's code and library versions (part of the cache file's name)."""
    h = hashlib.sha256(source_hash([*core_sources(*ACM_CODE), Path(__file__).resolve()]).encode())
    h.update(version_stamp(ACM_PACKAGES).encode())
    return h.hexdigest()[:8]


def acm_path(cell, cache_dir=None) -> Path:
    """``<cache>/acm_<cell hash>_<acm_version>.srdf``. The cache is shared by every checkout and process of a
    machine: keyed by the cell alone, a matrix computed by other code (another branch, an older release, other
    pin/coal versions) was silently reused — and one that differs only in its constant-distance pairs changes
    ``min_clearance`` and nothing else (that was the two-node map's unexplained difference, docs/robustness.md)."""
    return cache_root(cache_dir) / f"acm_{cell.hash}_{acm_version()}.srdf"


def acm_inputs(cell) -> str:
    """The hash of what a cell's ACM is computed from: the cell (its content hash covers the sampling's count and
    seed) and the code and libraries (:func:`acm_version`)."""
    return hashlib.sha256(f"{cell.hash}|{acm_version()}|{CONSTANT_SAMPLES}|{CONSTANT_TOL!r}".encode()).hexdigest()


def read_cached_acm(path, cell) -> tuple[AllowedCollisionMatrix | None, str]:
    """(the cached ACM, "") if the file at ``path`` proves itself — readable UTF-8 XML, made from this cell's
    inputs (:func:`acm_inputs`), its content equal to the hash it carries — else (None, why not)."""
    try:
        text = Path(path).read_bytes().decode("utf-8")
        root = ET.fromstring(text)
        acm = AllowedCollisionMatrix.from_srdf(text, set(cell.geom_links) | {f.name for f in cell.model.frames},
                                               str(path))  # (the user's SRDF pairs may name frames: as computed)
    except (OSError, UnicodeDecodeError, ET.ParseError, BinpickError) as e:
        return None, f"unreadable ({type(e).__name__})"
    inputs = root.get("inputs")
    if inputs != acm_inputs(cell):
        return None, "made from other inputs" if inputs else "carries no hash of its inputs"
    if root.get("content") != acm.content_hash(inputs):
        return None, "its content does not match its hash (edited or damaged)"
    return acm, ""


def load_or_compute_acm(cell, cache_dir=None) -> AllowedCollisionMatrix:
    """ACM from :func:`acm_path`; computed and written atomically when missing or when the file does not prove
    itself (:func:`read_cached_acm`: random bytes, a truncated file, an edited matrix are recomputed, never
    trusted)."""
    check_fixed_base(cell)  # (no ACM sample shows it: fixed pairs are never checked)
    path = acm_path(cell, cache_dir)
    if path.is_file():
        acm, _why = read_cached_acm(path, cell)
        if acm is not None:  # (an older cache may allow such pairs)
            robot = {cell.geom_links[i] for i in robot_geoms(cell)}
            check_environment_pairs(cell, [p for p, why in acm.disabled.items()
                                           if why == "Always" and len(p & robot) == 1])
            return acm
    acm = compute_acm(cell)
    write_text_atomic(path, acm.to_srdf(cell.spec.name, acm_inputs(cell)))
    return acm


def collision_report(cell) -> str:
    """The cell's collision report: what is checked, what the ACM disables and why, and the constant-distance
    pairs that are checked but left out of the clearance."""
    acm = cell.acm
    pairs = active_pairs(cell)
    robot = robot_geoms(cell)
    n_env = sum((i in robot) != (j in robot) for i, j in pairs)
    lines = [f"collision report: cell {cell.spec.name} ({cell.hash})",
             f"  active pairs: {len(pairs)} ({n_env} robot-environment, {len(pairs) - n_env} self)"]
    by_reason: dict = {}
    for pair, reason in acm.disabled.items():
        by_reason.setdefault(reason, []).append("-".join(sorted(pair)))
    for reason in sorted(by_reason):
        lines.append(f"  disabled ({reason}, {len(by_reason[reason])}): " + ", ".join(sorted(by_reason[reason])))
    const = sorted(("-".join(sorted(p)), d) for p, d in acm.constant.items())
    lines.append(f"  constant distance, left out of the clearance ({len(const)}; spread < {CONSTANT_TOL * 1e3:g} mm "
                 f"over {CONSTANT_SAMPLES} of the ACM's samples): "
                 + (", ".join(f"{p} {d * 1000:.2f} mm" for p, d in const) or "none"))
    return "\n".join(lines)


def active_pairs(cell) -> list[tuple[int, int]]:
    return [(i, j) for i, j in candidate_pairs(cell)
            if not cell.acm.allowed(cell.geom_links[i], cell.geom_links[j])]


def activate_pairs(cell) -> None:
    """Install the active pairs, in the same order, on both collision models (done once in build_cell)."""
    import pinocchio as pin
    pairs = active_pairs(cell)
    for gm in (cell.mesh_model, cell.hull_model):
        gm.removeAllCollisionPairs()
        for i, j in pairs:
            gm.addCollisionPair(pin.CollisionPair(i, j))
