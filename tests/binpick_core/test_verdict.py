"""The map's verdict on free goals in joint space (binpick_core/ranking/verdict.py) against answers known by
construction: a two-joint world whose reachable goals are those with q1 in a sector (as the stand posts make it,
docs/ranking.md), its IK and collisions given by hand, so which branch is reachable is known exactly."""

import numpy as np
import pytest

from binpick_core.reachability.grasps import DOWN
from binpick_core.reachability.map import ReachabilityMap
from binpick_core.ranking.ranker import Ranker
from binpick_core.ranking.verdict import JointVerdict
from test_ranking import hand_map, pose

SECTOR = (-1.1, -0.05)  # q1 of the goals a path from the scan configuration reaches


def branches_of(x: float) -> np.ndarray:
    """The hand IK of a pose at x: two branches, q = (x, 0) and (x − 1.5, 0.6)."""
    return np.array([[x, 0.0], [x - 1.5, 0.6]])


def in_collision(q) -> bool:
    return q[1] > 0.9


def sector_truth(x: float) -> bool:
    """Reachable: a collision-free branch with q1 in the sector."""
    return any(SECTOR[0] < q[0] < SECTOR[1] and not in_collision(q) for q in branches_of(x))


class Checker:
    def in_collision(self, q):
        return in_collision(q)


class Cell:
    nq = 2


class HandGoalCheck:
    """The goal check's interface (GoalCheck.check) over the hand IK and collisions; poses by their x."""
    cell, checker, start = Cell(), Checker(), np.zeros(2)

    def check(self, T, planner_order=False):
        T = np.asarray(T, float).reshape(-1, 4, 4)
        per = [branches_of(t[0, 3]) for t in T]
        W = np.concatenate(per) if per else np.zeros((0, 2))
        bounds = np.arange(len(T) + 1) * 2
        first = np.full(len(T), -1)
        for i in range(len(T)):
            free = [k for k in range(2) if not in_collision(W[2 * i + k])]
            first[i] = 2 * i + free[0] if free else -1
        return np.where(first >= 0, "ok", "goal_in_collision").astype(object), W, bounds, first


def line_map(xs) -> ReachabilityMap:
    """Test grasps at x in ``xs`` (one orientation), each planned as the world dictates: a success ends in its
    first collision-free branch in the sector (``rep_goal``); a failure reached none."""
    goals, ok = [], []
    for x in xs:
        reach = [q for q in branches_of(x) if SECTOR[0] < q[0] < SECTOR[1] and not in_collision(q)]
        ok.append(bool(reach))
        goals.append([reach[0].tolist()] if reach else None)
    n = len(xs)
    extra = {"rep_goal": goals, "success_count": np.array(ok, int), "repetitions": np.ones(n, int),
             "ik_collision_free": np.ones(n, bool)}
    phi = [[0.1] * 3 if r else [np.nan] * 3 for r in ok]
    t = hand_map([[x, 0, 0] for x in xs], [DOWN], ok, phi, index=[[i, 0, 0] for i in range(n)], extra=extra)
    return ReachabilityMap.from_table(t)


def test_the_nearest_labels_vote_by_hand():
    # reached: the goals of the grasps at x = -0.5, -0.6; not reached: both branches of the failed one at -1.5
    m = line_map([-0.5, -0.6, -1.5])
    v = JointVerdict(m, HandGoalCheck(), neighbours=1, threshold=0.5)
    assert sorted(map(tuple, v.goals[v.reached == 0])) == [(-3.0, 0.6), (-1.5, 0.0)]
    assert v.reached_fraction([[-1.4, 0.0], [-0.55, 0.0], [-2.9, 0.6]]).tolist() == [0.0, 1.0, 0.0]
    v3 = JointVerdict(m, HandGoalCheck(), neighbours=3, threshold=0.5)
    # at (-0.5, 0): the two reached goals (0 and 0.1 rad away), then (-1.5, 0) (1 rad) before (-3, 0.6) (2.6)
    assert v3.reached_fraction([[-0.5, 0.0]])[0] == pytest.approx(2 / 3)
    # branches (first free one first): the first is called unreachable, the second reachable and free -> it;
    # the second reachable but in collision -> none; the first reachable -> it
    W = np.array([[-1.4, 0.0], [-0.55, 0.0], [-1.4, 0.0], [-0.55, 1.0], [-0.5, 0.0], [-1.4, 0.0]])
    assert v(W, np.array([0, 2, 4, 6]), np.array([0, 2, 4])).tolist() == [1, -1, 4]
    assert v(W, np.array([0, 2, 4, 6]), np.array([-1, -1, -1])).tolist() == [-1, -1, -1]


def test_the_ranker_calls_the_sector_and_the_goal_check_alone_does_not():
    xs = np.round(np.arange(-2.0, 1.0001, 0.1), 3)
    m = line_map(xs)
    rng = np.random.default_rng(3)
    q = rng.uniform(-2.0, 1.0, 300)
    edges = np.array([SECTOR[0], SECTOR[1], SECTOR[0] + 1.5])
    q = q[np.abs(q[:, None] - edges).min(1) > 0.1]  # a grid step from the sector's edges (branch 1: x − 1.5)
    T = np.array([pose([x, 0, 0], DOWN) for x in q])
    truth = np.array([sector_truth(x) for x in q])
    assert 0.2 < truth.mean() < 0.8
    gc = HandGoalCheck()
    joint = Ranker(m, goal_checker=gc, estimate="nearest", tolerance=np.inf, angle_tolerance=None).score_poses(T)
    assert (joint.reachable == truth).all()
    alone = Ranker(m, goal_checker=gc, estimate="nearest", tolerance=np.inf, angle_tolerance=None,
                   path_threshold=0.0).score_poses(T)
    assert alone.reachable.all() and not truth.all()  # the goal check alone: every goal here has a free branch
