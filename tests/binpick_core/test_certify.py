"""Certified paths: every success path of a tiny sweep passes an independent continuous check (python-fcl, its
own motion bounds, its own bisection), and the certificate's continuous clearance matches a fine sampling."""

from __future__ import annotations

import fcl
import numpy as np
import pinocchio as pin
import pytest
from test_collision import _fcl_geometry

from binpick_core.collision.path_certificate import TOL, PathCertifier
from binpick_core.planning.planner import PathPlanner, PlanSettings
from sweep_helpers import tiny_spec
from tasks.provenance import attempt_seed

pytestmark = pytest.mark.slow  # sweeps, Ray or subprocesses: outside the `-m "not slow"` loop


class FclContinuousCheck:
    """Conservative advancement on python-fcl mesh distances, written apart from binpick_core.collision.path_certificate: per pair,
    a segment is free when d_a + d_b exceeds the most the motion can close, L = Σ_j R_j·|Δq_j| with R_j the
    largest distance of any vertex of either geometry from joint j's origin over the chain (link offsets +
    vertex norm), counted for the joints that move one geometry and not the other; otherwise it is bisected,
    down to the stated tolerance. Returns 'free', 'collision' (an fcl distance ≤ 0 at a sampled configuration) per path."""

    def __init__(self, cell, tol=TOL):
        self.cell, self.tol = cell, tol
        gm, model = cell.mesh_model, cell.model
        self.objs = [fcl.CollisionObject(_fcl_geometry(go.geometry), fcl.Transform()) for go in gm.geometryObjects]
        self.pairs = [(p.first, p.second) for p in gm.collisionPairs]
        self.data, self.gd = model.createData(), pin.GeometryData(gm)
        R = np.zeros((len(gm.geometryObjects), model.nq))
        for g, go in enumerate(gm.geometryObjects):
            if go.parentJoint == 0:
                continue
            geom = go.geometry
            if hasattr(geom, "vertices"):
                V = np.asarray(geom.vertices(), float)
                far = np.linalg.norm(V @ np.asarray(go.placement.rotation).T + go.placement.translation, axis=1).max()
            else:  # primitives: half-diagonal of their box / cylinder + placement offset
                ext = (np.linalg.norm(geom.halfSide) if hasattr(geom, "halfSide")
                       else np.hypot(geom.radius, geom.halfLength))
                far = np.linalg.norm(go.placement.translation) + ext
            j, lever = go.parentJoint, far
            while j > 0:
                R[g, model.joints[j].idx_q] = lever
                lever += np.linalg.norm(model.jointPlacements[j].translation)
                j = model.parents[j]
        self.R = R
        self.queries = 0
        # each geometry's bounding sphere in its own frame (centre of its vertex box): a cheap lower bound
        # that spares fcl the pairs far apart
        self.centre, self.radius = [], []
        for go in gm.geometryObjects:
            geom = go.geometry
            if hasattr(geom, "vertices"):
                V = np.asarray(geom.vertices(), float)
            else:
                h = (np.asarray(geom.halfSide) if hasattr(geom, "halfSide")
                     else np.array([geom.radius, geom.radius, geom.halfLength]))
                V = np.array([[x, y, z] for x in (-h[0], h[0]) for y in (-h[1], h[1]) for z in (-h[2], h[2])])
            c = 0.5 * (V.min(0) + V.max(0))
            self.centre.append(c)
            self.radius.append(np.linalg.norm(V - c, axis=1).max())
        self.radius = np.array(self.radius)
        self.pi, self.pj = np.array(self.pairs).T

    def _distances(self, q, ks, need=np.inf):
        """Lower bounds of the pairs' distances at q: fcl's mesh distance where the spheres' bound is ≤ need."""
        pin.updateGeometryPlacements(self.cell.model, self.data, self.cell.mesh_model, self.gd, q)
        ks = np.asarray(list(ks), int)
        W = np.array([M.act(c) for M, c in zip(self.gd.oMg, self.centre)])
        i, j = self.pi[ks], self.pj[ks]
        out = np.linalg.norm(W[i] - W[j], axis=1) - self.radius[i] - self.radius[j]
        need = np.broadcast_to(need, out.shape)
        for n in np.flatnonzero(out <= need):
            a, b = self.objs[i[n]], self.objs[j[n]]
            for o, g in ((a, i[n]), (b, j[n])):
                M = self.gd.oMg[int(g)]
                o.setTransform(fcl.Transform(np.array(M.rotation), np.array(M.translation)))
            out[n] = fcl.distance(a, b, fcl.DistanceRequest(), fcl.DistanceResult())
            self.queries += 1
        return out

    def check(self, Q) -> str:
        Q = np.asarray(Q, float)
        allk = list(range(len(self.pairs)))
        # a joint that moves both geometries does not change their distance
        Ri, Rj = self.R[self.pi], self.R[self.pj]
        rate = Ri * (Rj == 0) + Rj * (Ri == 0)
        Ls = [rate @ np.abs(b - a) for a, b in zip(Q[:-1], Q[1:])]
        near = [np.maximum(Ls[max(n - 1, 0)], Ls[min(n, len(Ls) - 1)]) for n in range(len(Q))]
        D = [self._distances(q, allk, np.maximum(need, 0.0)) for q, need in zip(Q, near)]
        if min(d.min() for d in D) <= 0:
            return "collision"
        for s in range(len(Q) - 1):
            L = Ls[s]
            stack = [(0.0, 1.0, np.arange(len(self.pairs)), D[s], D[s + 1])]
            while stack:
                ta, tb, ks, da, db = stack.pop()
                Lk = L[ks] * (tb - ta)
                open_ = da + db <= Lk
                open_ &= Lk > 2 * self.tol  # closed to the tolerance: no penetration deeper than tol
                if not open_.any():
                    continue
                ks, da, db = ks[open_], da[open_], db[open_]
                tm = 0.5 * (ta + tb)
                dm = self._distances(Q[s] + tm * (Q[s + 1] - Q[s]), ks, Lk[open_])
                if dm.min() <= 0:
                    return "collision"
                stack += [(ta, tm, ks, da, dm), (tm, tb, ks, dm, db)]
        return "free"


