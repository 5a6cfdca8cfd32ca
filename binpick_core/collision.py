"""Allowed-collision matrix and the exact, fast collision checker.

Exactness: every link mesh is wrapped by its convex hull (hull ⊇ mesh), so "hulls apart ⇒ meshes apart".
The checker tests all active pairs on hulls in one C++ call and re-tests only the pairs whose hulls touch on
the meshes. Its answers therefore equal a pure mesh check, at close to hull speed.

Clearance is the robot's distance to the environment (obstacles and bin, not its own links), exact and lazy:
bounding spheres of the robot's geometries against the obstacles' AABBs bound every pair from below, and GJK
runs only on the pairs (and, along a motion, the states) whose bound can still beat the best distance found.

The allowed-collision matrix (ACM) is computed by sampling as MoveIt's setup assistant does — adjacent
links, pairs in collision at the default pose, pairs always in collision, pairs never in collision in N random
configurations — written and read as SRDF ``<disable_collisions link1 link2 reason/>`` and cached on disk
by the cell hash and the version of the code that computes it (:func:`acm_path`). Robot-vs-obstacle pairs are
only ever disabled when they are *always* in collision: "never in N samples" is no proof of safety against the
scene.
"""

from __future__ import annotations

import functools
import hashlib
import os
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import numpy as np

from . import BinpickError
from .files import write_text_atomic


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

    def to_srdf(self, robot_name: str = "robot") -> str:
        root = ET.Element("robot", name=robot_name, constant_samples=str(CONSTANT_SAMPLES))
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


def _robot_geoms(cell) -> set[int]:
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
    robot = _robot_geoms(cell)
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
    robot_links = {cell.geom_links[i] for i in _robot_geoms(cell)}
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
ACM_CODE = ("collision.py", "cell.py", "cell_schema.py", "geometry_io.py")
ACM_PACKAGES = ("pin", "coal")


@functools.lru_cache(maxsize=None)
def acm_version() -> str:
    """8 hex digits naming the ACM's code and library versions (part of the cache file's name)."""
    h = hashlib.sha256()
    here = Path(__file__).resolve().parent
    for name in ACM_CODE:
        h.update(name.encode() + b"\0" + (here / name).read_bytes())
    for pkg in ACM_PACKAGES:
        try:
            h.update(f"{pkg}={metadata.version(pkg)}".encode())
        except metadata.PackageNotFoundError:
            h.update(f"{pkg}=absent".encode())
    return h.hexdigest()[:8]


def acm_path(cell, cache_dir=None) -> Path:
    """``<cache>/acm_<cell hash>_<acm_version>.srdf``. The cache is shared by every checkout and process of a
    machine: keyed by the cell alone, a matrix computed by other code (another branch, an older release, other
    pin/coal versions) was silently reused — and one that differs only in its constant-distance pairs changes
    ``min_clearance`` and nothing else (that was the two-node map's unexplained difference, docs/robustness.md)."""
    return cache_root(cache_dir) / f"acm_{cell.hash}_{acm_version()}.srdf"


def load_or_compute_acm(cell, cache_dir=None) -> AllowedCollisionMatrix:
    """ACM from :func:`acm_path`, computed and written atomically when missing."""
    check_fixed_base(cell)  # (no ACM sample shows it: fixed pairs are never checked)
    path = acm_path(cell, cache_dir)
    if path.is_file():
        try:
            acm = AllowedCollisionMatrix.from_srdf(path.read_text(), set(cell.geom_links), str(path))
        except BinpickError:
            acm = None  # a damaged cache is recomputed, not trusted
        if acm is not None:  # (a user-edited file may allow such pairs)
            robot = {cell.geom_links[i] for i in _robot_geoms(cell)}
            check_environment_pairs(cell, [p for p, why in acm.disabled.items()
                                           if why == "Always" and len(p & robot) == 1])
            return acm
    acm = compute_acm(cell)
    write_text_atomic(path, acm.to_srdf(cell.spec.name))
    return acm


