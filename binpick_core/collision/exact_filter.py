"""An exact filter in front of coal: cheap proofs that a pair is apart, coal only on the pairs left.

:class:`FilteredChecker` gives the same verdict as :class:`~binpick_core.collision.checker.CollisionChecker` (coal: hulls
first, then meshes) at every state, because it only ever skips a pair with a *proof* that the pair is apart:

* **Sphere covers** (:func:`~binpick_core.collision.sphere_covers.sphere_cover`), built from each geometry's own data with
  enclosure by construction. A pair is apart when every sphere of one cover is farther than the sum of the radii
  (+ ``MARGIN``) from every sphere of the other; a box is tested exactly as a box.
* **Certificate tables** (:class:`~binpick_core.collision.grid_tables.Certificates`) for pairs whose relative pose depends
  on at most two revolute joints (read from the kinematic tree, so any robot): cells of those joints proven free
  by one coal distance and a bound on the pair's motion inside the cell. This clears pairs the spheres cannot
  separate, e.g. on the UR5 upper arm–base, forearm–wrist 2, which sit ~1.4 cm apart in most poses. The driver
  fills them once per cell hash where a run is long enough for them to pay (:func:`prepare`); a worker uses the
  filter only where they exist (:func:`make_checker`), else the exact checker.

What is left (a few % of states, a few pairs each) goes to coal exactly as the exact checker does it, per pair:
hull test, then the mesh test if the hulls touch. The tests are compiled (binpick_core/collision/kernels.py, numba).
"""

from __future__ import annotations

import os
import time

import numpy as np

from ..log import note
from .grid_tables import MARGIN, Certificates
from .checker import CollisionChecker, motion_states
from .acm import cache_root
from .kernel_cache import KERNELS
from .sphere_covers import _cluster, sphere_cover

TABLE_SAMPLES = 400  # uniform states to decide which tables pay
TABLE_PAYS = 0.05  # ... a table where the spheres flag a free pair in at least this fraction of them
GROUPS = 8  # a cover's spheres are tested in this many groups first
VERDICTS_KEPT = 100_000  # flagged states whose coal verdict an attempt remembers (then the memo starts afresh)


