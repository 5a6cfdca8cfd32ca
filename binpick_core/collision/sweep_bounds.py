"""How far a joint step can move the robot: per-geometry and per-joint sweep-radius bounds, the dense states that
bound a path's motion between checks, the dense re-check and the exact clearance along a path."""

from __future__ import annotations

import math

import numpy as np


def _geometry_points(go) -> np.ndarray:
    """Points whose convex hull contains the geometry, in its joint's frame: a mesh's vertices, else the corners
    of its local AABB."""
    g = go.geometry
    if hasattr(g, "vertices"):
        P = np.asarray(g.vertices(), float)
    else:
        g.computeLocalAABB()
        lo, hi = np.asarray(g.aabb_local.min_), np.asarray(g.aabb_local.max_)
        P = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    return P @ np.asarray(go.placement.rotation).T + np.asarray(go.placement.translation)


def _joint_axis(model, j):
    """Unit rotation axis of revolute joint j in its own frame, or None."""
    import pinocchio as pin
    jm = model.joints[j]
    jd = jm.createData()
    jm.calc(jd, pin.neutral(model))
    S = np.asarray(jd.S).ravel()
    if jm.nq != 1 or np.any(S[:3]) or not np.isclose(np.linalg.norm(S[3:]), 1.0):
        return None
    return S[3:]


def geometry_sweep_radii(cell) -> np.ndarray:
    """(n_geometries × nq) bounds r[g, j] [m] on how fast any point of geometry g moves per unit of joint j's
    velocity (0 when joint j does not move g): a joint-space step Δq moves no point of g more than
    Σ_j r[g, j]·|Δq_j| (|ṗ| ≤ Σ_j |ω_j × (p − o_j)|·|q̇_j|). For g's own joint: the largest distance of g from
    the joint's axis (exact, constant); for joints further up: the distance from their origin, bounded by the
    chain's link offsets (triangle inequality). Geometries fixed in the world have zero rows."""
    model, gm = cell.model, cell.mesh_model
    r = np.zeros((len(gm.geometryObjects), model.nq))
    for g, go in enumerate(gm.geometryObjects):
        if go.parentJoint == 0:
            continue
        P, j = _geometry_points(go), go.parentJoint
        reach = float(np.linalg.norm(P, axis=1).max())
        w = _joint_axis(model, j)
        own = reach if w is None else float(np.linalg.norm(P - np.outer(P @ w, w), axis=1).max())
        _lever(r[g], model, cell, j, own)
        while model.parents[j] > 0:  # up the chain: the offset to j's parent (and j's stroke) adds to the lever
            reach += float(np.linalg.norm(model.jointPlacements[j].translation)) + _stroke(model, cell, j)
            j = model.parents[j]
            _lever(r[g], model, cell, j, reach)
    return r


def _scaling(model, j) -> float:
    """|dq_joint / dq| of joint j with respect to the coordinate it reads: a mimic joint's multiplier, else 1."""
    jm = model.joints[j]
    return abs(float(jm.extract().scaling)) if jm.shortname() == "JointModelMimic" else 1.0


def _lever(row, model, cell, j, lever: float) -> None:
    """A point ``lever`` from joint j's origin moves at most max(lever, 1)·|q̇| through j (revolute: lever·|q̇|,
    prismatic: |q̇|; a mimic joint scaled by its multiplier); rotation-only joints keep the lever. Each joint
    above a geometry is counted once, so a leader and its mimic on one chain, reading one q, add up."""
    jm = model.joints[j]
    translating = jm.shortname().startswith("JointModelP") or jm.shortname() == "JointModelMimic"
    row[jm.idx_q] += (max(lever, 1.0) if translating else lever) * _scaling(model, j)


def _stroke(model, cell, j) -> float:
    """How far joint j can displace its child along its axis (prismatic or mimic: |q| at most; revolute: 0)."""
    jm = model.joints[j]
    if not (jm.shortname().startswith("JointModelP") or jm.shortname() == "JointModelMimic"):
        return 0.0
    i = jm.idx_q
    q = max(abs(float(cell.lower[i])), abs(float(cell.upper[i])))
    offset = abs(float(jm.extract().offset)) if jm.shortname() == "JointModelMimic" else 0.0
    return _scaling(model, j) * q + offset


def joint_sweep_radii(cell) -> np.ndarray:
    """Upper bound r_j [m] on how fast any robot point moves per unit of joint j's velocity, so that a joint
    step Δq moves no robot point more than Σ_j r_j·|Δq_j| (:func:`geometry_sweep_radii`, maximised over
    geometries)."""
    return geometry_sweep_radii(cell).max(axis=0)


def dense_states(Q: np.ndarray, radii: np.ndarray, max_move: float):
    """Yield states along the path so that no robot point moves more than ``max_move`` [m] between two."""
    Q = np.asarray(Q, float)
    yield Q[0]
    for a, b in zip(Q[:-1], Q[1:]):
        n = max(1, int(math.ceil(float(np.dot(radii, np.abs(b - a))) / max_move)))
        for t in np.arange(1, n + 1) / n:
            yield a + t * (b - a)


def first_collision(Q, checker, radii, max_move: float, exact_mesh: bool = False):
    """Index-free dense re-check: the first colliding state, or None."""
    test = checker.mesh_in_collision if exact_mesh else checker.in_collision
    for q in dense_states(Q, radii, max_move):
        if test(q):
            return q
    return None


def min_clearance(Q, checker) -> float:
    """Smallest exact (mesh) robot-to-environment clearance [m] over the waypoints."""
    return checker.clearance_along(np.asarray(Q, float), exact=True)
