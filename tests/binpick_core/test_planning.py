"""Plan-to-pose: successes re-checked densely on the pure meshes, the failure outcomes, seeded replays."""

from __future__ import annotations

import numpy as np
import pytest

from binpick_core import BinpickError
from binpick_core.reachability.grasps import DOWN
from binpick_core.collision.sweep_bounds import dense_states, joint_sweep_radii
from binpick_core.planning.metrics import execution_time, path_length
from binpick_core.planning.planner import OUTCOMES, PathPlanner, PlanSettings


@pytest.fixture(scope="module")
def planner(cell):
    return PathPlanner(cell, PlanSettings(time_limit=1.0, keep_path=True))


def _pose(xyz, R=DOWN):
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = xyz
    return T


def _dist_to_segment(p, a, b):
    t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * (b - a))))


def _dense_mesh_collisions(cell, checker, Q):
    radii = joint_sweep_radii(cell)
    n = bad = 0
    for q in dense_states(Q, radii, 0.002):
        n += 1
        bad += checker.mesh_in_collision(q)
    return n, bad


def test_successful_paths_are_collision_free(cell, checker, planner, grasps, reachable):
    n_success = 0
    for g in reachable:
        T = grasps.pose(g)
        a = planner.plan(T, "RRTConnect", "length", seed=g)
        assert a.outcome in OUTCOMES
        if a.outcome == "path_invalid":  # the planner's coarse motion check let a collision through
            assert checker.mesh_in_collision(a.collision_at), a.message
            Q = a.path
            assert min(_dist_to_segment(a.collision_at, Q[i], Q[i + 1]) for i in range(len(Q) - 1)) < 1e-9
            continue
        if a.outcome != "success":
            assert a.outcome == "not_found", (g, a.outcome, a.message)
            continue
        n_success += 1
        Q = a.path
        assert Q is not None and Q.shape == (a.waypoints, cell.nq) and a.waypoints >= 10
        assert np.allclose(Q[0], cell.scan(), atol=1e-12)
        assert np.array_equal(Q[-1], a.goal)
        assert np.abs(cell.tcp_pose(Q[-1]) - T).max() < 1e-9  # ends at the grasp
        assert np.all(Q >= cell.lower - 1e-12) and np.all(Q <= cell.upper + 1e-12)
        assert a.path_length == pytest.approx(path_length(Q), rel=1e-12)
        assert a.execution_time == pytest.approx(execution_time(Q, cell.velocity_limits,
                                                                cell.acceleration_limits), rel=1e-12)
        assert a.n_branches >= a.n_valid_branches >= 1
        assert a.min_clearance <= min(checker.clearance(q, exact=True) for q in Q) + 1e-9
        n, bad = _dense_mesh_collisions(cell, checker, Q)
        assert n > len(Q)
        assert bad == 0, f"grasp {g}: {bad} of {n} dense states collide"
    assert n_success >= 4


def test_no_ik_far_away(planner):
    a = planner.plan(_pose([3.0, 0.0, 0.3]), "RRTConnect", "length", seed=1)
    assert a.outcome == "no_ik" and a.n_branches == 0 and a.path is None


def test_goal_in_collision_inside_table(planner, checker):
    T = _pose([0.45, 0.30, -0.065])  # TCP 2 cm deep in the table top, beside the bin
    res = planner.ik.solve(T)
    assert len(res.branches) > 0 and not res.valid
    for q in res.branches:
        assert ("suction_cup", "table") in checker.colliding_pairs(q)
    a = planner.plan(T, "RRTConnect", "length", seed=1)
    assert a.outcome == "goal_in_collision"
    assert a.n_branches == len(res.branches) and a.n_valid_branches == 0 and a.path is None


def test_seeded_replay_is_identical(cell, planner, grasps, reachable):
    g = reachable[0]
    T = grasps.pose(g)
    a = planner.plan(T, "RRTConnect", "length", seed=77)
    planner.plan(grasps.pose(reachable[1]), "RRTConnect", "length", seed=5)  # something in between
    b = planner.plan(T, "RRTConnect", "length", seed=77)
    fresh = PathPlanner(cell, PlanSettings(time_limit=1.0, keep_path=True))  # as a replay in a new worker
    c = fresh.plan(T, "RRTConnect", "length", seed=77)
    assert a.outcome == b.outcome == c.outcome == "success"
    assert a.path_length == b.path_length == c.path_length
    assert np.array_equal(a.path, b.path) and np.array_equal(a.path, c.path)
    # and the seed matters
    others = [planner.plan(T, "RRTConnect", "length", seed=s).path_length for s in (78, 79, 80)]
    assert any(o != a.path_length for o in others)


def test_swept_motion_validation_and_python_objective(cell, checker, grasps, reachable):
    """The swept-distance motion validator and the Python clearance objective inside a C++ planner."""
    p = PathPlanner(cell, PlanSettings(time_limit=1.0, motion_check_mm=5.0, keep_path=True))
    a = p.plan(grasps.pose(reachable[2]), "RRTstar", "clearance", seed=3)
    assert a.outcome == "success", a.message
    assert _dense_mesh_collisions(cell, checker, a.path)[1] == 0


def test_unknown_planner_and_objective(planner, grasps, reachable):
    T = grasps.pose(reachable[0])
    with pytest.raises(BinpickError, match="planner") as e:
        planner.plan(T, "Nope", "length")
    assert "Nope" in str(e.value)
    with pytest.raises(BinpickError, match="objective"):
        planner.plan(T, "RRTConnect", "shortest")
    with pytest.raises(BinpickError, match="planner: PRM"):
        planner.plan(T, "PRM", "length")