class FilteredChecker(CollisionChecker):
    """:class:`CollisionChecker` with the exact filter in front of :meth:`in_collision` (same verdicts)."""

    def __init__(self, cell, cache_dir=None, lazy=False):
        super().__init__(cell)
        from . import kernels as fk
        self._kern = fk
        gos = cell.mesh_model.geometryObjects
        ng = len(gos)
        self.geom_joint = np.array([go.parentJoint for go in gos], np.int64)
        centres, radii, start, end, reach = [], [], [], [], []
        groups, geo_g = [], []  # (centre, radius, first sphere, end sphere); per geometry its group range
        self.box_of = np.full(ng, -1, np.int64)
        boxes = []
        import coal
        for g, go in enumerate(gos):
            M, geom = go.placement, go.geometry
            box = None
            if isinstance(geom, coal.Box):  # boxes are tested as boxes (exact)
                box = np.asarray(geom.halfSide, float)
            elif g in cell.static_geoms and isinstance(geom, coal.Cylinder):  # a fixed cylinder: its box
                box = np.array([geom.radius, geom.radius, geom.halfLength], float)
            if box is not None:
                self.box_of[g] = len(boxes)
                boxes.append((M.rotation, M.translation, box))  # in the joint's frame
                C, r = np.asarray(M.translation, float)[None], np.array([float(np.linalg.norm(box))])
            else:
                C, r = sphere_cover(geom)
                C = C @ M.rotation.T + M.translation  # into the joint's frame
                lab = _cluster(C, GROUPS) if len(r) > GROUPS else np.zeros(len(r), int)
                order = np.argsort(lab, kind="stable")  # spheres of a group contiguous
                C, r, lab = C[order], r[order], lab[order]
                for h in np.unique(lab):
                    m = lab == h
                    gc = C[m].mean(0)
                    groups.append((gc, float(np.max(np.linalg.norm(C[m] - gc, axis=1) + r[m])) * (1 + 1e-12),
                                   sum(len(x) for x in radii) + int(np.flatnonzero(m)[0]),
                                   sum(len(x) for x in radii) + int(np.flatnonzero(m)[-1]) + 1))
            geo_g.append((geo_g[-1][1] if geo_g else 0, len(groups)))
            start.append(sum(len(x) for x in radii))
            centres.append(C)
            radii.append(r)
            end.append(start[-1] + len(r))
            reach.append(float(np.max(np.linalg.norm(C, axis=1) + r)))
        self.sph_c, self.sph_r = np.vstack(centres), np.concatenate(radii)
        self.grp_c = np.array([g[0] for g in groups], float).reshape(-1, 3)
        self.grp_r = np.array([g[1] for g in groups], float)
        self.grp_start = np.array([g[2] for g in groups], np.int64)
        self.grp_end = np.array([g[3] for g in groups], np.int64)
        self.geo_g0 = np.array([g[0] for g in geo_g], np.int64)
        self.geo_g1 = np.array([g[1] for g in geo_g], np.int64)
        self.sph_start, self.sph_end = np.array(start, np.int64), np.array(end, np.int64)
        self.covers = {g: (centres[g], radii[g]) for g in range(ng) if self.box_of[g] < 0}
        self.bs_c = np.empty((ng, 3))
        self.bs_r = np.empty(ng)
        for g in range(ng):  # bounding sphere of the cover (of a box: the sphere through its corners)
            c, R = centres[g], radii[g]
            mid = 0.5 * ((c - R[:, None]).min(0) + (c + R[:, None]).max(0))
            self.bs_c[g], self.bs_r[g] = mid, float(np.max(np.linalg.norm(c - mid, axis=1) + R)) * (1 + 1e-12)
        self.box_R = np.array([b[0] for b in boxes], float).reshape(-1, 3, 3)
        self.box_t = np.array([b[1] for b in boxes], float).reshape(-1, 3)
        self.box_h = np.array([b[2] for b in boxes], float).reshape(-1, 3)
        # each pair with a box, if any, on its second side (the kernel's tests are written that way round)
        side = [(b, a) if self.box_of[a] >= 0 and self.box_of[b] < 0 else (a, b) for a, b in self.pairs]
        self.pa = np.array([a for a, _ in side], np.int64)
        self.pb = np.array([b for _, b in side], np.int64)
        self.certs = Certificates(cell, self, self.pairs, reach, cache_dir, lazy)
        self._pack()
        self._clearance_data = tuple(np.ascontiguousarray(x, dt) for x, dt in (
            (self._sphere_joint, np.int64), (self._sphere_centre, float), (self._box_rotation, float),
            (self._box_half, float), (self._env_sphere, np.int64),
            (self._env_radius, float), (self._env_lo, float), (self._env_hi, float)))
        self._keep_paying_tables()
        self.flagged_states = 0  # states that needed coal on some pair
        self.flagged_pairs = 0
        self._verdicts = {}  # flagged state (its bytes) -> coal's verdict: an attempt re-checks 8-9 % of them

    def _keep_paying_tables(self, samples=TABLE_SAMPLES):
        """Use a table only for pairs the spheres often fail to separate although they are apart: on ``samples``
        seeded uniform states, with the tables off, count per pair "flagged but free" (coal). Proving cells
        costs ~10–100 µs each, so a table must save coal calls often to pay (UR5: base–upper arm, upper
        arm–pedestal, forearm–wrist 2 and a few more out of 22 candidates)."""
        ptab = self._I[self._LI[1 + 7]:self._LI[1 + 8]]  # I's part 8: the pair -> table map
        assert len(ptab) == len(self.pairs)
        cand = ptab.copy()
        ptab[:] = -1
        free = np.zeros(len(self.pairs), int)
        pin, cell = self._pin, self.cell
        for q in np.random.default_rng(0).uniform(cell.lower, cell.upper, (samples, self.model.nq)):
            nf, _ = self.flag(q)
            if not nf:
                continue
            pin.updateGeometryPlacements(self.model, self.data, cell.mesh_model, self.mesh_data, q)
            for k in self._flagged[:nf].tolist():
                if cand[k] >= 0 and not pin.computeCollision(cell.mesh_model, self.mesh_data, k):
                    free[k] += 1
        keep = (cand >= 0) & (free >= TABLE_PAYS * samples)
        ptab[keep] = cand[keep]
        self.certs.tab_of_pair[:] = np.where(keep, cand, -1)
        self.tables_used = [self.certs.names[t] for t in cand[keep]]

    def _pack(self):
        """Lay the kernel's arrays out as filter_kernels.check_packed reads them."""
        nj, ng, np_ = self.model.njoints, len(self.geom_joint), len(self.pairs)
        if self._chain is not None:
            parents, iq, PR, Pt, K, _ = self._chain
            axis = np.array([[k[2, 1], k[0, 2], k[1, 0]] for k in K], float)
        else:  # joint transforms from pinocchio (see flag)
            parents, iq = [-1] * (nj - 1), [0] * (nj - 1)
            PR, Pt, axis = np.zeros((nj - 1, 3, 3)), np.zeros((nj - 1, 3)), np.zeros((nj - 1, 3))
        c = self.certs
        floats = [PR, Pt, axis, self.bs_c, self.bs_r, self.sph_c, self.sph_r, self.box_R, self.box_t, self.box_h,
                  c.lo1, c.lo2, c.w, [MARGIN], self.grp_c, self.grp_r]
        ints = [parents, iq, self.geom_joint, self.sph_start, self.sph_end, self.box_of, self.pa, self.pb,
                c.tab_of_pair, c.j1, c.j2, c.n1, c.n2, c.off, self.grp_start, self.grp_end, self.geo_g0,
                self.geo_g1]
        nb, ns = len(self.box_h), len(self.sph_r)
        scratch = [nj * 9, nj * 3, ns * 3, nb * 9, nb * 3, len(self.grp_r) * 3, ng * 3, 24]
        iscratch = [ng, np_, np_, np_, len(self.grp_r)]

        def flat(parts, dtype):
            parts = [np.asarray(x, dtype).ravel() for x in parts]
            return (np.concatenate(parts) if parts else np.zeros(0, dtype),
                    np.concatenate([[0], np.cumsum([len(x) for x in parts])]).astype(np.int64))
        self._F, self._LF = flat(floats, float)
        self._I, self._LI = flat(ints, np.int64)
        self._S, self._LS = np.zeros(sum(scratch)), np.concatenate([[0], np.cumsum(scratch)]).astype(np.int64)
        self._SI = np.zeros(sum(iscratch), np.int64)
        self._LSI = np.concatenate([[0], np.cumsum(iscratch)]).astype(np.int64)
        self._Rt = self._S[:nj * 9].reshape(nj, 3, 3), self._S[nj * 9:nj * 12].reshape(nj, 3)
        L = self._LS  # fixed geometry (joint 0: its frame is the world) is placed once, here
        box_wR, box_wt = self._S[L[3]:L[4]].reshape(nb, 3, 3), self._S[L[4]:L[5]].reshape(nb, 3)
        bw = self._S[L[6]:L[7]].reshape(ng, 3)
        for g in np.flatnonzero(self.geom_joint == 0):
            bw[g] = self.bs_c[g]
            if self.box_of[g] >= 0:
                box_wR[self.box_of[g]], box_wt[self.box_of[g]] = self.box_R[self.box_of[g]], self.box_t[self.box_of[g]]
        self._flagged = self._SI[ng:ng + np_]
        self._upair, self._ucell = self._SI[ng + np_:ng + 2 * np_], self._SI[ng + 2 * np_:ng + 3 * np_]

    def packed_arrays(self):
        """The arrays :func:`~binpick_core.collision.kernels.check_packed` reads, in its argument order (constants,
        scratch and the certificate tables), for the compiled check (compiled_check.py)."""
        return (self._F, self._LF, self._I, self._LI, self._S, self._LS, self._SI, self._LSI, self.certs.kernel)

    def flag(self, q):
        """(number of flagged pairs, number of unknown certificate cells) at q; the pairs are in ``_flagged``,
        the cells in ``_upair`` / ``_ucell``."""
        if self._chain is None:
            R, t = self._Rt
            self._pin.forwardKinematics(self.model, self.data, q)
            R[0], t[0] = np.eye(3), 0.0
            for j in range(1, self.model.njoints):
                R[j], t[j] = self.data.oMi[j].rotation, self.data.oMi[j].translation
        return self._kern.check_packed(q, self._F, self._LF, self._I, self._LI, self._S, self._LS, self._SI,
                                       self._LSI, self.certs.kernel, self._chain is not None)

    def save_tables(self) -> None:
        """Merge the grid cells this process proved while planning into the cache file (nothing to do when none
        are new). Called after every chunk (``PathPlanner.save_caches``): Ray ends its workers without running
        their exit hooks, so a save at exit would lose them."""
        try:
            self.certs.save()
        except OSError:
            pass  # a read-only cache costs the next run time, not correctness

    def in_collision(self, q) -> bool:
        """Exact (the same verdict as :meth:`CollisionChecker.in_collision`): coal only on the flagged pairs."""
        self.checks += 1
        q = np.asarray(q, dtype=float)
        nf, nu = self.flag(q)
        return self._finish(q, nf, nu)

    def new_attempt(self) -> None:
        """Forget the verdicts of the last attempt: within one, OMPL re-checks states (its simplifier, lazy
        planners); across attempts a sweep's seeds differ, so repeats are rare there and the memo stays small."""
        self._verdicts.clear()

    def _finish(self, q, nf, nu) -> bool:
        """Prove the unknown certificate cells met at q, then run coal on the ``nf`` flagged pairs."""
        for u in range(nu):
            self.certs.prove(int(self._upair[u]), int(self._ucell[u]), q)
        if nf == 0:
            return False
        self.flagged_states += 1
        self.flagged_pairs += nf
        # the verdict is the exact checker's, a function of q alone (cold-started GJK, whatever pairs the kernel
        # flags): a repeated state gets it from the memo
        key = q.tobytes()
        hit = self._verdicts.get(key)
        if hit is None:
            if len(self._verdicts) >= VERDICTS_KEPT:
                self._verdicts.clear()
            hit = self._verdicts[key] = self._coal_verdict(q, nf)
        return hit

    def _coal_verdict(self, q, nf) -> bool:
        """Coal on the ``nf`` flagged pairs at q: hulls, then the meshes of the pairs whose hulls touch."""
        pin, cell = self._pin, self.cell
        pin.updateGeometryPlacements(self.model, self.data, cell.hull_model, self.hull_data, q)
        meshes_placed = False
        for k in self._flagged[:nf].tolist():
            if pin.computeCollision(cell.hull_model, self.hull_data, k):
                if not meshes_placed:  # (the joint placements of data are those of q)
                    pin.updateGeometryPlacements(self.model, self.data, cell.mesh_model, self.mesh_data)
                    meshes_placed = True
                if pin.computeCollision(cell.mesh_model, self.mesh_data, k):
                    return True
        return False

    def _clearance_bounds(self, Q):
        """The same bounds as the exact checker's, compiled (FK, bounding spheres against the obstacles' AABBs,
        the order): the `clearance` objective asks for them on every motion it costs."""
        if self._chain is None:
            return super()._clearance_bounds(Q)
        return self._kern.clearance_bounds(Q, self._F, self._LF, self._I, self._LI, self._S, self._LS,
                                           *self._clearance_data, self.FK_SLACK, self.BOX_SLACK)

    def motion_in_collision(self, a, b, n) -> bool:
        """OMPL's DiscreteMotionValidator in one call: ``b``, then the interior states ``a + (b − a)·k/n`` in its
        order, up to the first in collision; the kernel runs through the states that need no Python."""
        Q = motion_states(np.asarray(a, float), np.asarray(b, float), int(n))
        kern, i = self._kern, 0
        while True:
            i, nf, nu = kern.motion_scan(Q, i, self._F, self._LF, self._I, self._LI, self._S, self._LS, self._SI,
                                         self._LSI, self.certs.kernel, self._chain is not None)
            if i < 0:
                self.checks += len(Q)
                return False
            if self._chain is None:  # (no compiled FK: per state, as in_collision)
                return any(self.in_collision(q) for q in Q)
            if self._finish(Q[i], nf, nu):
                self.checks += i + 1
                return True
            i += 1


