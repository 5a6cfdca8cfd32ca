"""The path cost at a grasp pose, estimated from the map's test grasps (``RankSettings.estimate``).

* ``nearest`` (the thesis, Alg. 7): the cost of the matched test grasp, the mean over its successful
  repetitions; none when that test grasp is unreachable.
* ``kernel``: a kernel-weighted average over the test grasps around the pose. The candidates are the
  orientations of the ``neighbours`` test points nearest the pose; each repetition that succeeded (the map's
  ``rep_*`` columns; the test grasp's mean when the map has none) weighs
  ``w = exp(−½·[(φ1/h_pos)² + (φ2/h_ang)²])`` (a Gaussian in position × rotation angle; h_pos = the map's grid
  step, h_ang = its orientation spacing unless set); the repetitions of the heaviest test grasps count, about
  ``samples`` of them.
* ``branch`` (default): the kernel, with each repetition put in the IK branch of the pose nearest the goal
  configuration its path ended in (the goal check's branches; a repetition farther than ``branch_radius``
  from every branch of the pose ended in a branch the pose does not have and is left out), and its cost moved
  to the pose's branch: the repetitions' costs follow the joint distance from the scan configuration to the
  goal, so ``J + slope·(log D_pose − log D_rep)``, with ``slope`` fitted once over the map's repetitions
  (least squares of J on log D). The planner ends in whichever free branch it reaches; the estimate is the
  expected cost over the branches the neighbours ended in.

The map's own verdict where the goal is free (``p_path``): the kernel-weighted success rate (successes over
repetitions) of the test grasps around whose goal was free; a test grasp whose goal collided says nothing about a
pose whose goal does not. With the goal check and ``RankSettings.verdict='kernel'``, a pose is called unreachable
when it is below ``RankSettings.path_threshold`` (the default verdict is in joint space: verdict.py).

Every estimate has an uncertainty: the weighted standard deviation of its repetitions' (moved) costs. A pose
with no successful repetition around it gets the median cost of the map's reachable test grasps and their
standard deviation (``prior``): it is ranked among the others, not after them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..reachability.map import ReachabilityMap

REP_COLUMNS = ("rep_path_length", "rep_planning_time", "rep_n_checks", "rep_execution_time", "rep_goal")


@dataclass(frozen=True)
class Estimate:
    cost: np.ndarray  # J' estimate (+inf: nearest, unreachable test grasp)
    sd: np.ndarray  # its uncertainty (weighted standard deviation of the repetitions' costs)
    n_eff: np.ndarray  # effective number of repetitions behind it ((Σw)²/Σw²; 0: the prior)
    p_path: np.ndarray  # kernel-weighted success rate of the free-goal test grasps around (NaN: none around)


class CostEstimator:
    """The kernel and branch estimates over one map (module doc). Built once per map (~ms)."""

    def __init__(self, rmap: ReachabilityMap, h_pos: float, h_ang: float, neighbours: int, samples: int,
                 branch_radius: float, start=None):
        """The settings as :class:`~binpick_core.ranking.ranker.RankSettings` (their one home) names them."""
        self.map, self.h_pos, self.h_ang = rmap, float(h_pos), float(h_ang)
        self.neighbours, self.samples, self.branch_radius = int(neighbours), int(samples), float(branch_radius)
        w = rmap.weights
        cols = rmap.columns
        if all(c in cols for c in REP_COLUMNS):
            reps = [len(x) if x is not None else 0 for x in cols["rep_path_length"]]
            row = np.repeat(np.arange(len(rmap)), reps)
            flat = lambda c: np.array([v for x in cols[c] if x is not None for v in x], float)  # noqa: E731
            effort = "rep_n_checks" if rmap.phi4_source() == "n_checks" else "rep_planning_time"
            phi = rmap.phi_of(flat("rep_path_length"), flat(effort), flat("rep_execution_time"))
            goal = np.array([g for x in cols["rep_goal"] if x is not None for g in x], float).reshape(len(row), -1)
        else:  # a map without repetitions: the test grasps' means, goals unknown
            row = np.flatnonzero(rmap.reachable)
            phi, goal = rmap.phi[row], None
        J = w["alpha"] * phi[:, 0] + w["beta"] * phi[:, 1] + w["delta"] * phi[:, 2]
        self.sample_cost, self.sample_goal = J, goal
        order = np.argsort(row, kind="stable")
        row, self.sample_cost = row[order], J[order]
        if goal is not None:
            self.sample_goal = goal[order]
            self.sample_goal_sq = (self.sample_goal * self.sample_goal).sum(1)  # once per map, not per query
        counts = np.bincount(row, minlength=len(rmap))
        self.row_samples = np.full((len(rmap), max(1, counts.max(initial=0))), -1, np.int64)  # samples of each row
        first = np.r_[0, np.cumsum(counts)[:-1]]
        self.row_samples[row, np.arange(len(row)) - first[row]] = np.arange(len(row))
        self.row_success = self.row_samples[:, 0] >= 0  # a row with a successful repetition
        cols_ = rmap.columns
        self.success_rate = (np.asarray(cols_["success_count"], float) / np.asarray(cols_["repetitions"], float)
                             if "success_count" in cols_ and "repetitions" in cols_ else rmap.reachable.astype(float))
        self.goal_free = (np.asarray(cols_["ik_collision_free"], bool) if "ik_collision_free" in cols_
                          else np.ones(len(rmap), bool))
        reach = rmap.cost[np.isfinite(rmap.cost)]
        self.prior = (float(np.median(reach)), float(np.std(reach))) if len(reach) else (0.0, 0.0)
        self.slope, self.intercept, self.fit_sd, self.start = 0.0, 0.0, 0.0, None
        if goal is not None and start is not None and len(J) > 2:
            self.start = np.asarray(start, float)
            lg = np.log(np.maximum(np.linalg.norm(self.sample_goal - self.start, axis=1), 1e-9))
            self.sample_logd = lg
            if np.ptp(lg) > 0:
                self.slope, self.intercept = (float(c) for c in np.polyfit(lg, self.sample_cost, 1))
                self.fit_sd = float(np.std(self.sample_cost - self.intercept - self.slope * lg))

    def __call__(self, positions, quats, branches=None, bounds=None, with_p_path: bool = True) -> Estimate:
        """Estimates at poses (positions (n, 3), unit quaternions (n, 4)); ``branches``/``bounds`` as
        :meth:`GoalCheck.check` returns them (None: the kernel estimate); ``with_p_path`` False: ``p_path`` is
        left NaN (the default verdict does not read it)."""
        rmap = self.map
        p, q = np.asarray(positions, float).reshape(-1, 3), np.asarray(quats, float).reshape(-1, 4)
        n = len(p)
        k = min(self.neighbours, rmap.n_points)
        dist, pts = rmap.tree.query(p, k=k)
        m = rmap.point_rows.shape[1]
        rows = rmap.point_rows[pts.reshape(n, k)].reshape(n, -1)  # (n, k·m), −1 padding
        r0 = np.maximum(rows, 0)
        d1 = np.repeat(dist.reshape(n, k) ** 2, m, axis=1)  # a test grasp's φ1² is its point's
        dot = np.abs((rmap.quat[r0] @ q[:, :, None])[..., 0])
        d2 = 2.0 * np.arccos(np.minimum(dot, 1.0))  # the rotation angle (to ~1e-8 rad: enough for a weight)
        lw = -0.5 * (d1 / self.h_pos ** 2 + (d2 / self.h_ang) ** 2)
        # the path's odds where the goal is free: over the test grasps whose goal was free, their success rate
        p_path = np.full(n, np.nan)
        if with_p_path:
            free = (rows >= 0) & self.goal_free[r0]
            wf = np.where(free, np.exp(lw - lw.max(1, keepdims=True)), 0.0)
            with np.errstate(invalid="ignore"):
                p_path = (wf * self.success_rate[r0]).sum(1) / wf.sum(1)
        lw = np.where((rows >= 0) & self.row_success[r0], lw, -np.inf)  # those with a success
        reps = self.row_samples.shape[1]
        top = min(-(-self.samples // reps), lw.shape[1])  # the heaviest test grasps, then their repetitions
        pick = np.argpartition(-lw, top - 1, axis=1)[:, :top]
        lw, r0 = np.take_along_axis(lw, pick, 1), np.take_along_axis(r0, pick, 1)
        smp = self.row_samples[r0]  # (n, top, reps)
        lw = np.where(smp >= 0, lw[..., None], -np.inf).reshape(n, -1)
        smp = smp.reshape(n, -1)
        valid = np.isfinite(lw)
        s0 = np.maximum(smp, 0)
        J, logd = self.sample_cost[s0], None
        if branches is not None and self.sample_goal is not None:
            J, valid, logd = self._moved_to_branches(J, valid, s0, branches, bounds)
        top_lw = np.max(np.where(valid, lw, -np.inf), 1, keepdims=True)
        w = np.where(valid, np.exp(np.where(valid, lw - np.where(np.isfinite(top_lw), top_lw, 0.0), -np.inf)), 0.0)
        sw = w.sum(1)
        has = sw > 0
        mean = np.where(has, (w * np.where(valid, J, 0.0)).sum(1) / np.where(has, sw, 1.0), self.prior[0])
        var = (w * np.where(valid, J - mean[:, None], 0.0) ** 2).sum(1) / np.where(has, sw, 1.0)
        sd = np.where(has, np.sqrt(var), self.prior[1])
        if logd is not None:  # no repetition in the pose's one branch around: the fit J(log D) at its D
            mean = np.where(has, mean, self.intercept + self.slope * logd)
            sd = np.where(has, sd, self.fit_sd)
        n_eff = np.where(has, sw ** 2 / np.maximum((w ** 2).sum(1), 1e-300), 0.0)
        return Estimate(mean, sd, n_eff, p_path)

    def _moved_to_branches(self, J, valid, s0, branches, bounds):
        """Each repetition to the pose's nearest branch (left out beyond ``branch_radius``), its cost moved to it."""
        n, S = J.shape
        nb = np.diff(bounds)
        B = max(1, int(nb.max(initial=0)))
        W = np.full((n, B, branches.shape[1] if len(branches) else self.sample_goal.shape[1]), np.nan)
        slot = np.arange(len(branches)) - np.repeat(bounds[:-1], nb)
        W[np.repeat(np.arange(n), nb), slot] = branches
        has, logd = ~np.isnan(W[..., 0]), None
        W0 = np.where(has[..., None], W, 0.0)
        G = self.sample_goal[s0]  # (n, S, nq)
        d2 = self.sample_goal_sq[s0][..., None] + (W0 * W0).sum(2)[:, None, :] - 2.0 * np.einsum("nsd,nbd->nsb", G, W0)
        d2 = np.where(has[:, None, :], d2, np.inf)  # (n, S, B) squared distances
        b = d2.argmin(2)
        valid = valid & (np.take_along_axis(d2, b[..., None], 2)[..., 0] <= self.branch_radius ** 2)
        if self.start is not None and self.slope:
            # log D_pose − log D_rep, D = the distance from the scan configuration (the goals' own, cached)
            DW = np.log(np.maximum(np.linalg.norm(W0 - self.start, axis=2), 1e-9))  # (n, B)
            move = np.take_along_axis(DW, b, 1) - self.sample_logd[s0]
            J = J + self.slope * np.where(valid, move, 0.0)
            if B == 1:
                logd = np.where(has[:, 0], DW[:, 0], np.nan)
        return J, valid, logd