def test_unknown_planner_raises_even_when_the_goal_is_unreachable(planner):
    """Bad names are bad input whatever the pose: not a silent 'no_ik' row for every unreachable grasp."""
    far = _pose([3.0, 0.0, 0.3])
    with pytest.raises(BinpickError, match="planner"):
        planner.plan(far, "Nope", "length")
    with pytest.raises(BinpickError, match="objective"):
        planner.plan(far, "RRTConnect", "shortest")


@pytest.mark.parametrize("bad", [0, 0.0, -1.0, float("nan"), float("inf"), "5"])
def test_non_positive_time_limit(bad):
    with pytest.raises(BinpickError, match="time_limit"):
        PlanSettings(time_limit=bad)


def test_other_settings_validated():
    with pytest.raises(BinpickError, match="resolution"):
        PlanSettings(resolution=0)
    with pytest.raises(BinpickError, match="dense_check_mm"):
        PlanSettings(dense_check_mm=-1)
    with pytest.raises(BinpickError, match="min_waypoints"):
        PlanSettings(min_waypoints=1)


def test_repair_turns_clipped_paths_into_valid_ones(cell, checker, grasps):
    """With the repair off, coarse motion checks let some paths clip a thin wall (the dense re-check reports
    path_invalid); with it on, the same seeds give valid paths, marked repaired, clean on a 2 mm mesh re-check."""
    off = PathPlanner(cell, PlanSettings(time_limit=2.0, repair_check_mm=0.0, keep_path=True))
    on = PathPlanner(cell, PlanSettings(time_limit=2.0, keep_path=True))
    rng = np.random.default_rng(7)
    clipped = []
    for g in rng.permutation(len(grasps)):
        if not off.ik.solve(grasps.pose(g)).valid:
            continue
        for seed in range(1, 4):
            if off.plan(grasps.pose(g), "RRTConnect", "length", seed=seed).outcome == "path_invalid":
                clipped.append((int(g), seed))
        if len(clipped) >= 3:
            break
    assert len(clipped) >= 3, "expected coarse-checked paths that fail the dense re-check"
    for g, seed in clipped:
        a = on.plan(grasps.pose(g), "RRTConnect", "length", seed=seed)
        assert a.outcome in ("success", "path_invalid")
        if a.outcome == "success":
            assert a.repaired
            assert _dense_mesh_collisions(cell, checker, a.path)[1] == 0
    assert sum(on.plan(grasps.pose(g), "RRTConnect", "length", seed=s).outcome == "success" for g, s in clipped) >= 2


def test_repair_motions_keep_the_certificates_verdict(cell):
    """The repair's motion validator first runs OMPL's discrete check (motion_in_collision) and computes the
    certificate only when that finds no colliding state. Its verdict must stay the certificate's, and the
    discrete check must be OMPL's own DiscreteMotionValidator's (same states): on random motions, many of them
    colliding, both hold, and the pre-check decides a good share of them."""
    p = PathPlanner(cell, PlanSettings(checker="exact"))
    space = p.si.getStateSpace()
    rng = np.random.default_rng(11)
    s1, s2 = p.si.allocState(), p.si.allocState()
    refuted = 0
    for _ in range(150):
        a = np.clip(cell.scan() + rng.normal(0, 0.6, cell.nq), cell.lower, cell.upper)
        b = np.clip(a + rng.normal(0, 0.4, cell.nq), cell.lower, cell.upper)
        s1[0:cell.nq], s2[0:cell.nq] = a.tolist(), b.tolist()
        hit = p.checker.motion_in_collision(a, b, space.validSegmentCount(s1, s2))
        assert hit == (not p.si.checkMotion(s1, s2))  # OMPL's validator with the same exact isValid
        assert p.si_repair.checkMotion(s1, s2) == p.certifier.certify(np.array([a, b]), clearance=False).free
        refuted += hit
    assert 20 < refuted < 140


def test_clearance_objective_motion_cost_is_the_minimum_over_the_interpolated_states(cell, planner):
    """The batched motion cost the clearance objective hands to OMPL equals OMPL's own discretization evaluated
    state by state (space.interpolate at j/nd, our checker's clearance at each state)."""
    si, space = planner.si, planner.si.getStateSpace()
    obj = planner.objective("clearance", si)
    seg = 0.01 * space.getMaximumExtent()
    rng = np.random.default_rng(4)
    test, sizes = si.allocState(), []
    for i in range(30):
        a, b = (np.clip(cell.scan() + rng.normal(0, (0.2, 0.8)[i % 2], cell.nq), cell.lower, cell.upper)
                for _ in range(2))
        s1, s2 = planner._state(a), planner._state(b)
        nd = int(np.ceil(space.distance(s1, s2) / seg))
        ref = []
        for j in range(1, nd + 1):  # OMPL's minimax: interior states and s2, not s1
            space.interpolate(s1, s2, j / nd, test)
            ref.append(planner.checker.clearance(np.array(test[0:cell.nq])))
        sizes.append(len(ref))
        assert obj.motionCost(s1, s2).value() == pytest.approx(min(ref), rel=1e-12, abs=1e-15)
    assert min(sizes) < 8 <= max(sizes)  # both forward-kinematics paths of clearance_along were used
