"""The shipped obstructed cells. conf/cell/sintef_ur5_obstructed.yaml: the Kinect's arm over the bin's near edge
separates goals from the scan configuration. Checked on straight-down grasps over the bin: the scan configuration
is the thesis cell's and free, and some grasps have collision-free goals (the planner's goal test passes) whose every
straight joint-space motion from the scan configuration runs into the Kinect arm. conf/cell/sintef_ur5_stops.yaml:
two posts on the robot's stand confine the base joint to a sector that holds no free goal of the bin's left part."""

from __future__ import annotations

import numpy as np
import pytest

from binpick_core.cell.build import CellSpec, build_cell
from binpick_core.collision.checker import CollisionChecker
from binpick_core.planning.ik import IKSolver
from binpick_core.reachability.grasps import DOWN
from sweep_helpers import compose

pytestmark = pytest.mark.slow  # builds a cell (ACM sampling)


def _cell(name, tmp_path_factory):
    return build_cell(CellSpec.from_dict(compose([f"cell={name}"])["cell"]), cache_dir=tmp_path_factory.mktemp("acm"))


def _free_goals_over_the_bin(cell, ck):
    """(y in the bin, the collision-free IK branches) of straight-down grasps on a 5 × 7 grid over the bin, at the
    map's height, where there is one."""
    b, ik, start = cell.spec.bin, IKSolver(cell, ck), cell.scan()
    for x in np.linspace(-0.10, 0.10, 5):
        for y in np.linspace(-0.15, 0.15, 7):
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = DOWN, np.asarray(b.center) + [x, y, 0.035]
            valid = ik.solve(T, ref=start).valid
            if valid:
                yield y, valid


def test_the_kinect_arm_stands_between_free_goals_and_the_scan_configuration(tmp_path_factory):
    obstructed = _cell("sintef_ur5_obstructed", tmp_path_factory)
    ck = CollisionChecker(obstructed)
    start = obstructed.scan()
    assert not ck.in_collision(start) and np.allclose(start, CellSpec.default().scan_configurations["north"])
    blocked = free_goals = 0
    for _, valid in _free_goals_over_the_bin(obstructed, ck):
        free_goals += 1
        hits = [ck.motion_in_collision(start, q, 200) for q in valid]
        if all(hits):
            blocked += 1
            q = valid[0]
            s = [start + t * (q - start) for t in np.linspace(0, 1, 201)]
            first = next(p for p in s if ck.in_collision(p))
            assert any("kinect_arm" in pair for pair in ck.colliding_pairs(first))
    assert free_goals >= 10 and blocked >= 3


def _blocked(ck, q1: float, postures: np.ndarray, body: str) -> bool:
    """Whether a body whose name contains ``body`` collides with the robot at base angle q1 in every one of the
    sampled postures."""
    Q = postures.copy()
    Q[:, 0] = q1
    return all(any(body in name for pair in ck.colliding_pairs(q) for name in pair) for q in Q)


def test_the_stand_posts_close_off_the_bins_left_part_from_the_scan_configuration(tmp_path_factory):
    """conf/cell/sintef_ur5_stops.yaml: each post blocks a band of the base joint for every posture of the arm,
    so from the scan configuration the base turns only within the sector between them; grasps in the bin's
    left part have collision-free goals, all outside that sector."""
    cell = _cell("sintef_ur5_stops", tmp_path_factory)
    ck = CollisionChecker(cell)
    start = cell.scan()
    assert not ck.in_collision(start) and np.allclose(start, CellSpec.default().scan_configurations["north"])
    postures = np.random.default_rng(0).uniform(cell.lower, cell.upper, (60, cell.nq))
    assert _blocked(ck, -1.55, postures, "front_stop") and _blocked(ck, 0.35, postures, "left_stop")
    assert not _blocked(ck, -0.6, postures, "stop")  # inside the sector: the posts leave postures free
    # the sector the scan configuration's base angle can turn in: bounded by the first blocked angles either side
    step = 0.05
    hi = next(a for a in np.arange(start[0], np.pi, step) if _blocked(ck, a, postures, "stop"))
    lo = next(a for a in np.arange(start[0], -np.pi, -step) if _blocked(ck, a, postures, "stop"))
    assert -1.3 < lo < -0.9 and -0.15 < hi < 0.0
    closed = reachable = 0
    for y, valid in _free_goals_over_the_bin(cell, ck):
        inside = [lo < q[0] < hi for q in valid]
        closed += not any(inside)
        reachable += any(inside)
        if y > 0.05:  # the left part: only goals the sector does not hold
            assert not any(inside), (y, [q[0] for q in valid])
    assert closed >= 8 and reachable >= 8
