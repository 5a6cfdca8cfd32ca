"""Cost estimates at a pose (binpick_core/ranking/estimate.py) on hand-built maps where the answer is computed by
hand: the kernel's weights, repetitions from the map's rep_* columns, the branch filter and move, the prior."""

import math

import numpy as np
import pyarrow as pa
import pytest

from binpick_core import BinpickError
from binpick_core.reachability.grasps import DOWN, rot_x
from binpick_core.reachability.map import ReachabilityMap, matrix_to_quat
from binpick_core.ranking.estimate import CostEstimator
from binpick_core.ranking.ranker import Ranker, RankSettings
from test_ranking import hand_map, pose

W = {"alpha": 1.0, "beta": 1.0, "delta": 1.0}


def two_points(reachable=(True, True), reps=None):
    """Points A = (0, 0, 0), B = (0.1, 0, 0), one orientation (straight down); costs 0.3 and 0.9 (φ3 = φ4 = φ5)."""
    phi = [[0.1] * 3, [0.3] * 3]
    phi = [p if r else [np.nan] * 3 for p, r in zip(phi, reachable)]
    return ReachabilityMap.from_table(hand_map([[0, 0, 0], [0.1, 0, 0]], [DOWN], list(reachable), phi,
                                               index=[[0, 0, 0], [1, 0, 0]], extra=reps))


def estimator(m, h_pos, h_ang, **kw):
    d = RankSettings()
    kw = {"neighbours": d.neighbours, "samples": d.samples, "branch_radius": d.branch_radius, **kw}
    return CostEstimator(m, h_pos, h_ang, **kw)


def estimate(m, p, R=DOWN, h_pos=0.05, h_ang=0.3, **kw):
    e = estimator(m, h_pos, h_ang, **kw)
    return e(np.atleast_2d(p), matrix_to_quat(np.asarray(R)[None]))


def test_kernel_is_the_gaussian_weighted_mean_of_the_neighbours():
    m = two_points()
    mid = estimate(m, [0.05, 0, 0])  # equal distances: the mean
    assert mid.cost[0] == pytest.approx(0.6) and mid.sd[0] == pytest.approx(0.3) and mid.n_eff[0] == pytest.approx(2)
    # at 0.02 m from A: weights exp(-½(0.02/0.05)²), exp(-½(0.08/0.05)²)
    wa, wb = math.exp(-0.5 * 0.4 ** 2), math.exp(-0.5 * 1.6 ** 2)
    assert estimate(m, [0.02, 0, 0]).cost[0] == pytest.approx((0.3 * wa + 0.9 * wb) / (wa + wb))
    # the angle counts the same way: a pose rotated 0.3 rad at A has A's weight times exp(-½)
    e = estimate(m, [0.05, 0, 0], R=rot_x(0.3) @ DOWN)
    assert e.cost[0] == pytest.approx(0.6)  # both neighbours at the same angle: still the mean


def test_an_unreachable_neighbour_gives_no_cost_and_no_neighbour_gives_the_prior():
    m = two_points(reachable=(False, True))
    e = estimate(m, [0.0, 0, 0])  # on A (unreachable): B's cost, not none
    assert e.cost[0] == pytest.approx(0.9) and np.isfinite(e.cost[0])
    far = estimate(m, [0.0, 0, 0], neighbours=1)  # A alone is looked at and has no success: the map's median
    assert far.cost[0] == pytest.approx(0.9) and far.n_eff[0] == 0


def test_repetitions_come_from_the_rep_columns_and_the_branch_filter_leaves_out_other_branches():
    goal_a, goal_b = [0.0] * 6, [3.0, 0, 0, 0, 0, 0]  # A's two repetitions ended in two different branches
    reps = {"rep_path_length": [[1.0, 4.0], [2.0]], "rep_planning_time": [[0.1, 0.1], [0.1]],
            "rep_n_checks": [[10, 10], [10]], "rep_execution_time": [[1.0, 1.0], [1.0]],
            "rep_goal": [[goal_a, goal_b], [goal_a]], "path_length": [2.5, 2.0], "planning_time": [0.1, 0.1],
            "execution_time": [1.0, 1.0]}
    m = two_points(reps=reps)
    # J of a repetition on the map's scale: the map's reachable path lengths span [2.0, 2.5] (their means)
    lo, hi = math.log(2.0), math.log(2.5)
    J = lambda L: (math.log(L) - lo) / (hi - lo)  # noqa: E731  (φ4 = φ5 = 0: all equal)
    on_a = estimate(m, [0.0, 0, 0], h_pos=0.01)
    wb = math.exp(-0.5 * 10 ** 2)
    assert on_a.cost[0] == pytest.approx((J(1.0) + J(4.0) + wb * J(2.0)) / (2 + wb))
    # the pose has one branch, near goal_a: the repetition that ended at goal_b (3 rad away) is left out
    est = estimator(m, 0.01, 0.3, branch_radius=1.0)
    e = est(np.zeros((1, 3)), matrix_to_quat(DOWN[None]), np.array([goal_a], float), np.array([0, 1]))
    assert e.cost[0] == pytest.approx((J(1.0) + wb * J(2.0)) / (1 + wb))
    # the move to the pose's branch: J + slope·(log D_pose − log D_rep), D from the scan configuration
    start = np.array([0.0, 0, 0, 0, 0, -1.0])
    est = estimator(m, 0.01, 0.3, branch_radius=1.0, start=start)
    branch = np.array([[0.0, 0, 0, 0, 0, 0.5]])  # D = 1.5 at the pose; the repetitions' goal_a has D = 1
    e = est(np.zeros((1, 3)), matrix_to_quat(DOWN[None]), branch, np.array([0, 1]))
    moved = lambda j: j + est.slope * math.log(1.5)  # noqa: E731
    assert est.slope != 0
    assert e.cost[0] == pytest.approx((moved(J(1.0)) + wb * moved(J(2.0))) / (1 + wb))
    # a branch no repetition around ended near (beyond branch_radius of both goals): the fit J(log D) at its D
    lone = np.array([[0.0, 0, 0, 0, 3.0, 0]])
    e = est(np.zeros((1, 3)), matrix_to_quat(DOWN[None]), lone, np.array([0, 1]))
    D = np.linalg.norm(lone[0] - start)
    assert e.n_eff[0] == 0 and e.cost[0] == pytest.approx(est.intercept + est.slope * math.log(D))


def test_the_ranker_gives_every_reachable_pose_a_cost_and_keeps_the_thesis_estimate():
    m = two_points(reachable=(False, True))
    T = np.array([pose([0.0, 0, 0], DOWN), pose([0.1, 0, 0], DOWN)])
    thesis = Ranker(m, goal_check="off", estimate="nearest").score_poses(T)
    assert thesis.cost[0] == math.inf and thesis.cost[1] == pytest.approx(0.9)  # A: unreachable, no cost
    new = Ranker(m, goal_check="off", estimate="kernel").score_poses(T)
    assert new.cost[1] == pytest.approx(0.9) and math.isnan(thesis.cost_sd[1]) and np.isfinite(new.cost_sd[1])
    assert new.cost[0] == math.inf  # without the goal check, reachability is still the map's


@pytest.mark.parametrize("field, value", [("estimate", "mean"), ("kernel_position", 0.0), ("neighbours", 0),
                                          ("branch_radius", -1.0), ("samples", 1.5)])
def test_bad_estimate_settings_name_the_field(field, value):
    with pytest.raises(BinpickError, match=f"ranking.{field}"):
        RankSettings(**{field: value})
