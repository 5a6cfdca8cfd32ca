"""Path metrics on hand-computed cases, and the sweep-radius bound the dense re-check relies on."""

from __future__ import annotations

import math
import types

import numpy as np
import pinocchio as pin
import pytest
import coal

from binpick_core.collision.sweep_bounds import dense_states, joint_sweep_radii
from binpick_core.planning.metrics import (execution_time, moveit_waypoint_count, path_length, segment_time,
                                           straight_segments)


def test_path_length():
    assert path_length(np.array([[0.0, 0.0], [3.0, 4.0]])) == 5.0
    assert path_length(np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 0.0]])) == 9.0
    assert path_length(np.array([[1.0, 2.0]])) == 0.0


def test_moveit_waypoint_count():
    assert moveit_waypoint_count(2.0, 10.0) == 20  # floor(0.5 + 2 / 0.1)
    assert moveit_waypoint_count(0.01, 10.0) == 10  # minimum
    assert moveit_waypoint_count(2.0, 10.0, minimum=30) == 30


V, A = np.array([1.0, 1.0]), np.array([2.0, 2.0])


def test_segment_time_cruise():
    # joint 2 carries 4 of the 5: path limits v = 1/0.8 = 1.25, a = 2/0.8 = 2.5; v²/a = 0.625 <= 5
    t = segment_time(np.array([3.0, 4.0]), V, A)
    assert t == pytest.approx(5 / 1.25 + 1.25 / 2.5) == pytest.approx(4.5)
    # the same from joint 2 alone: 4 rad at 1 rad/s with 2 rad/s² ramps: 4/1 + 1/2
    assert t == pytest.approx(4.0 + 0.5)


def test_segment_time_short():
    # L = 0.5 < 0.625: triangle profile, 2·sqrt(L/a) = 2·sqrt(0.2)
    t = segment_time(np.array([0.3, 0.4]), V, A)
    assert t == pytest.approx(2 * math.sqrt(0.2)) == pytest.approx(0.894427191)
    # joint 2 alone: 0.4 rad bang-bang at 2 rad/s²
    assert t == pytest.approx(2 * math.sqrt(0.4 / 2.0))


def test_segment_time_boundary_and_limits():
    # exactly L = v²/a: both formulas agree (continuity)
    d = np.array([0.0, 0.5])  # single joint: v = 1, a = 2, v²/a = 0.5
    assert segment_time(d, V, A) == pytest.approx(0.5 / 1 + 1 / 2) == pytest.approx(2 * math.sqrt(0.5 / 2))
    assert segment_time(np.zeros(2), V, A) == 0.0
    # per-joint limits: joint 1 slower
    t = segment_time(np.array([2.0, 0.0]), np.array([0.5, 9.0]), np.array([1.0, 9.0]))
    assert t == pytest.approx(2 / 0.5 + 0.5 / 1.0)


def test_straight_segments_merges_collinear():
    Q = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [2.0, 2.0], [3.0, 3.0], [3.0, 5.0]])
    segs = straight_segments(Q)
    assert len(segs) == 2
    assert np.allclose(segs[0], [3.0, 3.0]) and np.allclose(segs[1], [0.0, 2.0])
    # going back along the same line is a stop, not a merge
    back = straight_segments(np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.0]]))
    assert len(back) == 2
    # nearly-but-not collinear is not merged
    assert len(straight_segments(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 1e-3]]))) == 2


def test_execution_time_corner_is_two_rest_to_rest_segments():
    Q = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 0.0]])
    t1 = segment_time(np.array([3.0, 4.0]), V, A)  # 4.5
    t2 = segment_time(np.array([0.0, -4.0]), V, A)  # 4/1 + 1/2 = 4.5
    assert execution_time(Q, 1.0, 2.0) == pytest.approx(t1 + t2) == pytest.approx(9.0)


def test_execution_time_collinear_is_one_segment():
    Q = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    one = segment_time(np.array([3.0, 3.0]), V, A)
    assert execution_time(Q, V, A) == pytest.approx(one)
    assert execution_time(Q, V, A) < 3 * segment_time(np.array([1.0, 1.0]), V, A)


def test_dense_states_spacing():
    radii = np.array([2.0, 0.5])
    Q = np.array([[0.0, 0.0], [0.1, 0.4], [0.1, 0.4]])
    S = np.array(list(dense_states(Q, radii, 0.01)))
    assert np.array_equal(S[0], Q[0]) and np.allclose(S[-1], Q[-1])
    steps = np.abs(np.diff(S, axis=0)) @ radii
    assert steps.max() <= 0.01 + 1e-12
    # first segment bound 2·0.1 + 0.5·0.4 = 0.4 m -> 40 steps; the zero-length one adds 1 state
    assert len(S) == 1 + 40 + 1