@pytest.fixture(scope="module")
def tiny_success_paths(tmp_path_factory, cell):
    """Every success path of the tiny sweep (1 repetition) with RRTConnect and with LBKPIECE1, planned with the
    sweep's own settings and seeds."""
    spec = tiny_spec(tmp_path_factory.mktemp("tiny"))
    settings = PlanSettings(**{**spec.plan_settings().__dict__, "keep_path": True})
    planner = PathPlanner(cell, settings)
    gs = spec.grasp_set("bin")
    out = {}
    for name in ("RRTConnect", "LBKPIECE1"):
        out[name] = []
        for g in range(len(gs)):
            a = planner.plan(gs.pose(g), name, "length", seed=attempt_seed(0, name, "length", "bin", 0, g))
            if a.outcome == "success":
                out[name].append(a)
    return out


def test_every_success_path_of_a_tiny_sweep_is_free_for_python_fcl(cell, tiny_success_paths):
    ref = FclContinuousCheck(cell)
    for name, attempts in tiny_success_paths.items():
        assert len(attempts) >= 20, name  # the tiny bin is mostly reachable: the test sees real paths
        verdicts = [ref.check(a.path) for a in attempts]
        colliding = [a.seed for a, v in zip(attempts, verdicts) if v != "free"]
        assert not colliding, f"{name}: {len(colliding)} of {len(attempts)} success paths collide (seeds {colliding})"


def test_the_reference_check_finds_a_clipped_segment(cell, checker):
    """The independent check can fail: a straight segment through the bin wall, free at both ends."""
    ref = FclContinuousCheck(cell)
    cert = PathCertifier(checker)
    a, b = _clipping_segment(cell, checker)
    assert ref.check([a, b]) == "collision"
    c = cert.certify([a, b])
    assert not c.free and checker.in_collision(c.collision_at) | (min(ref._distances(c.collision_at, range(
        len(ref.pairs)))) <= 1e-9)


def _clipping_segment(cell, checker):
    """Two free configurations whose straight segment passes through an obstacle: free ends, a colliding middle
    found by the plain boolean check."""
    rng = np.random.default_rng(7)
    while True:
        m = np.clip(cell.scan() + rng.normal(0, 0.6, cell.nq), cell.lower, cell.upper)
        if not checker.in_collision(m):
            continue
        d = rng.normal(0, 1, cell.nq)
        d /= np.linalg.norm(d)
        for h in (0.02, 0.05, 0.1, 0.2):
            a, b = m - h * d, m + h * d
            if not checker.in_collision(a) and not checker.in_collision(b):
                return a, b


def test_certificate_clearance_is_the_continuous_minimum(cell, checker, tiny_success_paths):
    """min_clearance = the minimum over the continuous path: never above a fine independent sampling (python-fcl
    distances over the clearance pairs every ≤ 2 mm of robot motion), and at most what that sampling can miss
    below it;
    never the constant shoulder–pedestal distance."""
    ref = FclContinuousCheck(cell)
    links = cell.geom_links
    pairs = [k for k in checker.clearance_pairs]
    assert all(frozenset((links[ref.pairs[k][0]], links[ref.pairs[k][1]])) != frozenset(("shoulder_link", "pedestal"))
               for k in pairs)
    from binpick_core.collision.path_certificate import CLEARANCE_TOL
    from binpick_core.collision.sweep_bounds import dense_states
    radii = ref.R.max(axis=0)  # the reference's own motion bound sets the sampling step
    n_between = 0
    for a in tiny_success_paths["RRTConnect"][:6]:
        at_waypoints = min(ref._distances(q, pairs).min() for q in a.path)
        sampled = at_waypoints
        for q in dense_states(a.path, radii, 0.002):  # fcl only where the spheres could beat the minimum so far
            sampled = min(sampled, ref._distances(q, pairs, sampled).min())
        assert a.min_clearance <= sampled + 1e-6
        # sampling every 2 mm of motion misses at most 1 mm (the distance is 1-Lipschitz in the motion)
        assert a.min_clearance >= sampled - 1e-3 - CLEARANCE_TOL
        assert abs(a.min_clearance - 0.02406) > 1e-5
        n_between += sampled < at_waypoints - 1e-4
    assert n_between >= 1  # some paths come closer between their waypoints: the waypoint minimum was wrong


def test_a_path_grazing_a_wall_between_waypoints_is_not_certified(cell, checker):
    """Regression: a default-grid path whose gripper foot grazes the bin wall between two waypoints (a few µm to
    0.01 mm deep, below the 1 mm clearance tolerance) was certified when the clearance tolerance also closed the
    collision bound. python-fcl finds the contact; the certificate must too, with and without the clearance."""
    from pathlib import Path
    P = np.loadtxt(Path(__file__).parents[1] / "data" / "grazing_path.txt")
    assert FclContinuousCheck(cell).check(P) == "collision"
    cert = PathCertifier(checker)
    for clearance in (True, False):
        c = cert.certify(P, clearance=clearance)
        assert not c.free and c.pair == ("gripper_foot", "bin_wall_xp")