def motion_validator(si, checker: FilteredChecker, count=None, motion=None):
    """A Python MotionValidator making one :meth:`FilteredChecker.motion_in_collision` call per motion, with the
    same verdicts as OMPL's DiscreteMotionValidator (same states, same order). ``count(n)`` is told the number of
    states OMPL's validator would have checked (up to the first in collision): the attempt's effort stays the
    same (``weights.phi4: checks``). ``motion(s1, s2)``: the motion's two joint vectors (default: a
    RealVectorStateSpace's values)."""
    from ompl import base as ob
    space, nq = si.getStateSpace(), checker.model.nq
    motion = motion or (lambda s1, s2: (s1[0:nq], s2[0:nq]))

    class PerMotion(ob.MotionValidator):
        def checkMotion(self, s1, s2, *_):
            before = checker.checks
            hit = checker.motion_in_collision(*motion(s1, s2), space.validSegmentCount(s1, s2))
            if count is not None:
                count(checker.checks - before)
            return not hit
    return PerMotion(si)


CHECKERS = {"exact": CollisionChecker, "filtered": FilteredChecker}


def has_tables(cell, cache_dir=None) -> bool:
    """Certificate tables of this cell are in the cache (written by :func:`prepare`, or shipped with the cell)."""
    return any(cache_root(cache_dir).glob(f"certificates_{cell.hash}_*.npz"))