# -- sweep radii --------------------------------------------------------------------------------------------

def _local_points(go, n_circle=48):
    """Points of a geometry in its parent joint frame: mesh vertices, box corners, cylinder rims."""
    g = go.geometry
    if isinstance(g, coal.BVHModelBase):
        P = np.asarray(g.vertices(), float)
    elif isinstance(g, coal.Box):
        h = np.asarray(g.halfSide)
        P = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    elif isinstance(g, coal.Cylinder):
        t = np.linspace(0, 2 * np.pi, n_circle, endpoint=False)
        rim = np.stack([g.radius * np.cos(t), g.radius * np.sin(t)], axis=1)
        P = np.vstack([np.c_[rim, np.full(n_circle, z)] for z in (-g.halfLength, g.halfLength)])
    else:
        raise AssertionError(type(g))
    M = go.placement
    return P @ M.rotation.T + M.translation


def _axis(model, j):
    jd = model.joints[j].createData()
    model.joints[j].calc(jd, pin.neutral(model))
    return np.asarray(jd.S).ravel()[3:]


def _check_radius_bounds(model, gm, radii):
    """r_j >= distance from joint j's axis of every point on joint j's subtree (at random q): the speed of a
    point per unit of q̇_j."""
    data = model.createData()
    rng = np.random.default_rng(0)
    pts = [(go.parentJoint, _local_points(go)) for go in gm.geometryObjects if go.parentJoint != 0]
    worst = np.zeros(model.nq)
    for q in rng.uniform(model.lowerPositionLimit, model.upperPositionLimit, (20, model.nq)):
        pin.forwardKinematics(model, data, q)
        for j in range(1, model.njoints):
            for k, P in pts:
                kk = k
                while kk > j:
                    kk = model.parents[kk]
                if kk != j:
                    continue
                W = P @ data.oMi[k].rotation.T + data.oMi[k].translation - data.oMi[j].translation
                axis = data.oMi[j].rotation @ _axis(model, j)
                d = np.linalg.norm(W - np.outer(W @ axis, axis), axis=1).max()
                worst[model.joints[j].idx_q] = max(worst[model.joints[j].idx_q], d)
    assert np.all(radii >= worst - 1e-12), f"radii {radii} below the farthest points {worst}"


def test_sweep_radii_bound_the_cell_geometry(cell):
    r = joint_sweep_radii(cell)
    assert r.shape == (cell.nq,) and np.all(r > 0)
    assert np.all(np.diff(r) <= 0)  # a joint's subtree contains every later joint's subtree
    _check_radius_bounds(cell.model, cell.mesh_model, r)


def test_sweep_radii_bound_the_bare_robot(cell):
    """Without the long tool the wrist meshes decide r_6; their AABBs are off the link origin."""
    gm = pin.GeometryModel()
    for go in cell.mesh_model.geometryObjects:
        if go.name.endswith("_0"):  # the URDF's own collision geometry
            gm.addGeometryObject(go)
    bare = types.SimpleNamespace(model=cell.model, mesh_model=gm)
    _check_radius_bounds(cell.model, gm, joint_sweep_radii(bare))


def test_sweep_radii_bound_point_motion(cell):
    """The property dense_states relies on: a step Δq moves no point more than Σ r_j |Δq_j|. An off-centre
    mesh (the upper-arm mesh hung on the last joint) must be covered too."""
    model = cell.model
    gm = pin.GeometryModel()
    arm = next(go for go in cell.mesh_model.geometryObjects if go.name == "upper_arm_link_0")
    last = model.njoints - 1
    gm.addGeometryObject(pin.GeometryObject("probe", last, model.frames[cell.tip_frame_id].parentFrame,
                                            pin.SE3.Identity(), arm.geometry))
    r = joint_sweep_radii(types.SimpleNamespace(model=model, mesh_model=gm))
    P = _local_points(gm.geometryObjects[0])
    data = model.createData()
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.uniform(cell.lower, cell.upper)
        dq = np.zeros(model.nq)
        dq[-1] = rng.uniform(-0.3, 0.3)
        W = []
        for qq in (q, q + dq):
            pin.forwardKinematics(model, data, qq)
            M = data.oMi[last]
            W.append(P @ M.rotation.T + M.translation)
        moved = np.linalg.norm(W[1] - W[0], axis=1).max()
        assert moved <= r @ np.abs(dq) + 1e-12, (moved, r @ np.abs(dq))
