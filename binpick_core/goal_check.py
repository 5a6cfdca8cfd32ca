"""The planner's goal test of TCP poses, batched for ranking: does a grasp's own pose have an IK branch inside
the joint limits that is collision-free at the goal? (``ok`` / ``no_ik`` / ``goal_in_collision``.)"""

from __future__ import annotations

import numpy as np

from . import BinpickError
from .map import ReachabilityMap

GOAL_OK, GOAL_UNCHECKED = "ok", "unchecked"


class GoalCheck:
    """The planner's goal test of a TCP pose, batched for ranking: every IK branch inside the joint limits,
    collision-checked until one is free (``ok``), else ``goal_in_collision``; no branch: ``no_ik``. The same IK
    and exact checker as the sweep (``PathPlanner.plan``), so a goal verdict equals the sweep's."""

    def __init__(self, cell):
        from .collision import CollisionChecker
        from .ik import IKSolver
        self.cell = cell
        self.checker = CollisionChecker(cell)
        self.ik = IKSolver(cell, self.checker)
        self._ref = cell.scan()
        # links on the last joint (the flange and the tool) sit where the TCP pose puts them in every branch:
        # one of them in collision with the environment at one branch is in collision at all
        from .collision import _robot_geoms
        gos, last, robot = cell.mesh_model.geometryObjects, cell.model.njoints - 1, _robot_geoms(cell)
        self._tool = {cell.geom_links[g] for g in range(len(gos)) if gos[g].parentJoint == last}
        self._env = {cell.geom_links[g] for g in range(len(gos)) if g not in robot}

    @staticmethod
    def for_map(rmap: ReachabilityMap) -> "GoalCheck":
        """The goal check of the cell a map was made with (from the map's config)."""
        from .cell import CellSpec, build_cell
        cfg = rmap.config.get("cell")
        if cfg is None:
            raise BinpickError("ranking.goal_check: the map carries no cell config (a hand-built map?); "
                               "pass goal_check='off' or a GoalCheck of the cell")
        return GoalCheck(build_cell(CellSpec.from_dict(cfg)))

    def __call__(self, T) -> np.ndarray:
        T = np.asarray(T, float).reshape(-1, 4, 4)
        out = np.empty(len(T), object)
        if not len(T):
            return out
        cell, ik = self.cell, self.ik
        if ik._ur is None:  # numeric IK: pose by pose, as the planner does
            for i, t in enumerate(T):
                out[i] = self._verdict(ik.solve(t, ref=self._ref, check_collision=False).branches)
            return out
        # analytic IK for all poses, then the planner's wrapping into the joint limits in one batch
        mod, A_inv = ik._ur
        tips = A_inv @ T @ ik._tcp_inv.homogeneous
        raw = np.full((len(T), 8, cell.nq), np.nan)
        for i, t in enumerate(tips):
            sols = mod.inverse_kinematics(np.ascontiguousarray(t))
            if len(sols):
                raw[i, :len(sols)] = np.asarray(sols)[:8]
        finite = np.all(np.isfinite(raw), axis=2)
        two_pi, ref = 2 * np.pi, self._ref
        W = raw + two_pi * np.round((ref - np.nan_to_num(raw)) / two_pi)
        W = np.where(W > cell.upper + 1e-12, W - two_pi, W)
        W = np.where(W < cell.lower - 1e-12, W + two_pi, W)
        inside = finite & np.all((W >= cell.lower - 1e-12) & (W <= cell.upper + 1e-12), axis=2)
        near = np.where(inside, np.linalg.norm(W - ref, axis=2), np.inf)
        for i in range(len(T)):
            # nearest the scan configuration first: the branch most often free (a verdict needs one)
            out[i] = self._verdict([W[i, k] for k in np.argsort(near[i]) if inside[i, k]])
        return out

    def _verdict(self, branches) -> str:
        if not len(branches):
            return "no_ik"
        ck = self.checker
        if not ck.in_collision(branches[0]):
            return GOAL_OK
        if len(branches) > 1 and any((a in self._tool and b in self._env) or (b in self._tool and a in self._env)
                                     for a, b in ck.colliding_pairs(branches[0])):
            return "goal_in_collision"  # the tool hits the scene: the same in every branch
        if any(not ck.in_collision(q) for q in branches[1:]):  # (stops at the first free one)
            return GOAL_OK
        return "goal_in_collision"
