"""The planner's goal test of TCP poses, batched for ranking: does a grasp's own pose have an IK branch inside
the joint limits that is collision-free at the goal? (``ok`` / ``no_ik`` / ``goal_in_collision``.)"""

from __future__ import annotations

import numpy as np

from .. import BinpickError
from ..cell.build import build_cell
from ..collision.checker import CollisionChecker
from ..collision.acm import robot_geoms
from ..planning.ik import IKSolver, wrap_into_limits
from ..reachability.map import ReachabilityMap

GOAL_OK, GOAL_UNCHECKED = "ok", "unchecked"


class GoalCheck:
    """The planner's goal test of a TCP pose, batched for ranking: every IK branch inside the joint limits,
    collision-checked until one is free (``ok``), else ``goal_in_collision``; no branch: ``no_ik``. The same IK
    and wrapping as the sweep (``PathPlanner.plan`` → ``IKSolver.solve``); the collision verdicts come from the
    exact filter (:class:`~binpick_core.collision.exact_filter.FilteredChecker`: the exact checker's verdict at every
    state), so a goal verdict equals the sweep's.

    Speed (benchmarks/bench_goal_check.py): branches nearest the scan configuration first (the one most often
    free); when the first branch collides, the tool–environment pairs alone are tested at it: the links on the
    last joint (flange and tool) sit where the TCP pose puts them in every branch (to the IK's round-off), so a
    tool–scene collision there is one at every branch and decides the pose without checking the others
    (tests/binpick_core/test_goal_check.py: the planner's verdicts on 1000 poses, every path taken).

    ``checker``: ``filtered`` (default: ~2 ms less per 400 grasps) or ``exact`` (the sweep's default
    :class:`~binpick_core.collision.checker.CollisionChecker`: no ~1 s build of the filter's covers on the first use in a
    process, for one-shot ranking); the same verdicts."""

    def __init__(self, cell, checker: str = "filtered"):
        import pinocchio as pin
        if checker == "filtered":
            from ..collision.exact_filter import FilteredChecker as make  # (numba: 0.25 s to import, only when used)
        elif checker == "exact":
            make = CollisionChecker
        else:
            raise BinpickError(f"goal_check.checker: {checker!r} is not one of exact, filtered")
        self._pin = pin
        self.cell = cell
        self.checker = make(cell)
        self.ik = IKSolver(cell, self.checker)
        self._ref = cell.scan()
        gos, last, robot = cell.mesh_model.geometryObjects, cell.model.njoints - 1, robot_geoms(cell)
        tool = {g for g in range(len(gos)) if gos[g].parentJoint == last}
        self._tool_env = np.array([(a in tool and b not in robot) or (b in tool and a not in robot)
                                   for a, b in self.checker.pairs], bool)
        self._tool_pairs = np.flatnonzero(self._tool_env).tolist()

    @property
    def start(self) -> np.ndarray:
        """The scan configuration the planner starts from (branches are ordered and measured from it)."""
        return self._ref

    @staticmethod
    def for_map(rmap: ReachabilityMap, checker: str = "filtered") -> "GoalCheck":
        """The goal check of the cell a map was made with (from the map's config)."""
        spec = rmap.cell_spec()
        if spec is None:
            raise BinpickError("ranking.goal_check: the map carries no cell config (a hand-built map?); "
                               "pass goal_check='off' or a GoalCheck of the cell")
        return GoalCheck(build_cell(spec), checker)

    def __call__(self, T) -> np.ndarray:
        return self.check(T)[0]

    def check(self, T, planner_order: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(verdicts, branches, bounds, goal): each pose's verdict; its IK branches inside the joint limits (the
        planner's candidate goals), pose i's in ``branches[bounds[i]:bounds[i + 1]]``, nearest the scan
        configuration first (the order most often decided by the first check) or, ``planner_order``, in the order
        the planner adds them as goal states; and ``goal[i]``, the index in ``branches`` of the first
        collision-free one in that order (−1: none). With the planner's order that is the branch its path ends in
        almost always (96 % of 547 held-out poses, docs/ranking.md): the goal tree grows from it first."""
        T = np.asarray(T, float).reshape(-1, 4, 4)
        out = np.empty(len(T), object)
        cell, ik = self.cell, self.ik
        if ik.ur_model is None:  # numeric IK: pose by pose, as the planner does
            per = [np.asarray(ik.solve(t, ref=self._ref, check_collision=False).branches, float).reshape(-1, cell.nq)
                   for t in T]
            W = np.concatenate(per) if per else np.zeros((0, cell.nq))
            bounds = np.r_[0, np.cumsum([len(b) for b in per])].astype(np.int64)
        else:
            sols, owner = ik.analytic_all(T)  # the analytic IK, then the planner's wrapping in one batch
            W, ok = wrap_into_limits(sols, cell.lower, cell.upper, self._ref)
            pose = owner[ok]  # (rows with a NaN fail the limit test: IKSolver leaves them out)
            by = (np.argsort(pose, kind="stable") if planner_order  # per pose: the solver's order, as IKSolver
                  else np.lexsort((np.linalg.norm(W - self._ref, axis=1), pose)))  # per pose, nearest the scan first
            W, pose = W[by], pose[by]
            bounds = np.searchsorted(pose, np.arange(len(T) + 1))
        goal = np.full(len(T), -1, np.int64)
        for i in range(len(T)):
            out[i], k = self._verdict(W[bounds[i]:bounds[i + 1]])
            goal[i] = bounds[i] + k if k >= 0 else -1
        return out, W, bounds, goal

    def _verdict(self, branches) -> tuple[str, int]:
        """(verdict, index of the first free branch or −1)."""
        if not len(branches):
            return "no_ik", -1
        collides, everywhere = self._first_branch(branches[0], len(branches) > 1)
        if not collides:
            return GOAL_OK, 0
        if everywhere:
            return "goal_in_collision", -1  # the same in every branch
        for k in range(1, len(branches)):  # (stops at the first free one)
            if not self.checker.in_collision(branches[k]):
                return GOAL_OK, k
        return "goal_in_collision", -1

    def _first_branch(self, q, more: bool) -> tuple[bool, bool]:
        """(whether q collides, whether a tool–environment pair does: then so does every branch; asked only where
        ``more`` branches follow), exactly: coal (hulls, then meshes where they touch) on the pairs, as the
        checkers' own pair tests. With the filter, coal tests the tool–environment pairs its proofs could not
        clear (FilteredChecker.flag) first, so a hit there answers both (on 400 detector grasps the planner's
        first branch collides at 89 poses, at 60 of them by the tool)."""
        ck, pin, cell = self.checker, self._pin, self.cell
        if not hasattr(ck, "flag"):
            if not ck.in_collision(q):
                return False, False
            pin.updateGeometryPlacements(ck.model, ck.data, cell.hull_model, ck.hull_data, q)
            pin.updateGeometryPlacements(ck.model, ck.data, cell.mesh_model, ck.mesh_data)
            return True, more and self._hit(self._tool_pairs)
        nf, _ = ck.flag(q)  # (certificate cells it met unproven stay so: a proof only speeds up later states)
        if not nf:
            return False, False
        flagged = ck._flagged[:nf].tolist()
        tool, rest = [k for k in flagged if self._tool_env[k]], [k for k in flagged if not self._tool_env[k]]
        pin.updateGeometryPlacements(ck.model, ck.data, cell.hull_model, ck.hull_data, q)
        pin.updateGeometryPlacements(ck.model, ck.data, cell.mesh_model, ck.mesh_data)
        if self._hit(tool):
            return True, True
        return self._hit(rest), False

    def _hit(self, pairs) -> bool:
        """Whether one of the pairs collides (hulls, then meshes where they touch), the checker's hulls and
        meshes placed at the state."""
        ck, pin, cell = self.checker, self._pin, self.cell
        return any(pin.computeCollision(cell.hull_model, ck.hull_data, k)
                   and pin.computeCollision(cell.mesh_model, ck.mesh_data, k) for k in pairs)