def make_checker(cell, kind: str = "filtered"):
    """The collision checker named by ``planning.checker``. ``filtered`` is the filter where it pays: where the
    cell's certificate tables exist; without them it would be slower than coal alone (the pairs they clear go
    to coal in most states: RRTConnect + length 33.5 vs 30.0 ms per attempt), so it is the exact checker,
    which gives the same verdicts."""
    if kind == "filtered" and has_tables(cell):
        checker = FilteredChecker(cell)
        if checker.certs.loaded:  # (not tables of another code version, nor a file failing its hashes)
            return checker
    return CollisionChecker(cell) if kind == "filtered" else CHECKERS[kind](cell)


# When the certificate tables pay (measured with benchmarks/bench_filter.py on the UR5 cell): filling them costs
# ~35 CPU s (1.19 M cells), serially on the driver, while the workers wait; with them an attempt costs
# TABLE_SAVING less CPU than with the exact checker (RRTConnect + length, the cheapest pair: 30.9 -> 17.5 ms;
# others save 20-40 ms). On W cores they pay from W · FILL_CPU / TABLE_SAVING attempts (2 cores: ~5400; the
# default sweep, 3780, stays exact on a fresh machine, thesis_bin fills them).
FILL_CPU = 35.0  # s, estimate (the cell's tables are only known after building the covers, ~1 s)
TABLE_SAVING = 13e-3  # s per attempt


