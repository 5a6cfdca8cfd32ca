"""Re-rank a detector's grasps with a path-reachability map (seed §8.2, Algorithm 7; the §9.2 extension).

Cost (Eq 8.9 and the §9.2 proposal, normalised as the issue states):

    J' = χ·φ1/φ1_max + ψ·φ2/π + α·φ3 + β·φ4 + δ·φ5        (+inf when the matched test grasp is unreachable)

with φ3, φ4, φ5 the map's log-min-max normalised path length, planning time and execution time of the matched
test grasp. χ = ψ = 0 and ``estimate='nearest'`` give Eq 8.9 and the thesis's sequential match exactly. The
default ``estimate='branch'`` replaces α·φ3 + β·φ4 + δ·φ5 by the estimate of what the planner will pay at the
grasp's own pose (binpick_core/ranking/estimate.py: the repetitions around it in the IK branch its path will
end in), with an uncertainty (``cost_sd``); every reachable grasp gets one.

Trust: a grasp is *untrusted* when its point lies outside the mapped region, φ1 > ``tolerance`` or φ2 >
``angle_tolerance`` (default ``auto``: the map's orientation spacing, the largest angle between a test orientation
and its nearest neighbour at the same point — a grasp farther from every test orientation than that is not
vouched for; None: off); its map values are reported but flagged. ``untrusted``: ``demote`` (default: after every
trusted grasp of finite cost, before the unreachable ones; the grasps outside the mapped region after every grasp
inside it), ``keep`` (ordered by cost like any other: with χ = ψ = 0 this is Algorithm 7 verbatim) or ``drop``
(left out of the ranking). Ties in cost keep the detector's order (a stable sort); unreachable grasps come last,
in detector order.

Goal check (``goal_check``, default ``auto``: on when the map carries its cell): each grasp's *own* pose is
checked as the planner would — every IK branch inside the joint limits, each collision-checked at the goal
(:class:`GoalCheck`). A grasp whose pose has no collision-free branch is unreachable whatever its matched test
grasp says (``goal`` = ``no_ik`` / ``goal_in_collision``). With the goal check, ``reachable`` is the goal
check's verdict, and the map's where the goal is free (``verdict``): by default a free goal is unreachable when
the labelled goal configurations nearest each of its free IK branches were mostly not reached (verdict.py,
``path_threshold``); ``verdict='kernel'``: when the free-goal test grasps around the pose mostly failed
(estimate.py's ``p_path``). With ``estimate='nearest'`` a free goal
whose matched test grasp is unreachable (``map_reachable``) has no map cost and is ranked after those with one.

The grasps themselves (the (d, v) convention, frame completion, quadrants, the bin transform, grasp files):
binpick_core/ranking/grasp_io.py, importable from here as before.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field, replace
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, Strict, model_validator

from .. import BinpickError
from ..typed import Float, Int, fail, section
from ..files import write_atomic
from .goal_check import GOAL_OK, GOAL_UNCHECKED, GoalCheck  # noqa: F401  (GoalCheck: imported from here in docs)
from .verdict import JointVerdict
from .grasp_io import (_X_REF, QUADRANTS, Grasps, bin_transform, read_grasps,  # noqa: F401  (the last three:
                       transform_grasps)                                        # imported from here in docs)
from ..reachability.map import ReachabilityMap, matrix_to_quat, quat_angle

# ---- ranking ----------------------------------------------------------------------------------------------
ESTIMATES = ("nearest", "kernel", "branch")  # a grasp's path cost from the map (RankSettings.estimate, estimate.py)


Weight = Annotated[Float, Field(ge=0)]
Positive = Annotated[Float, Field(gt=0)]
Count = Annotated[Int, Field(ge=1)]


@section(path="ranking")
class RankSettings:
    """Weights and trust rules of the ranking (``results.rank``'s options). ``alpha``/``beta``/``delta`` None:
    the map's weights (1 when absent)."""
    chi: Weight = Field(0.0, description="weight of φ1, the distance to the matched test point")
    psi: Weight = Field(0.0, description="weight of φ2, the angle to the matched test orientation")
    alpha: Weight | None = Field(None, description="weight of φ3, the path length (null: the map's)")
    beta: Weight | None = Field(None, description="weight of φ4, the planning effort (null: the map's)")
    delta: Weight | None = Field(None, description="weight of φ5, the execution time (null: the map's)")
    tolerance: Annotated[float, Strict(), Field(gt=0)] = Field(
        0.05, description="φ1 beyond this is untrusted [m] (inf: trust every match)")
    angle_tolerance: Positive | Literal["auto"] | None = Field(
        "auto", description="φ2 beyond this is untrusted [rad] (auto: the map's orientation spacing)")
    goal_check: Literal["auto", "on", "off"] = Field("auto", description="on when the map carries its cell "
                                                                        "config (auto)")
    checker: Literal["filtered", "exact"] = Field("filtered", description="the goal check's collisions: filtered "
                                                                         "(faster a call, ~1 s to build) or exact")
    phi1_max: Positive | None = Field(None, description="φ1 normaliser of J' [m] (null: tolerance)")
    match: Literal["auto", "sequential", "joint"] = Field("auto", description="auto: joint iff χ or ψ > 0")
    untrusted: Literal["demote", "keep", "drop"] = Field("demote", description="what happens to untrusted "
                                                                              "matches")
    candidates: Count = Field(16, description="test points considered by the joint match")
    x_ref: Annotated[tuple[Float, ...], Field(min_length=3, max_length=3)] = Field(
        _X_REF, description="frame completion reference axis (non-zero)")
    estimate: Literal[ESTIMATES] = Field(
        "branch", description="the path cost at a grasp (binpick_core/ranking/estimate.py): branch (kernel "
                              "neighbours per IK branch of the grasp's pose; needs the goal check, else kernel), "
                              "kernel or nearest (the thesis's)")
    kernel_position: Positive | None = Field(None, description="the kernel's h_pos [m] (null: the map's grid "
                                                               "step)")
    kernel_angle: Positive | None = Field(None, description="the kernel's h_ang [rad] (null: the map's "
                                                            "orientation spacing)")
    neighbours: Count = Field(4, description="test points whose test grasps the kernel weighs (9: rho +0.008, "
                                             "twice the time)")
    samples: Count = Field(32, description="the heaviest repetitions kept per estimate")
    branch_radius: Positive = Field(1.0, description="a repetition's goal farther from every branch of the pose "
                                                     "is left out [rad]")
    path_threshold: Annotated[Float, Field(ge=0)] = Field(
        0.5, description="with the goal check: a free goal is unreachable when less than this of the map's "
                         "evidence around it was reached (verdict.py / estimate.py's p_path; 0: the goal check "
                         "alone decides)")
    verdict: Literal["joint", "kernel"] = Field(
        "joint", description="the map's verdict on a free goal: joint (the labelled goal configurations nearest "
                             "each free IK branch, binpick_core/ranking/verdict.py; needs the map's rep_goal, else "
                             "kernel) or kernel (the free-goal test grasps around the pose, estimate.py)")
    verdict_neighbours: Count = Field(5, description="the labelled goal configurations nearest a branch that "
                                                     "vote on it (verdict=joint)")

    @model_validator(mode="after")
    def _consistent(self):
        if math.isnan(self.tolerance):
            fail("tolerance", "must be > 0 m (inf: trust every match), got nan")
        if self.phi1_max is None and not math.isfinite(self.tolerance) and self.chi > 0:
            fail("phi1_max", "with an infinite tolerance and χ > 0, give phi1_max")
        if np.linalg.norm(self.x_ref) < 1e-9:
            fail("x_ref", f"must be a non-zero 3-vector, got {self.x_ref!r}")
        return self

    @property
    def mode(self) -> str:
        if self.match != "auto":
            return self.match
        return "joint" if (self.chi > 0 or self.psi > 0) else "sequential"

    @property
    def phi1_norm(self) -> float:
        return float(self.phi1_max if self.phi1_max is not None else self.tolerance)


@dataclass(frozen=True)
class Scores:
    """Per input grasp (input order): the match and its cost parts."""
    grasp_id: np.ndarray  # matched test grasp
    row: np.ndarray
    phi1: np.ndarray
    phi2: np.ndarray
    phi3: np.ndarray
    phi4: np.ndarray
    phi5: np.ndarray
    reachable: np.ndarray  # predicted: the goal check's verdict when on, else the matched test grasp's
    cost: np.ndarray  # J' (+inf when unreachable, or, estimate=nearest, the matched test grasp has no path cost)
    cost_sd: np.ndarray  # the path cost's uncertainty (estimate.py; nearest: the spread is unknown, NaN)
    match_cost: np.ndarray  # χ·φ1/φ1_max + ψ·φ2/π
    outside_region: np.ndarray
    beyond_tolerance: np.ndarray  # φ1 > tolerance (or φ2 > angle_tolerance)
    map_reachable: np.ndarray  # the matched test grasp's reachability (OR over repetitions)
    goal: np.ndarray  # the goal check of the grasp's own pose: ok | no_ik | goal_in_collision | unchecked

    @property
    def trusted(self) -> np.ndarray:
        return ~(self.outside_region | self.beyond_tolerance)


COLUMNS = ("quadrant", "new_rank", "detector_rank", "cost", "cost_sd", "reachable", "map_reachable", "goal", "trusted",
           "outside_region",
           "beyond_tolerance", "matched_grasp_id", "phi1", "phi2", "phi3", "phi4", "phi5", "match_cost",
           "dx", "dy", "dz", "vx", "vy", "vz")


@dataclass(frozen=True)
class Ranking:
    """The re-ranked list. ``order`` indexes the input grasps (new order: by quadrant, then new rank); the
    per-grasp arrays below are in that new order. Dropped grasps (``untrusted='drop'``) are in ``dropped``."""
    order: np.ndarray
    new_rank: np.ndarray  # 1 = try first, within its quadrant
    grasps: Grasps  # in the new order
    scores: Scores  # in the new order
    dropped: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def __len__(self) -> int:
        return len(self.order)

    def columns(self) -> dict:
        s, g = self.scores, self.grasps
        n = len(self.order)
        out = {"quadrant": (g.quadrant if g.quadrant is not None else np.full(n, "", object)),
               "new_rank": self.new_rank, "detector_rank": g.rank, "cost": s.cost, "cost_sd": s.cost_sd,
               "reachable": s.reachable,
               "map_reachable": s.map_reachable, "goal": s.goal,
               "trusted": s.trusted, "outside_region": s.outside_region, "beyond_tolerance": s.beyond_tolerance,
               "matched_grasp_id": s.grasp_id, "phi1": s.phi1, "phi2": s.phi2, "phi3": s.phi3, "phi4": s.phi4,
               "phi5": s.phi5, "match_cost": s.match_cost,
               "dx": g.d[:, 0], "dy": g.d[:, 1], "dz": g.d[:, 2], "vx": g.v[:, 0], "vy": g.v[:, 1], "vz": g.v[:, 2]}
        for k, v in g.extra.items():
            if k not in out:
                out[k] = v
        return out

    def to_table(self):
        import pyarrow as pa
        cols = self.columns()
        arrays = {}
        for k, v in cols.items():
            v = np.asarray(v)
            arrays[k] = pa.array(v.tolist() if v.dtype == object else v)
        return pa.table(arrays)

    def quadrant(self, q: str) -> "Ranking":
        """The re-ranked list of one quadrant."""
        sel = np.flatnonzero(self.grasps.quadrant == q) if self.grasps.quadrant is not None else np.arange(len(self))
        return Ranking(self.order[sel], self.new_rank[sel], self.grasps.subset(sel), _take(self.scores, sel))


def _take(s: Scores, idx) -> Scores:
    return Scores(**{f: getattr(s, f)[idx] for f in Scores.__dataclass_fields__})


def orientation_spacing(rmap: ReachabilityMap) -> float | None:
    """The map's orientation spacing [rad]: the largest angle from a test orientation to its nearest other
    orientation at the same point (None when points have a single orientation)."""
    Qp = rmap._pad_quat  # points × slots × 4 (NaN padding)
    if Qp.shape[1] < 2:
        return None
    ang = quat_angle(Qp[:, :, None, :], Qp[:, None, :, :])  # points × slots × slots
    k = np.arange(Qp.shape[1])
    ang[:, k, k] = np.inf
    ang = np.where(np.isnan(ang), np.inf, ang)
    nearest = ang.min(2)
    nearest = nearest[np.isfinite(nearest)]
    return float(nearest.max()) if len(nearest) else None


class Ranker:
    """Scores and re-ranks grasps against one map (see the module doc)::

        rmap = load_map("outputs/<id>/map.parquet")
        ranking = Ranker(rmap).rank(read_grasps("grasps.csv"))

    ``goal_checker``: a :class:`GoalCheck` to use (else built from the map's cell when ``goal_check`` asks for one).
    """

    def __init__(self, rmap: ReachabilityMap, settings: RankSettings | None = None, goal_checker=None, **kw):
        self.map = rmap
        s = settings or RankSettings()
        if kw:
            s = replace(s, **kw)
        w = rmap.weights
        s = replace(s, **{k: w[k] for k in ("alpha", "beta", "delta") if getattr(s, k) is None})
        if s.angle_tolerance == "auto":
            s = replace(s, angle_tolerance=orientation_spacing(rmap))
        self.settings = s
        if s.goal_check == "off":
            goal_checker = None
        elif goal_checker is None and (s.goal_check == "on" or "cell" in rmap.config):
            goal_checker = GoalCheck.for_map(rmap, s.checker)
        self.goal_check = goal_checker
        self.verdict = None  # the map's verdict on free goals in joint space (verdict.py), else the kernel's
        if goal_checker is not None and s.path_threshold > 0 and s.verdict == "joint" and JointVerdict.usable(rmap):
            self.verdict = JointVerdict(rmap, goal_checker, s.verdict_neighbours, s.path_threshold)
        self.kernel_verdict = goal_checker is not None and s.path_threshold > 0 and self.verdict is None
        self.estimator = None
        if s.estimate != "nearest" or self.kernel_verdict:
            from .estimate import CostEstimator
            h_pos = s.kernel_position or rmap.grid_spacing() or s.tolerance
            h_ang = s.kernel_angle or orientation_spacing(rmap) or math.pi / 6
            self.estimator = CostEstimator(rmap, h_pos, h_ang, s.neighbours, s.samples, s.branch_radius,
                                           start=getattr(goal_checker, "start", None))

    def score_poses(self, T) -> Scores:
        """Match and cost for (n, 4, 4) TCP poses, in input order."""
        T = np.asarray(T, float).reshape(-1, 4, 4)
        s = self.settings
        m = self.map.match(T[:, :3, 3], T[:, :3, :3], s.mode, s.chi, s.psi, s.phi1_norm, s.candidates)
        phi = self.map.phi[m.row]
        map_reach = self.map.reachable[m.row]
        match_cost = s.chi * m.phi1 / s.phi1_norm + s.psi * m.phi2 / math.pi
        J = match_cost + s.alpha * phi[:, 0] + s.beta * phi[:, 1] + s.delta * phi[:, 2]
        beyond = m.phi1 > s.tolerance
        if s.angle_tolerance is not None:
            beyond |= m.phi2 > s.angle_tolerance
        branches = bounds = None
        if self.goal_check is not None:  # (branch: the planner's first free goal is the branch its path ends in)
            goal, W, all_bounds, first = self.goal_check.check(T, planner_order=s.estimate == "branch")
            reach = goal == GOAL_OK
            if self.verdict is not None:  # the map's verdict where the goal is free; the path ends in that branch
                to = self.verdict(W, all_bounds, first)
                reach, first = reach & (to >= 0), np.where(to >= 0, to, first)
            branches, bounds = W[first[first >= 0]], np.r_[0, np.cumsum(first >= 0)]
        else:
            goal, reach = np.full(len(T), GOAL_UNCHECKED, object), map_reach
        e = None
        if self.estimator is not None:
            use = s.estimate == "branch"
            e = self.estimator(T[:, :3, 3], matrix_to_quat(T[:, :3, :3]), branches if use else None,
                               bounds if use else None, with_p_path=self.kernel_verdict)
            if self.kernel_verdict:  # the map's verdict where the goal is free, from the workspace neighbours
                reach = reach & ~(e.p_path < s.path_threshold)
        if s.estimate == "nearest":  # the thesis: the matched test grasp's cost, none when it is unreachable
            path, sd, has = J - match_cost, np.full(len(T), np.nan), map_reach
        else:
            path, sd, has = e.cost, e.sd, np.ones(len(T), bool)
        return Scores(grasp_id=m.grasp_id, row=m.row, phi1=m.phi1, phi2=m.phi2, phi3=phi[:, 0], phi4=phi[:, 1],
                      phi5=phi[:, 2], reachable=reach, cost=np.where(reach & has, match_cost + path, np.inf),
                      cost_sd=np.where(reach & has, sd, np.nan), match_cost=match_cost,
                      outside_region=~m.inside, beyond_tolerance=beyond, map_reachable=map_reach, goal=goal)

    def score(self, grasps: Grasps) -> Scores:
        return self.score_poses(grasps.poses(self.settings.x_ref))

    def rank(self, grasps: Grasps, by_quadrant: bool = True, scores: Scores | None = None) -> Ranking:
        """Re-rank: within each quadrant (if the grasps have quadrants and ``by_quadrant``), by
        (unreachable last, [untrusted after trusted, outside the region after inside], no map cost after a
        cost, cost J', detector rank, input order)."""
        n = len(grasps)
        sc = scores if scores is not None else self.score(grasps)
        untrusted = ~sc.trusted
        keep = np.ones(n, bool)
        if self.settings.untrusted == "drop":
            keep = ~untrusted
        demote = self.settings.untrusted == "demote"
        tier = (untrusted.astype(np.int64) + sc.outside_region) if demote else np.zeros(n, np.int64)
        if by_quadrant and grasps.quadrant is not None:
            qkey = np.array([QUADRANTS.index(q) for q in grasps.quadrant])
        else:
            qkey = np.zeros(n, np.int64)
        unreachable = ~sc.reachable
        nocost = ~np.isfinite(sc.cost)
        cost = np.where(nocost, 0.0, sc.cost)
        order = np.lexsort((np.arange(n), grasps.rank, cost, nocost, tier, unreachable, qkey))
        dropped = order[~keep[order]]
        order = order[keep[order]]
        qo = qkey[order]
        new_rank = np.ones(len(order), np.int64)
        if len(order):
            start = np.r_[0, np.flatnonzero(np.diff(qo)) + 1]
            new_rank = np.arange(len(order)) - np.repeat(start, np.diff(np.r_[start, len(order)])) + 1
        return Ranking(order=order, new_rank=new_rank, grasps=grasps.subset(order), scores=_take(sc, order),
                       dropped=dropped)


def rank(rmap: ReachabilityMap, grasps: Grasps, by_quadrant: bool = True, **settings) -> Ranking:
    """One-call re-ranking: ``rank(load_map(path), read_grasps(file), chi=0.5)``."""
    return Ranker(rmap, RankSettings(**settings)).rank(grasps, by_quadrant)


def write_ranking(ranking: Ranking, path) -> None:
    """Write the re-ranked list as CSV or Parquet (by the file extension); columns as :data:`COLUMNS` first."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    t = ranking.to_table()
    if ext in (".parquet", ".pq"):
        import pyarrow.parquet as pq
        write_atomic(path, lambda f: pq.write_table(t, f))
    elif ext == ".csv":
        def write_csv(f):
            w = csv.writer(f)
            w.writerow(t.column_names)
            cols = [t[c].to_pylist() for c in t.column_names]
            for row in zip(*cols):
                w.writerow(["" if x is None else x for x in row])  # floats as repr: inf, nan round-trip
        write_atomic(path, write_csv, text=True)
    else:
        raise BinpickError(f"out: {path!r}: unknown file type {ext!r}; give a .csv or .parquet file")