def collision_report(cell) -> str:
    """The cell's collision report: what is checked, what the ACM disables and why, and the constant-distance
    pairs that are checked but left out of the clearance."""
    acm = cell.acm
    pairs = active_pairs(cell)
    robot = _robot_geoms(cell)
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


class CollisionChecker:
    """Exact collision and clearance queries for one thread (owns its pinocchio/coal scratch data)."""

    def __init__(self, cell):
        import pinocchio as pin
        self._pin = pin
        self.cell = cell
        self.model = cell.model
        self.data = cell.model.createData()
        self.hull_data = pin.GeometryData(cell.hull_model)
        self.mesh_data = pin.GeometryData(cell.mesh_model)
        # pinocchio's requests (boolean collision, GJK warm-started from the previous query, relative GJK
        # tolerance 1e-6) miss penetrations of up to mm near contact (e.g. box vs cylinder) and make the answer
        # depend on the query history. Cold starts and a tight tolerance make every answer exact and a function of q.
        for gd in (self.hull_data, self.mesh_data):
            for req in list(gd.collisionRequests) + list(gd.distanceRequests):  # distances likewise (clearance)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", DeprecationWarning)
                    req.enable_cached_gjk_guess = False
                req.gjk_tolerance = 1e-9
        self.pairs = [(p.first, p.second) for p in cell.mesh_model.collisionPairs]
        # Broad phase (AABB overlap test per active pair before the narrow phase): most pairs are far apart at
        # any q. The naive manager measured fastest here for ~130 pairs (8 µs vs 13 µs for the AABB tree,
        # benchmarks/results/bench_check_cost.txt).
        self._hull_bp = pin.BroadPhaseManager_NaiveCollisionManager(cell.model, cell.hull_model,
                                                                              self.hull_data)
        self._mesh_bp = pin.BroadPhaseManager_NaiveCollisionManager(cell.model, cell.mesh_model,
                                                                              self.mesh_data)
        self._init_chain_fk()
        self._init_environment_bounds(cell)
        self.checks = 0

    def _init_chain_fk(self):
        """Joint placements and axes for :meth:`_fk` (a chain of revolute joints; other robots use pinocchio)."""
        model, self._chain = self.model, None
        parents, iq, PR, Pt, K = [], [], [], [], []
        for j in range(1, model.njoints):
            jm = model.joints[j]
            jd = jm.createData()
            jm.calc(jd, self._pin.neutral(model))
            S = np.asarray(jd.S).ravel()
            if jm.nq != 1 or np.any(S[:3]) or not np.isclose(np.linalg.norm(S[3:]), 1.0):
                return
            w = S[3:]
            parents.append(model.parents[j])
            iq.append(jm.idx_q)
            PR.append(model.jointPlacements[j].rotation)
            Pt.append(model.jointPlacements[j].translation)
            K.append([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        K = np.array(K, float)
        self._chain = parents, iq, np.array(PR), np.array(Pt), K, K @ K

    def _fk(self, Q):
        """World rotations and origins of every joint for a batch of configurations (n × njoints × ...; index 0
        is the world): one vectorized pass instead of a pinocchio call and reads per joint and state."""
        n, nj = len(Q), self.model.njoints
        R, t = np.empty((n, nj, 3, 3)), np.empty((n, nj, 3))
        R[:, 0], t[:, 0] = np.eye(3), 0.0
        if self._chain is None or n < 8:  # (numpy's per-call overhead loses below ~8 states)
            for i, q in enumerate(Q):
                self._pin.forwardKinematics(self.model, self.data, q)
                for j in range(1, nj):
                    R[i, j], t[i, j] = self.data.oMi[j].rotation, self.data.oMi[j].translation
            return R, t
        parents, iq, PR, Pt, K, KK = self._chain
        a = Q[:, iq, None, None]
        local = PR @ (np.eye(3) + np.sin(a) * K + (1.0 - np.cos(a)) * KK)  # Rodrigues, in the parent's frame
        for j, p in enumerate(parents, start=1):
            t[:, j] = t[:, p] + R[:, p] @ Pt[j - 1]
            R[:, j] = R[:, p] @ local[:, j - 1]
        return R, t

    def _init_environment_bounds(self, cell):
        """Robot–obstacle pairs, each robot geometry's bounding sphere (in its own frame) and each obstacle's
        world AABB, for the pruning in :meth:`clearance`."""
        gos = cell.mesh_model.geometryObjects
        robot = _robot_geoms(cell)
        env = [(k, (a if a in robot else b), (b if a in robot else a)) for k, (a, b) in enumerate(self.pairs)
               if (a in robot) != (b in robot)]
        moving = sorted({r for _, r, _ in env})
        spheres, radius = [], {}
        for g in moving:
            geom = gos[g].geometry
            geom.computeLocalAABB()
            spheres.append((g, np.asarray(geom.aabb_center, float)))
            radius[g] = geom.aabb_radius
        boxes = {}
        for o in {o for _, _, o in env}:
            geom, M = gos[o].geometry, gos[o].placement
            geom.computeLocalAABB()
            lo, hi = np.asarray(geom.aabb_local.min_), np.asarray(geom.aabb_local.max_)
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
            w = corners @ M.rotation.T + M.translation
            boxes[o] = (w.min(0), w.max(0))
        self._sphere_joint = np.array([gos[g].parentJoint for g, _ in spheres], int)
        self._sphere_centre = np.array([gos[g].placement.act(c) for g, c in spheres]).reshape(-1, 3)  # joint frame
        # clearance leaves out the pairs whose distance cannot change (the ACM's constant-distance pairs)
        links, constant = cell.geom_links, getattr(cell.acm, "constant", {})
        env = [e for e in env if frozenset((links[e[1]], links[e[2]])) not in constant]
        self._env = [k for k, _, _ in env]
        self.clearance_pairs = tuple(self._env)  # indices into self.pairs: what clearance measures
        self._env_sphere = np.array([moving.index(r) for _, r, _ in env], int)
        self._env_radius = np.array([radius[r] for _, r, _ in env])
        self._env_lo = np.array([boxes[o][0] for _, _, o in env]).reshape(-1, 3)
        self._env_hi = np.array([boxes[o][1] for _, _, o in env]).reshape(-1, 3)

    def in_collision(self, q) -> bool:
        """Exact (= pure mesh) answer: hulls first, meshes only when some hulls touch."""
        pin = self._pin
        self.checks += 1
        q = np.asarray(q, dtype=float)
        if not pin.computeCollisions(self.model, self.data, self._hull_bp, q, True):
            return False
        return bool(pin.computeCollisions(self.model, self.data, self._mesh_bp, q, True))

    def _mesh_hits(self, first_only: bool) -> list[int]:
        """After a hull call at q: all hull pairs, then meshes where hulls touch."""
        pin = self._pin
        pin.computeCollisions(self.cell.hull_model, self.hull_data, False)
        pin.updateGeometryPlacements(self.model, self.data, self.cell.mesh_model, self.mesh_data)
        out = []
        for k, r in enumerate(self.hull_data.collisionResults):
            if r.isCollision() and pin.computeCollision(self.cell.mesh_model, self.mesh_data, k):
                out.append(k)
                if first_only:
                    break
        return out

    def colliding_pairs(self, q) -> list[tuple[str, str]]:
        """Link names of every active pair in collision at q (exact)."""
        pin = self._pin
        q = np.asarray(q, dtype=float)
        pin.computeCollisions(self.model, self.data, self.cell.hull_model, self.hull_data, q, False)
        links = self.cell.geom_links
        return [(links[self.pairs[k][0]], links[self.pairs[k][1]]) for k in self._mesh_hits(first_only=False)]

    def mesh_in_collision(self, q) -> bool:
        """Reference: every active pair on the meshes, no hull filter."""
        return bool(self._pin.computeCollisions(self.model, self.data, self.cell.mesh_model, self.mesh_data,
                                                np.asarray(q, dtype=float), True))

    FK_SLACK = 1e-9  # m off the clearance bounds: their vectorized FK may differ from pinocchio's in the last bits

    def clearance(self, q, exact: bool = False) -> float:
        """Distance [m] from the robot to the environment (the obstacles; ≤ 0 in contact): the minimum over the
        active robot–obstacle pairs. Self pairs are left out as MoveIt's distance to the world leaves them out:
        on the UR5 the forearm and wrist-2 hulls sit ~1.4 cm apart in every pose and would make any clearance
        objective constant. Hull distances (default) are a lower bound of the mesh distances, so the value is
        conservative; ``exact=True`` gives the mesh value."""
        return self.clearance_along(np.asarray(q, dtype=float)[None], exact)

    def clearance_along(self, Q, exact: bool = False) -> float:
        """The smallest :meth:`clearance` over the states ``Q`` (n × nq), e.g. along a motion.

        Exact but lazy: each robot geometry lies in its bounding sphere and each obstacle in its world AABB, so
        ``|centre − AABB| − radius`` bounds a (state, pair) distance from below. All bounds of all states come
        from one vectorized step; (state, pair) distances are then computed in increasing bound until the next
        bound cannot beat the best found: ~25 GJK calls for a 14-state motion of the clearance objective instead
        of ~1400 (benchmarks/bench_thesis_bin.py: 234 µs vs 2737 µs)."""
        pin = self._pin
        Q = np.asarray(Q, dtype=float).reshape(-1, self.model.nq)
        if not self._env or not len(Q):
            return float("inf")
        bound, first = self._clearance_bounds(Q)
        best, placed, env, ne = np.inf, -1, self._env, len(self._env)
        for f in self._increasing(bound, first):
            b = float(bound[f])
            if b >= best and b > 0.0:  # (penetration depths are not bounded: go on while ≤ 0)
                break
            i, k = divmod(f, ne)
            k = env[k]
            if i != placed:
                pin.updateGeometryPlacements(self.model, self.data, self.cell.hull_model, self.hull_data, Q[i])
                if exact:
                    pin.updateGeometryPlacements(self.model, self.data, self.cell.mesh_model, self.mesh_data)
                placed = i
            pin.computeDistance(self.cell.hull_model, self.hull_data, k)
            d = self.hull_data.distanceResults[k].min_distance
            if exact and d < best:  # hull ≤ mesh: only pairs whose hull beats the best need the mesh
                pin.computeDistance(self.cell.mesh_model, self.mesh_data, k)
                d = self.mesh_data.distanceResults[k].min_distance
            best = min(best, d)
        return float(best)

    def _clearance_bounds(self, Q):
        """Lower bounds of the (state, pair) distances of :meth:`clearance_along` (state-major, flat) and the
        increasing order of the smallest of them (here all; the filtered checker computes the same bounds
        compiled and orders only the smallest: every bound left out is larger than those it orders)."""
        R, t = self._fk(Q)  # n × joints × 3 × 3, n × joints × 3
        centres = (np.einsum("nsij,sj->nsi", R[:, self._sphere_joint], self._sphere_centre)
                   + t[:, self._sphere_joint])
        c = centres[:, self._env_sphere]  # n × pairs × 3
        gap = np.maximum(np.maximum(self._env_lo - c, c - self._env_hi), 0.0)
        bound = (np.sqrt(np.einsum("npi,npi->np", gap, gap)) - self._env_radius).ravel() - self.FK_SLACK
        return bound, np.argsort(bound)

    @staticmethod
    def _increasing(bound, first):
        """Indices of ``bound`` in increasing order: ``first`` (its smallest, ordered), then the others (rare:
        the search stops long before)."""
        yield from first.tolist()
        if len(first) < len(bound):
            yield from np.argsort(bound)[len(first):].tolist()

    def _clearance_all(self, q, exact: bool = False) -> float:
        """Reference for tests and benchmarks: the same minimum from every robot–obstacle pair, no pruning."""
        pin = self._pin
        q = np.asarray(q, dtype=float)
        model = self.cell.mesh_model if exact else self.cell.hull_model
        gd = self.mesh_data if exact else self.hull_data
        pin.computeDistances(self.model, self.data, model, gd, q)
        return float(min((gd.distanceResults[k].min_distance for k in self._env), default=np.inf))