def prepare(cell, n_attempts: int, checker: str = "filtered", cache_dir=None, workers: int | None = None) -> dict:
    """Driver side, once per run, before any worker plans: fill the certificate tables of ``cell`` when a run
    of ``n_attempts`` attempts on ``workers`` parallel workers (default: this machine's cores) saves more wall
    time than filling them costs; this also compiles the kernel once (numba's cache), so that the workers only
    load it. The tables land in ``cache_root()`` as ``certificates_<cell hash>_<key>.npz``; a worker uses the
    filter only where they exist (:func:`make_checker`). A fill (~40 CPU s on the UR5 cell) is announced with a
    note line. Returns what it did."""
    workers = workers or os.cpu_count() or 1
    if checker != "filtered" or n_attempts * TABLE_SAVING <= workers * FILL_CPU:
        return {"tables": "not worth filling" if checker == "filtered" else "not used"}
    t0 = time.process_time()
    f = FilteredChecker(cell, cache_dir)  # (compiles or loads the collision kernel)
    f.clearance_along(cell.scan()[None])  # and the clearance one (~7 s to compile: once, not in every worker)
    from . import state_kernel  # noqa: F401  and the compiled state check's cfunc (~12 CPU s to compile)
    c = f.certs
    used = c.tab_of_pair[c.tab_of_pair >= 0]
    todo = sum(int((c.states[c.off[t]:c.off[t] + c.n1[t] * c.n2[t]] == 0).sum()) for t in used)
    if todo or not c.path.is_file():
        note(f"exact filter: proving {todo} grid cells of the certificate tables of robot cell {cell.hash} once "
             f"(~40 CPU s on the thesis cell; cached by the cell's hash)")
        c.fill()
    KERNELS.seal()  # the workers load what was compiled here only once it is proven
    return {"tables": "filled" if todo else "complete", "cells": todo, "cpu_s": round(time.process_time() - t0, 1)}
