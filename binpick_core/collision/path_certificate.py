"""Continuous certification of joint-space paths: no configuration on any segment is in collision.

Conservative advancement on distances. Along a straight joint segment a → b, q(t) = a + t·(b − a), every point
of geometry g moves at most Σ_j r[g, j]·|b_j − a_j| per unit t, so the distance of a pair (g, h) changes at most
at the rate L = Σ_j (r[g, j] + r[h, j])·|Δq_j| (only the joints that move one of the two and not both: a joint
moving both keeps their relative pose). r[g, j] bounds the distance of g's points from joint j's axis over the
segment: the smaller of the static bound (:func:`sweep_bounds.geometry_sweep_radii`) and the segment's own lever — the
distance of g's bounding sphere from the axis at the segment's start, plus its radius, plus what the joints
between j and g can move it over the segment (in the frame of joint j's body only those move g). A prismatic joint
moves every point it carries by its own stroke, r[g, j] = 1 (a mimic joint: its multiplier; a leader and its
mimic, reading one coordinate, add up). With lower
bounds D_a, D_b of the pair's distance at t_a, t_b, every distance on [t_a, t_b] is at least

    (D_a + D_b − L·(t_b − t_a)) / 2,

so the stretch is free when that is > 0; otherwise it is split at its middle, where the distance is computed,
until it is free, a computed distance is ≤ 0 (a collision, the path fails), or L·(t_b − t_a) ≤ 2·``tol``.

Tolerance: a certified path has, for every active pair of the checker (self and environment), no configuration
anywhere on it that penetrates deeper than ``tol`` (default 1e-5 m = 0.01 mm); every configuration the
certificate evaluated is exactly (on the meshes) collision-free. Distances come in three levels, each a lower
bound of the next: bounding sphere against sphere/world AABB (vectorised, all pairs at once), convex hull (GJK),
mesh (exact); a pair is raised a level only where the lower one cannot decide, so most pairs of most segments
are decided by the spheres at the two waypoints.

The same pass measures the path's continuous minimum clearance (robot to environment, on the pairs of
:attr:`CollisionChecker.clearance_pairs`): the smallest exact distance at an evaluated configuration, refined
until no configuration on the path can be closer by more than ``clearance_tol`` (default 1 mm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import BinpickError
from .sweep_bounds import geometry_sweep_radii

TOL = 1e-5  # m, the certificate's penetration tolerance (0.01 mm)
CLEARANCE_TOL = 1e-3  # m, how far the true continuous minimum clearance may lie below the reported one
HULL_BISECT = 0.005  # m: a self pair's hull distance above this is refined by bisection, below by the mesh


@dataclass
class Certificate:
    free: bool  # every segment certified (to ``tol``)
    collision_at: np.ndarray | None = None  # a colliding configuration (not free)
    pair: tuple = ()  # its link pair
    min_clearance: float = float("nan")  # m, continuous minimum over the path (within clearance_tol); nan if off
    states: int = 0  # placements of a configuration (waypoints, bisection midpoints; a return to one counts)
    distances: int = 0  # GJK distance queries (hull or mesh)
    segments: int = 0  # path segments certified
    split: int = 0  # of which needed a bisection (the others closed from their two waypoints)


class PathCertifier:
    """Certifies paths for one :class:`CollisionChecker` (shares its pinocchio/coal scratch data: one thread)."""

    def __init__(self, checker, tol: float = TOL, clearance_tol: float = CLEARANCE_TOL):
        cell = checker.cell
        self.checker, self.cell, self.tol, self.clearance_tol = checker, cell, float(tol), float(clearance_tol)
        self._pin = checker._pin
        gos = cell.mesh_model.geometryObjects
        pairs = np.array(checker.pairs, int).reshape(-1, 2)
        self.pairs = pairs
        r = geometry_sweep_radii(cell)
        a, b = pairs[:, 0], pairs[:, 1]
        self.is_mesh = np.array([_is_mesh(gos[i].geometry) or _is_mesh(gos[j].geometry) for i, j in checker.pairs])
        # bounding spheres of moving geometries (joint frame), world AABBs of fixed ones
        moving = [g for g in range(len(gos)) if gos[g].parentJoint != 0]
        centre, radius, joint = {}, {}, {}
        for g in moving:
            geom = gos[g].geometry
            geom.computeLocalAABB()
            centre[g] = gos[g].placement.act(np.asarray(geom.aabb_center, float))
            radius[g], joint[g] = geom.aabb_radius, gos[g].parentJoint
        lo, hi = {}, {}
        for g in range(len(gos)):
            if gos[g].parentJoint == 0:
                geom, M = gos[g].geometry, gos[g].placement
                geom.computeLocalAABB()
                l, h = np.asarray(geom.aabb_local.min_), np.asarray(geom.aabb_local.max_)
                c = np.array([[x, y, z] for x in (l[0], h[0]) for y in (l[1], h[1]) for z in (l[2], h[2])])
                w = c @ M.rotation.T + M.translation
                lo[g], hi[g] = w.min(0), w.max(0)
        self._moving = moving
        self._sph_joint = np.array([joint[g] for g in moving], int)
        self._sph_centre = np.array([centre[g] for g in moving]).reshape(-1, 3)
        idx = {g: k for k, g in enumerate(moving)}
        # per pair: sphere index of the first geometry (always moving), and either a second sphere or an AABB
        first = np.where(np.isin(a, moving), a, b)
        second = np.where(np.isin(a, moving), b, a)
        self._s1 = np.array([idx[g] for g in first], int)
        self._self = np.isin(second, moving)
        self._s2 = np.array([idx.get(g, 0) for g in second], int)
        self._r = np.array([radius[g] for g in first]) + np.where(
            self._self, [radius.get(g, 0.0) for g in second], 0.0)
        big = np.full(3, np.inf)
        self._lo = np.array([lo.get(g, big) for g in second]).reshape(-1, 3)
        self._hi = np.array([hi.get(g, -big) for g in second]).reshape(-1, 3)
        # per moving sphere and joint: does the joint move it, and the static rate r[g, j] (an upper cap)
        motions = [_joint_motion(cell, j) for j in range(1, cell.model.njoints)]
        self._axes = np.array([m[0] for m in motions])  # rotation axes in the joint frames (0: none)
        self._scale = np.array([m[1] for m in motions])  # |Δ joint / Δq| (a mimic's multiplier, else 1)
        self._slides = np.array([m[2] for m in motions], bool)  # prismatic: a point moves scale·|Δq|, any lever
        self._jq = np.array([cell.model.joints[j].idx_q for j in range(1, cell.model.njoints)])
        self._moves = np.array([[_on_chain(cell.model, k, j) for k in range(1, cell.model.njoints)]
                                for j in self._sph_joint], bool).reshape(len(moving), -1)  # spheres × joints
        self._r_moving = r[moving]  # spheres × nq
        self._rad_moving = np.array([radius[g] for g in moving])
        links = cell.geom_links
        self._names = [(links[i], links[j]) for i, j in checker.pairs]
        self._hull_level = np.where(self.is_mesh, 1, 2).astype(np.int8)  # a pair's level once its hull is known
        self._hull_level_of = self._hull_level.tolist()
        self.clearance_mask = np.zeros(len(pairs), bool)
        self.clearance_mask[list(checker.clearance_pairs)] = True

    def _segment_rates(self, R, t, c, Q):
        """pairs × nq rates for every segment (segments × pairs × nq): the static rates capped by the
        configuration's own lever: distance of the geometry's sphere from joint j's axis at the segment start, plus
        what the joints below j can add to it over the segment."""
        nseg = len(Q) - 1
        dq = np.abs(np.diff(Q, axis=0))  # segments × nq
        o = t[:-1, 1:]  # segments × joints × 3 (world origins of joints 1..)
        w = np.einsum("njab,jb->nja", R[:-1, 1:], self._axes)  # world axes
        cs = c[:-1]  # segments × spheres × 3
        v = cs[:, :, None, :] - o[:, None, :, :]  # seg × sph × joints × 3
        along = np.einsum("nsja,nja->nsj", v, w)
        d_axis = np.sqrt(np.maximum(np.einsum("nsja,nsja->nsj", v, v) - along ** 2, 0.0))
        rm = np.where(self._moves, self._r_moving[:, self._jq], 0.0)  # spheres × joints (static)
        # joints below j (in the chain order of the q indices) add at most Σ_k>j r[g,k]·|Δq_k|
        contrib = rm[None] * dq[:, None, self._jq]  # seg × sph × joints
        below = np.cumsum(contrib[:, :, ::-1], axis=2)[:, :, ::-1] - contrib
        lever = d_axis + self._rad_moving[None, :, None] + below
        lever = np.where(self._slides, 1.0, lever) * self._scale  # a prismatic joint moves every point alike
        rate = np.where(rm[None] > 0, np.minimum(rm[None], lever), 0.0)  # seg × sph × joints
        out = np.zeros((nseg, len(self.pairs), self.cell.nq))
        r1 = rate[:, self._s1][..., :]  # seg × pairs × joints
        r2 = np.where(self._self[None, :, None], rate[:, self._s2], 0.0)
        m1 = rm[self._s1] > 0
        m2 = np.where(self._self[:, None], rm[self._s2] > 0, False)
        # (a leader and its mimic read one q: their rates add)
        np.add.at(out, (slice(None), slice(None), self._jq), r1 * (m1 & ~m2) + r2 * (m2 & ~m1))
        return out

    # -- distance levels -----------------------------------------------------------------------------------
    def _sphere_bounds(self, Q) -> np.ndarray:
        """n × pairs lower bounds of every pair's distance from bounding spheres (and world AABBs); also keeps
        the per-segment rates (:meth:`_segment_rates`)."""
        R, t = self.checker._fk(Q)
        c = np.einsum("nsij,sj->nsi", R[:, self._sph_joint], self._sph_centre) + t[:, self._sph_joint]
        c1, c2 = c[:, self._s1], c[:, self._s2]
        gap = np.maximum(np.maximum(self._lo - c1, c1 - self._hi), 0.0)
        d_box = np.sqrt(np.einsum("npi,npi->np", gap, gap))
        d_sph = np.linalg.norm(c1 - c2, axis=2)
        self._rates = self._segment_rates(R, t, c, Q) if len(Q) > 1 else None
        # (1e-9: the vectorised FK may differ from pinocchio's in the last bits)
        return np.where(self._self, d_sph, d_box) - self._r - 1e-9

    def _place(self, q):
        if self._placed is not q:
            pin, cell, ck = self._pin, self.cell, self.checker
            pin.updateGeometryPlacements(ck.model, ck.data, cell.hull_model, ck.hull_data, q)
            self._mesh_placed = False
            self._placed = q
            self.states += 1

    def _distances(self, model, data, ks, as_list=False):
        compute = self._pin.computeDistance
        out = [compute(model, data, k).min_distance for k in (ks.tolist() if isinstance(ks, np.ndarray) else ks)]
        self.distances += len(out)
        return out if as_list else np.array(out)

    def _hull(self, q, ks, as_list=False):
        self._place(q)
        return self._distances(self.cell.hull_model, self.checker.hull_data, ks, as_list)

    def _mesh(self, q, ks, as_list=False):
        self._place(q)
        ck = self.checker
        if not self._mesh_placed:
            self._pin.updateGeometryPlacements(ck.model, ck.data, self.cell.mesh_model, ck.mesh_data)
            self._mesh_placed = True
        return self._distances(self.cell.mesh_model, ck.mesh_data, ks, as_list)

    def _raise(self, q, ks, D, level, need, clear):
        """Raise the lower bounds ``D`` (levels ``level``) of pairs ``ks`` at ``q`` where they are ≤ ``need``
        (in place): spheres → hull; hull → mesh for clearance pairs (``clear``: their value is the mesh's) and
        where the hull is closer than ``HULL_BISECT``. Elsewhere a hull distance certifies by bisection alone: a
        hull query costs ~1/10 of a mesh–mesh one. A primitive pair's hull distance is already exact."""
        sel = ((D <= need) & (level == 0)).nonzero()[0]
        if len(sel):
            D[sel] = self._hull(q, ks[sel])
            level[sel] = np.where(self.is_mesh[ks[sel]], 1, 2)
        sel = ((level == 1) & (D <= np.where(clear, need, np.minimum(need, HULL_BISECT)))).nonzero()[0]
        if len(sel):
            D[sel] = self._mesh(q, ks[sel])
            level[sel] = 2

    def _raise_at(self, q, ks, D, level, idx, need, clear):
        """:meth:`_raise` on plain lists: the positions ``idx`` of ``ks``/``D``/``level`` with their ``need``."""
        sel = [i for i, n in zip(idx, need) if level[i] == 0 and D[i] <= n]
        if sel:
            for i, d in zip(sel, self._hull(q, [ks[i] for i in sel], as_list=True)):
                D[i], level[i] = d, self._hull_level_of[ks[i]]
        sel = [i for i, n in zip(idx, need) if level[i] == 1 and D[i] <= (n if clear[i] else min(n, HULL_BISECT))]
        if sel:
            for i, d in zip(sel, self._mesh(q, [ks[i] for i in sel], as_list=True)):
                D[i], level[i] = d, 2

    class _Bisection:
        """The stretches of one segment after its first (its pairs open at the two waypoints), bisected as
        :meth:`PathCertifier.certify` describes: a stack, last in first out, each stretch with its pairs."""

        def __init__(self, cert, qs, qe, Lseg, clear_of, best):
            self.c, self.qs, self.dq, self.Lseg, self.clear_of, self.best, self.mids = \
                cert, qs, qe - qs, Lseg, clear_of, best, 0

        def run(self, ta, tb, qa, qb, ks, Da, Db, la, lb, target):
            """Bisect the first stretch (``target``: its pairs' targets when it was opened); the colliding
            (configuration, pair) or None."""
            c, tol, ctol = self.c, self.c.tol, self.c.clearance_tol
            stack = [(ta, tb, qa, qb, ks, Da, Db, la, lb, target)]
            while stack:
                ta, tb, qa, qb, ks, Da, Db, la, lb, target = stack.pop()
                w, n = tb - ta, len(ks)
                L = [self.Lseg[k] * w for k in ks]
                clear = [self.clear_of[k] for k in ks]
                if target is None:  # (a stretch from a bisection: the targets of now)
                    cur = max(-tol, self.best - ctol)
                    target = [cur if x else -tol for x in clear]
                    sub = [i for i in range(n) if (Da[i] + Db[i] - L[i]) / 2 < target[i]]
                    if not sub:
                        continue
                    c._raise_at(qa, ks, Da, la, sub, [L[i] + 2 * target[i] - Db[i] for i in sub], clear)
                    c._raise_at(qb, ks, Db, lb, sub, [L[i] + 2 * target[i] - Da[i] for i in sub], clear)
                    sel = [i for i in range(n) if (Da[i] + Db[i] - L[i]) / 2 < target[i]]
                    if not sel:
                        continue
                    ks, L, clear, target = [ks[i] for i in sel], [L[i] for i in sel], [clear[i] for i in sel], \
                        [target[i] for i in sel]
                    Da, Db, la, lb = [Da[i] for i in sel], [Db[i] for i in sel], [la[i] for i in sel], \
                        [lb[i] for i in sel]
                    n = len(ks)
                # resolved to the tolerance: no penetration deeper than tol (min ≥ (Da + Db − L)/2 ≥ −tol, or
                # the stretch is that short), and for a clearance pair the stretch is within ctol of its ends
                if all(L[i] <= 2 * tol or (clear[i] and L[i] <= 2 * ctol and (Da[i] + Db[i] - L[i]) / 2 >= -tol)
                       for i in range(n)):
                    continue
                tm = 0.5 * (ta + tb)
                qm = self.qs + tm * self.dq
                self.mids += 1
                Dm = c._hull(qm, ks, as_list=True)
                lm = [c._hull_level_of[k] for k in ks]
                # the mesh where the hull cannot close a half or shows contact
                c._raise_at(qm, ks, Dm, lm, range(n),
                            [max(L[i] / 2 + 2 * target[i] - min(Da[i], Db[i]), 0.0) for i in range(n)], clear)
                for i in range(n):
                    if lm[i] == 2 and Dm[i] <= 0:
                        return qm, ks[i]
                cm = [Dm[i] for i in range(n) if lm[i] == 2 and clear[i]]
                if cm:
                    self.best = min(self.best, min(cm))
                stack.append((ta, tm, qa, qm, ks, Da, Dm, la, lm, None))
                stack.append((tm, tb, qm, qb, ks, list(Dm), Db, list(lm), lb, None))
            return None

    # -- the certificate ------------------------------------------------------------------------------------
    def certify(self, Q, clearance: bool = True) -> Certificate:
        """Certify the piecewise-linear path through the waypoints ``Q`` (n × nq); see the module doc."""
        Q = np.ascontiguousarray(np.asarray(Q, float).reshape(-1, self.cell.nq))
        self._placed, self._mesh_placed, self.states, self.distances = None, False, 0, 0
        tol, ctol, P = self.tol, self.clearance_tol, len(self.pairs)
        want_clear = clearance and self.clearance_mask.any()
        best = self.checker.clearance_along(Q, exact=True) if want_clear else np.inf
        D = self._sphere_bounds(Q)  # waypoints × pairs, raised in place as needed
        level = np.zeros(D.shape, np.int8)
        wq = [Q[i] for i in range(len(Q))]  # one object per waypoint: placement cache key
        allk = np.arange(P)
        for i in range(len(Q)):  # a waypoint in contact fails as such (start/goal/waypoint)
            self._raise(wq[i], allk, D[i], level[i], 0.0, False)
            bad = ((D[i] <= 0) & (level[i] == 2)).nonzero()[0]
            if len(bad):
                return self._fail(wq[i], bad[0])
        split = 0
        clear_all = self.clearance_mask & want_clear
        clear_of = clear_all.tolist()
        for s in range(len(Q) - 1):
            Lseg = self._rates[s] @ np.abs(Q[s + 1] - Q[s])
            # the whole segment, all pairs (numpy): the bounds at the waypoints, raised in the shared rows
            Da, Db, la, lb_ = D[s], D[s + 1], level[s], level[s + 1]
            target = np.where(clear_all, max(-tol, best - ctol), -tol)
            open_ = (Da + Db - Lseg) / 2 < target
            if not open_.any():
                continue
            # what an end must reach for the stretch to close, given the other end
            self._raise(wq[s], allk, Da, la, np.where(open_, Lseg + 2 * target - Db, -np.inf), clear_all)
            self._raise(wq[s + 1], allk, Db, lb_, np.where(open_, Lseg + 2 * target - Da, -np.inf), clear_all)
            sel = ((Da + Db - Lseg) / 2 < target).nonzero()[0]
            if not len(sel):
                continue
            # the stretches left have a few pairs each (1–3 mostly): plain floats from here, in the same order
            # of operations (the same doubles), cost numpy's per-call overhead many times over
            bisect = self._Bisection(self, Q[s], Q[s + 1], Lseg.tolist(), clear_of, best)
            hit = bisect.run(0.0, 1.0, wq[s], wq[s + 1], sel.tolist(), Da[sel].tolist(), Db[sel].tolist(),
                             la[sel].tolist(), lb_[sel].tolist(), target[sel].tolist())
            best = bisect.best
            if hit is not None:
                return self._fail(*hit)
            split += bisect.mids > 0
        return Certificate(True, min_clearance=float(best) if want_clear else float("nan"), states=self.states,
                           distances=self.distances, segments=len(Q) - 1, split=split)

    def _fail(self, q, k) -> Certificate:
        return Certificate(False, collision_at=np.array(q, float), pair=self._names[int(k)], states=self.states,
                           distances=self.distances)


def _joint_motion(cell, j):
    """(unit rotation axis in joint j's frame or 0, |Δ joint / Δq|, prismatic) of joint j: a revolute joint turns
    a point at its lever, a prismatic one moves every point by its stroke (a mimic joint by its multiplier's
    share of its leader's coordinate); a locked joint never moves (Δq = 0)."""
    import pinocchio as pin
    from .sweep_bounds import _scaling
    model = cell.model
    jm = model.joints[j]
    q = jm.idx_q
    if jm.nq <= 1 and cell.lower[q] == cell.upper[q]:  # (a mimic joint reads its leader's q)
        return np.zeros(3), 0.0, False  # a locked joint (the Panda's fingers) never moves: Δq = 0, no rate
    jd = jm.createData()
    jm.calc(jd, pin.neutral(model))
    S = np.asarray(jd.S).ravel()
    v, w = np.linalg.norm(S[:3]), np.linalg.norm(S[3:])
    if S.size != 6 or (v > 0) == (w > 0):
        raise BinpickError(f"planning.certify: joint {model.names[j]} is neither revolute nor prismatic; the "
                           f"certificate bounds those only (set planning.certify=false for this robot)")
    scale = max(v + w, _scaling(model, j))  # (whether or not S holds a mimic's multiplier)
    return (np.zeros(3), scale, True) if v > 0 else (S[3:] / w, scale, False)


def _on_chain(model, k: int, j: int) -> bool:
    """Joint k is joint j or one of its ancestors (it moves what hangs on j)."""
    j = int(j)
    while j > 0:
        if j == k:
            return True
        j = model.parents[j]
    return False


def _is_mesh(geom) -> bool:
    import coal
    return isinstance(geom, coal.BVHModelBase)
