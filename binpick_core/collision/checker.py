"""The exact, fast collision checker (the cell's ACM is :mod:`binpick_core.collision.acm`).

Exactness: every link mesh is wrapped by its convex hull (hull ⊇ mesh), so "hulls apart ⇒ meshes apart".
The checker tests all active pairs on hulls in one C++ call and re-tests only the pairs whose hulls touch on
the meshes. Its answers therefore equal a pure mesh check, at close to hull speed.

Clearance is the robot's distance to the environment (obstacles and bin, not its own links), exact and lazy:
bounding spheres of the robot's geometries against the obstacles' AABBs bound every pair from below, and GJK
runs only on the pairs (and, along a motion, the states) whose bound can still beat the best distance found.
"""

from __future__ import annotations

import warnings

import numpy as np

from .acm import robot_geoms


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
        robot = robot_geoms(cell)
        env = [(k, (a if a in robot else b), (b if a in robot else a)) for k, (a, b) in enumerate(self.pairs)
               if (a in robot) != (b in robot)]
        moving = sorted({r for _, r, _ in env})
        spheres, radius, half = [], {}, []
        for g in moving:
            geom = gos[g].geometry
            geom.computeLocalAABB()
            spheres.append((g, np.asarray(geom.aabb_center, float)))
            radius[g] = geom.aabb_radius
            half.append(0.5 * (np.asarray(geom.aabb_local.max_) - np.asarray(geom.aabb_local.min_)))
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
        # ... and the same geometry's local AABB (centre as the sphere's): its world AABB is often much tighter
        # than the sphere around a long link (upper arm, forearm), so fewer pairs reach GJK
        self._box_rotation = np.array([gos[g].placement.rotation for g, _ in spheres]).reshape(-1, 3, 3)
        self._box_half = np.array(half).reshape(-1, 3)
        # clearance leaves out the pairs whose distance cannot change (the ACM's constant-distance pairs)
        links, constant = cell.geom_links, getattr(cell.acm, "constant", {})
        env = [e for e in env if frozenset((links[e[1]], links[e[2]])) not in constant]
        self._env = [k for k, _, _ in env]
        self.clearance_pairs = tuple(self._env)  # indices into self.pairs: what clearance measures
        self._env_sphere = np.array([moving.index(r) for _, r, _ in env], int)
        self._env_radius = np.array([radius[r] for _, r, _ in env])
        self._env_lo = np.array([boxes[o][0] for _, _, o in env]).reshape(-1, 3)
        self._env_hi = np.array([boxes[o][1] for _, _, o in env]).reshape(-1, 3)

    def new_attempt(self) -> None:
        """A planning attempt starts (what a checker remembers of states lasts one attempt)."""

    def in_collision(self, q) -> bool:
        """Exact (= pure mesh) answer: hulls first, meshes only when some hulls touch."""
        pin = self._pin
        self.checks += 1
        q = np.asarray(q, dtype=float)
        if not pin.computeCollisions(self.model, self.data, self._hull_bp, q, True):
            return False
        return bool(pin.computeCollisions(self.model, self.data, self._mesh_bp, q, True))

    def motion_in_collision(self, a, b, n) -> bool:
        """OMPL's discrete check of the motion a → b with ``n`` segments (its states, its order): some state is in
        collision. :class:`~binpick_core.collision.exact_filter.FilteredChecker` does the same in one compiled call."""
        return any(self.in_collision(q) for q in motion_states(np.asarray(a, float), np.asarray(b, float), int(n)))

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
    BOX_SLACK = 1e-7  # m off the box bound (a tight one): GJK's tolerance, hull vs mesh AABB in the last bits

    def clearance(self, q, exact: bool = False) -> float:
        """Distance [m] from the robot to the environment (the obstacles; ≤ 0 in contact): the minimum over the
        active robot–obstacle pairs. Self pairs are left out as MoveIt's distance to the world leaves them out:
        on the UR5 the forearm and wrist-2 hulls sit ~1.4 cm apart in every pose and would make any clearance
        objective constant. Hull distances (default) are a lower bound of the mesh distances, so the value is
        conservative; ``exact=True`` gives the mesh value."""
        return self.clearance_along(np.asarray(q, dtype=float)[None], exact)

    def clearance_along(self, Q, exact: bool = False) -> float:
        """The smallest :meth:`clearance` over the states ``Q`` (n × nq), e.g. along a motion.

        Exact but lazy: each robot geometry lies in its bounding sphere and in its box (local AABB), each obstacle
        in its world AABB, so ``|centre − AABB| − radius`` and the distance of the two AABBs bound a (state, pair)
        distance from below. All bounds of all states come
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
            # (the result coal returns: reading it back from distanceResults costs a Python proxy per call)
            d = pin.computeDistance(self.cell.hull_model, self.hull_data, k).min_distance
            if exact and d < best:  # hull ≤ mesh: only pairs whose hull beats the best need the mesh
                d = pin.computeDistance(self.cell.mesh_model, self.mesh_data, k).min_distance
            best = min(best, d)
        return float(best)

    def _clearance_bounds(self, Q):
        """Lower bounds of the (state, pair) distances of :meth:`clearance_along` (state-major, flat) and the
        increasing order of the smallest of them (here all; the filtered checker computes the same bounds
        compiled and orders only the smallest: every bound left out is larger than those it orders)."""
        R, t = self._fk(Q)  # n × joints × 3 × 3, n × joints × 3
        Rs = R[:, self._sphere_joint]
        centres = np.einsum("nsij,sj->nsi", Rs, self._sphere_centre) + t[:, self._sphere_joint]
        c = centres[:, self._env_sphere]  # n × pairs × 3
        gap = np.maximum(np.maximum(self._env_lo - c, c - self._env_hi), 0.0)
        sphere = np.sqrt(np.einsum("npi,npi->np", gap, gap)) - self._env_radius - self.FK_SLACK
        # the geometry's box, rotated into the world, in its world AABB (half sides Σ_b |R_ab|·h_b)
        e = np.einsum("nsij,sj->nsi", np.abs(Rs @ self._box_rotation), self._box_half)[:, self._env_sphere]
        gap = np.maximum(np.maximum(self._env_lo - (c + e), (c - e) - self._env_hi), 0.0)
        box = np.sqrt(np.einsum("npi,npi->np", gap, gap)) - self.BOX_SLACK
        bound = np.maximum(sphere, box).ravel()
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


_ORDERS: dict = {}


def ompl_order(n: int) -> np.ndarray:
    """Fractions k/n of the interior states OMPL's DiscreteMotionValidator checks, in its order: a FIFO queue of
    index ranges, starting with [1, n − 1], each range's midpoint first, then its two halves."""
    if n not in _ORDERS:
        out, queue, head = [], [(1, n - 1)] if n >= 2 else [], 0
        while head < len(queue):
            lo, hi = queue[head]
            head += 1
            mid = (lo + hi) // 2
            out.append(mid / n)  # (double) mid / (double) nd, as OMPL
            if lo < mid:
                queue.append((lo, mid - 1))
            if hi > mid:
                queue.append((mid + 1, hi))
        _ORDERS[n] = np.array(out, float)
    return _ORDERS[n]


def motion_states(a, b, n):
    """The states OMPL's DiscreteMotionValidator checks on a → b with ``n`` segments, in its order."""
    t = ompl_order(n)
    Q = np.empty((len(t) + 1, len(a)))
    Q[0] = b  # OMPL checks the end state first
    Q[1:] = a + (b - a) * t[:, None]  # RealVectorStateSpace::interpolate: from + (to − from)·t
    return Q
