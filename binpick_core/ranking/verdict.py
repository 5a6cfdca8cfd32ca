"""The map's verdict on a free goal, in joint space (``RankSettings.verdict='joint'``): is the goal configuration
reachable from the scan configuration?

Whether a collision-free goal can be reached is a property of the goal *configuration*: an obstacle that closes
off part of the free joint space (posts that stop the base joint, a wall) closes off every goal beyond it,
whichever grasp pose asks for it. Neighbours in workspace position × approach blur that edge (a grasp's branches
move with its spin); neighbours in joint space do not. So the map's test grasps are read as labelled goal
configurations:

* **reached**: the goal each successful repetition's path ended in (the map's ``rep_goal``);
* **not reached**: every collision-free IK branch of a test grasp whose goal was free and whose every repetition
  failed (the planner was given them all as goals and reached none), once per branch.

A branch of a pose is *reachable* when at least ``path_threshold`` of the ``verdict_neighbours`` labelled
configurations nearest it (Euclidean distance over the joints, in rad or m) were reached; a pose is reachable when
one of its collision-free branches is. Its path is expected to end in the first of those in the planner's order
(the branch the cost estimate uses). The settings (all joints alike, 5 neighbours, ½) were chosen on 400 held-out
poses of the stand-posts cell (seed 0) and are reported on 1000 others (docs/ranking.md).

Built once per map: the goal check's branches of the failed test grasps, a k-d tree over the labels (~ms).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..reachability.map import ReachabilityMap


class JointVerdict:
    """Labelled goal configurations of one map (module doc), queried per IK branch."""

    def __init__(self, rmap: ReachabilityMap, goal_check, neighbours: int, threshold: float):
        cols, nq = rmap.columns, goal_check.cell.nq
        reached = np.array([g for x in cols["rep_goal"] if x is not None for g in x], float).reshape(-1, nq)
        failed = np.flatnonzero((np.asarray(cols["success_count"]) == 0)
                                & np.asarray(cols["ik_collision_free"], bool))
        T = np.tile(np.eye(4), (len(failed), 1, 1))
        T[:, :3, :3], T[:, :3, 3] = rmap.R[failed], rmap.xyz[failed]
        W = goal_check.check(T)[1]
        missed = W[[not goal_check.checker.in_collision(q) for q in W]].reshape(-1, nq)
        self.goals = np.vstack([reached, missed])
        self.reached = np.r_[np.ones(len(reached)), np.zeros(len(missed))]
        self.k, self.threshold = min(int(neighbours), len(self.goals)), float(threshold)
        self.tree = cKDTree(self.goals) if len(self.goals) else None
        self.in_collision = goal_check.checker.in_collision

    @staticmethod
    def usable(rmap: ReachabilityMap) -> bool:
        """Whether the map records its repetitions' goals (maps swept with ``rep_goal``)."""
        return all(c in rmap.columns for c in ("rep_goal", "success_count", "ik_collision_free"))

    def reached_fraction(self, configurations) -> np.ndarray:
        """The fraction of the nearest labelled goal configurations that were reached, per configuration."""
        q = np.asarray(configurations, float)
        if self.tree is None or not len(q):
            return np.ones(len(q))
        _, idx = self.tree.query(q, k=self.k)
        return self.reached[np.asarray(idx).reshape(len(q), -1)].mean(1)

    def __call__(self, branches, bounds, first) -> np.ndarray:
        """Per pose, the index in ``branches`` of the first collision-free branch the map calls reachable (−1:
        none), from :meth:`GoalCheck.check`'s (branches, bounds, goal): the branches before ``first`` collide;
        one after it is collision-checked only where the free ones before it are called unreachable."""
        first = np.asarray(first, np.int64)
        out = np.full(len(first), -1, np.int64)
        ok = np.flatnonzero(first >= 0)
        if not len(ok):
            return out
        good = self.reached_fraction(branches[first[ok]]) >= self.threshold  # the first free branch
        out[ok[good]] = first[ok[good]]
        bad = ok[~good]  # the first free branch is called unreachable: the branches after it, one query
        lo, n = first[bad] + 1, np.asarray(bounds)[bad + 1] - first[bad] - 1
        start = np.r_[0, np.cumsum(n)[:-1]].astype(np.int64)
        later = self.reached_fraction(branches[np.repeat(lo - start, n) + np.arange(n.sum())]) >= self.threshold
        for j in range(len(bad)):
            for k in np.flatnonzero(later[start[j]:start[j] + n[j]]):  # (in order: the first free one)
                if not self.in_collision(branches[lo[j] + k]):
                    out[bad[j]] = lo[j] + k
                    break
        return out
