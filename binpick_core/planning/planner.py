"""Plan to a grasp pose from a scan configuration with OMPL, with the thesis's outcomes (§7.3.5.1).

One :class:`PathPlanner` per worker process: the state space, the validity checker (our exact checker) and
the IK solver are built once; each attempt gets a fresh SimpleSetup + planner created right after
``RNG.setSeed(seed)``, so an attempt is replayed exactly from its seed.

Outcomes: ``success``, ``no_ik`` (no IK branch inside the joint limits), ``goal_in_collision`` (branches
exist, all collide), ``not_found`` (no exact solution within the budget), ``path_invalid`` (the returned
path fails its check, even after the repair) and ``error`` (with the message).

What ends a solve (``budget``): ``checks`` (default) stops OMPL after a number of state-validity checks, counted
where the checks happen, so an attempt's outcome is a function of its seed alone, on any machine and under any
load; the number is the work the thesis's wall-clock limit allowed on the reference machine (the planner's
``PlannerSpec.check_rate`` × ``time_limit``, docs/determinism.md). The repair's re-plan has the same budget; the simplifier converges by itself.
Wall-clock safety nets (``wall_cap`` × ``time_limit`` per solve, ``simplify_time_cap`` per simplification) stop
work that would never end; an attempt one stopped is flagged ``wall_capped`` and counted in the sweep's summary,
never silently decisive. ``time``: OMPL's own wall-clock limit, the thesis's (outcomes vary with the machine's
load).

The check of a returned path (``certify``, default): every segment is certified continuously by conservative
advancement (:mod:`binpick_core.collision.path_certificate`: no configuration on the path penetrates any checked pair by more than
0.01 mm, and every configuration it evaluated is exactly free), which also gives the path's continuous minimum
clearance. ``certify=false``: the older dense re-check (states ``dense_check_mm`` apart) and the clearance at the
waypoints.
"""

from __future__ import annotations

import atexit
import gc
import time
import weakref
from dataclasses import dataclass, field
from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from .. import BinpickError
from ..collision.compiled_check import compiled_check
from ..collision.joint_space import CONTINUOUS, JointSpace
from ..collision.path_certificate import PathCertifier
from ..collision.exact_filter import (CHECKERS, FilteredChecker, make_checker,  # planning.checker
                           motion_validator)
from .ik import IKSolver
from ..collision.sweep_bounds import first_collision, joint_sweep_radii, min_clearance
from .metrics import execution_time, moveit_waypoint_count, path_length
from .objectives import OBJECTIVES, make_objective
from ..typed import Bool, Float, Int, section

OUTCOMES = ("success", "no_ik", "goal_in_collision", "not_found", "path_invalid", "error")


def _og():
    from ompl import geometric as og
    return og


@dataclass(frozen=True)
class PlannerSpec:
    """What binpick knows of one planner (``planner=<name>``), in one place."""
    factory: object = None  # ``si -> planner``; None: the IK-only map (no planner)
    projection: bool = False  # takes the cell's projection joints (``robot.projection``): KPIECE family, SBL
    last_valid: bool = False  # calls checkMotion(s1, s2, lastValid) (see below)
    unsupported: str | None = None  # why it is refused, if it is
    check_rate: int = 24_000  # reference pace [checks per CPU second of solve] (see below)


def _plain(name):
    return lambda si: getattr(_og(), name)(si)


def _sbl(si):  # ours: not in the bindings
    from .sbl import SBL
    return SBL(si)


# PRM/PRM* grow their roadmap in a second C++ thread. With our Python validity checker they never return from
# solve() on this cell (observed: no answer 60 s after a 2 s time limit; a 2-D toy problem does return), most
# likely the two threads contending for the GIL. Refuse them with that reason instead of hanging a sweep.
_PRM_WHY = ("hangs in solve() with a Python validity checker in the ompl 2.0.1 bindings (it grows its roadmap in a "
            "second C++ thread); use another planner")
# last_valid: the ompl 2.0.1 bindings forward checkMotion(s1, s2, lastValid) to a Python validator's two-argument
# checkMotion and never fill lastValid, which changes these planners (docs/performance.md): they plan on OMPL's
# own motion validator.
# check_rate: measured with the default checker on the thesis cell on a 2-core machine of the project's kind
# (benchmarks/bench_budget.py, docs/determinism.md). Under ``budget: checks`` a solve may make ``time_limit`` ×
# this many checks: the work the wall-clock limit allowed there. Unmeasured planners get the field's default.
IK_ONLY = "IK"  # pseudo-planner: the thesis's IK map (Alg. 2); success iff a collision-free IK branch exists
PLANNERS = {
    "RRTConnect": PlannerSpec(_plain("RRTConnect"), check_rate=26_000),
    "RRT": PlannerSpec(_plain("RRT")),
    "RRTstar": PlannerSpec(_plain("RRTstar")),
    "InformedRRTstar": PlannerSpec(_plain("InformedRRTstar")),
    "BITstar": PlannerSpec(_plain("BITstar")),
    "FMT": PlannerSpec(_plain("FMT")),
    "KPIECE1": PlannerSpec(_plain("KPIECE1"), projection=True, last_valid=True),
    "BKPIECE1": PlannerSpec(_plain("BKPIECE1"), projection=True, last_valid=True),
    "LBKPIECE1": PlannerSpec(_plain("LBKPIECE1"), projection=True, last_valid=True, check_rate=24_000),
    "SBL": PlannerSpec(_sbl, projection=True, check_rate=22_000),
    "PRM": PlannerSpec(_plain("PRM"), unsupported=_PRM_WHY),
    "PRMstar": PlannerSpec(_plain("PRMstar"), unsupported=_PRM_WHY),
    IK_ONLY: PlannerSpec(),
}
BUDGETS = ("checks", "time")


def check_budget(planner: str, settings: "PlanSettings") -> int:
    """State-validity checks one solve of ``planner`` may make under ``budget: checks``."""
    if settings.max_checks > 0:
        return settings.max_checks
    return max(1, round(PLANNERS[planner].check_rate * settings.time_limit))


def budget_label(settings: "PlanSettings", planners) -> str:
    """What ended a solve, in one line for the report and the console."""
    if settings.budget == "time":
        return (f"time: OMPL's wall clock, {settings.time_limit:g} s per solve (the thesis's; outcomes vary with "
                f"the machine's load)")
    per = ", ".join(f"{p} {check_budget(p, settings)}" for p in planners if p != IK_ONLY)
    return (f"checks: {per} state-validity checks per solve ("
            + (f"planning.max_checks" if settings.max_checks else f"{settings.time_limit:g} s x reference pace")
            + "; the same on any machine)")


def check_planner(name: str) -> None:
    if name not in PLANNERS:
        usable = sorted(n for n, p in PLANNERS.items() if p.factory and not p.unsupported)
        raise BinpickError(f"planner: unknown planner {name!r}; choose one of "
                           f"{usable + [IK_ONLY]} ({IK_ONLY}: the IK-only map)")
    if PLANNERS[name].unsupported:
        raise BinpickError(f"planner: {name} is not usable here: it {PLANNERS[name].unsupported}")


def check_objective(name: str) -> None:
    if name not in OBJECTIVES:
        raise BinpickError(f"objective: unknown objective {name!r}; choose one of {sorted(OBJECTIVES)}")


# s: the longest time limit accepted (a day per attempt). OMPL turns a limit into a deadline of int64 nanoseconds
# from now, which overflows past ~9.2e9 s: solve() then returns at once, and the map is silently wrong.
MAX_TIME_LIMIT = 86400.0


Seconds = Annotated[Float, Field(gt=0, le=MAX_TIME_LIMIT)]
Millimetres = Annotated[Float, Field(ge=0)]


@section(path="planning")
class PlanSettings:
    """How one attempt is planned and its path checked (``planning:`` in the config). These defaults are the
    config's: ``tasks/config.py`` registers them as Hydra's ``planning`` node, so ``--cfg job`` shows them and
    ``planning.<field>=...`` overrides them; there ``time_limit`` and ``keep_path`` are the interpolations
    ``${sweep.time_limit}`` and ``${store_waypoints}`` (set them there)."""
    time_limit: Seconds = Field(5.0, description="planning budget per solve [s] (the thesis's 5 s): OMPL's wall "
                                                 "clock under budget=time, the reference machine's seconds of "
                                                 "work under budget=checks")
    budget: Literal[BUDGETS] = Field(
        "checks", description="what ends a solve: ``checks`` (a work budget of state-validity checks, time_limit "
                              "× the planner's reference pace: the same seed gives the same outcome on any "
                              "machine and under any load) or ``time`` (OMPL's wall clock, the thesis's; "
                              "outcomes vary with load)")
    max_checks: Int = Field(0, ge=0, description="budget=checks: state-validity checks per solve; 0: time_limit "
                                                 "× the planner's reference pace (``PlannerSpec.check_rate``)")
    wall_cap: Annotated[Float, Field(gt=1)] = Field(
        10.0, description="budget=checks: a wall-clock safety net at this many × time_limit per solve "
                          "(simplify_time_cap per simplification, which converges by itself); an attempt it "
                          "stops is flagged ``wall_capped`` and counted in the sweep's summary")
    resolution: Annotated[Float, Field(gt=0)] = Field(0.03, description="longest joint-space segment of OMPL's "
                                                                       "discrete motion validation [rad]")
    motion_check_mm: Millimetres = Field(0.0, description="> 0: swept-distance motion validation instead of "
                                                          "``resolution`` (no robot point moves more than this "
                                                          "between checks; slower) [mm]")
    certify: Bool = Field(True, description="certify every returned path continuously "
                                            "(``binpick_core.collision.path_certificate``, docs/certification.md) "
                                            "instead of the dense re-check")
    dense_check_mm: Annotated[Float, Field(gt=0)] = Field(5.0, description="(certify=false) dense re-check of "
                                                                          "every returned path: max robot point "
                                                                          "motion between two checks [mm]")
    repair_check_mm: Millimetres = Field(5.0, description="> 0: a path failing its check is re-simplified, then "
                                                          "if need be re-planned (same seed), with swept-distance "
                                                          "motion checks at this spacing (certified motions when "
                                                          "certify is on); 0: report path_invalid at once, as the "
                                                          "thesis did [mm]")
    simplify: Bool = Field(True, description="simplify with OMPL's PathSimplifier as MoveIt does, to convergence "
                                             "(not to a deadline) so that a seed replays exactly")
    simplify_time_cap: Seconds = Field(30.0, description="guard against pathological simplifications only [s]")
    continuous: Literal[CONTINUOUS] = Field(
        "so2", description="how a continuous joint is planned: ``so2`` (OMPL's SO2 state space: a path may turn "
                           "through ±π the short way; its stored waypoints are unwrapped) or ``bounds`` (a "
                           "coordinate bounded to [-π, π]; a path never turns through ±π); "
                           "binpick_core/collision/joint_space.py, measured in docs/bring-your-own-cell.md")
    min_waypoints: Int = Field(10, ge=2, description="MoveIt's minimum_waypoint_count of the interpolated path")
    path_clearance: Bool = Field(True, description="record the path's minimum robot-to-environment clearance "
                                                   "(exact meshes)")
    keep_path: Bool = Field(False, description="return the waypoints")
    # ---- the collision checker (see docs/performance.md for the measured speeds) ----
    checker: Literal[tuple(CHECKERS)] = Field(
        "filtered", description="``exact`` (coal) or ``filtered``: the exact filter in front of coal "
                                "(``binpick_core/collision/exact_filter.py``), same verdicts; compiled with numba "
                                "on first use")
    per_motion: Bool = Field(True, description="with checker=filtered: one validator call per motion (OMPL's "
                                               "states, same verdicts) except for planners that use lastValid "
                                               "(KPIECE family: OMPL's validator); no effect with checker=exact or "
                                               "the compiled state check (OMPL's validator for every planner)")


@dataclass
class Attempt:
    outcome: str
    seed: int
    n_branches: int = 0
    n_valid_branches: int = 0
    planning_time: float = float("nan")  # s, as OMPL measured it
    simplify_time: float = float("nan")
    path_length: float = float("nan")  # rad
    waypoints: int = 0
    execution_time: float = float("nan")  # s
    min_clearance: float = float("nan")  # m
    goal: np.ndarray | None = None  # joint configuration the path ends in
    path: np.ndarray | None = None  # waypoints (n × nq) when kept
    repaired: bool = False  # the first path failed the re-check; re-simplifying (or else re-planning) with the
    #                         finer motion checks gave one that passes
    message: str = ""
    n_checks: int = 0  # state-validity checks OMPL asked for (planning + simplification): a deterministic effort
    wall_capped: bool = False  # budget=checks: the wall-clock safety net, not the budget, ended a solve
    collision_at: np.ndarray | None = field(default=None, repr=False)


def _ompl_seed(seed: int) -> int:
    """OMPL seeds must be positive 32-bit."""
    return int(seed) % 2147483646 + 1


_LIVE_PLANNERS: "weakref.WeakSet[PathPlanner]" = weakref.WeakSet()


@atexit.register
def _release_planners() -> None:
    """OMPL's SpaceInformation holds our Python validators from C++, and they reach it back through the planner: a
    cycle Python's collector cannot see, which nanobind reports as ~130 lines of leaks when the interpreter ends.
    Dropping the live planners' references first lets every OMPL object be freed in order."""
    for pp in list(_LIVE_PLANNERS):
        pp.__dict__.clear()
    gc.collect()


class PathPlanner:
    """Everything one worker needs to plan; not thread-safe (one per process/thread)."""

    def __init__(self, cell, settings: PlanSettings | None = None):
        _LIVE_PLANNERS.add(self)
        from ompl import base as ob
        from ompl import util as ou
        ou.setLogLevel(ou.LogLevel.LOG_NONE)
        self._ob, self._ou = ob, ou
        self.cell = cell
        self.settings = settings or PlanSettings()
        self.checker = make_checker(cell, self.settings.checker)
        # OMPL checks states through the filter's kernel with no Python per state (None: the Python checker)
        self.joints = JointSpace(cell, self.settings.continuous)  # OMPL's space, q in and out of its states
        self.compiled = compiled_check(self.checker, self.joints)
        self._validity = {}  # id(si) -> its Python checker (the clearance objective's)
        self._calls0 = 0  # compiled.calls when the current attempt started
        self.ik = IKSolver(cell, self.checker)
        self.radii = joint_sweep_radii(cell)
        self.vmax = cell.velocity_limits  # per joint, from the URDF/cell (robot.limits)
        self.amax = cell.acceleration_limits
        self.space, self.nq = self.joints.space, cell.nq
        st = self.settings
        from .validators import CheckCount
        self.count = CheckCount()  # the current attempt's checks made through Python (the validators count here)
        self.certifier = PathCertifier(self.checker)
        self._certified = None  # the repair's certified motion validator (refute_motions)
        self._certificate = None  # of the last path checked
        self.si = self._space_information(st.resolution, st.motion_check_mm)
        self.si_motion = (self._space_information(st.resolution, 0.0, per_motion=True)  # planning.per_motion
                          if st.per_motion and st.motion_check_mm == 0 and isinstance(self.checker, FilteredChecker)
                          and self.compiled is None
                          else self.si)  # (without tables, filtered is the exact checker; compiled: OMPL's validator)
        self.si_repair = (self._space_information(st.resolution, st.repair_check_mm, certified=st.certify)
                          if st.repair_check_mm > 0 else None)

    def _space_information(self, resolution: float, swept_mm: float, per_motion: bool = False,
                           certified: bool = False):
        """SpaceInformation with our exact validity checker, and OMPL's discrete motion validation at
        ``resolution`` rad, or (``swept_mm`` > 0) motion validation with a Cartesian spacing, or (``certified``)
        motions certified continuously as the returned paths are, or (``per_motion``) one validator call per
        motion through the exact filter."""
        from .validators import CertifiedMotionValidator, SweptMotionValidator, Validity
        checker, joints, count = self.checker, self.joints, self.count
        si = self._ob.SpaceInformation(self.space)

        validity = Validity(si, checker, joints, count)
        if self.compiled is not None:
            self.compiled.install(si)  # (then OMPL's DiscreteMotionValidator is faster than any Python one)
        else:
            si.setStateValidityChecker(validity)
        self._validity[id(si)] = validity
        self.joints.set_resolution(si, resolution)
        keep = [validity]  # the C++ side does not own Python objects: keep them alive with si
        if certified:
            keep.append(CertifiedMotionValidator(si, checker, joints, count, self.certifier))
            self._certified = keep[-1]
            si.setMotionValidator(keep[-1])
        elif swept_mm > 0:
            keep.append(SweptMotionValidator(si, checker, joints, count, self.radii, swept_mm))
            si.setMotionValidator(keep[-1])
        elif per_motion:  # (set before the first setup: a second setup draws new random projections)
            keep.append(motion_validator(si, checker, count=self._count_checks, motion=joints.motion))
            si.setMotionValidator(keep[-1])
        si.setup()
        self._keep = getattr(self, "_keep", []) + keep
        return si

    def save_caches(self) -> None:
        """Write what this process learned that later runs reuse: the exact filter's newly proven grid cells."""
        if isinstance(self.checker, FilteredChecker):
            self.checker.save_tables()

    def objective(self, name: str, si):
        """The optimization objective ``name`` on ``si`` (one of this planner's), with its Python checker: under
        the compiled check ``si.getStateValidityChecker()`` is OMPL's wrapper, whose clearance is 0."""
        return make_objective(name, si, self._validity[id(si)])

    def _count_checks(self, n: int) -> None:
        self.count.n += n

    @property
    def refute_motions(self) -> bool:
        """The repair's discrete check before a certificate (off: benchmarks/bench_repair.py)."""
        return self._certified is None or self._certified.refute

    @refute_motions.setter
    def refute_motions(self, on: bool) -> None:
        if self._certified is not None:
            self._certified.refute = on

    def _waypoints(self, path) -> np.ndarray:
        """MoveIt-style interpolation of a solution path, as an (n × nq) array (continuous joints unwrapped:
        :mod:`binpick_core.collision.joint_space`)."""
        path.interpolate(moveit_waypoint_count(path.length(), self.space.getMaximumExtent(),
                                               self.settings.min_waypoints))
        return self.joints.unwrap([self.joints.read(path.getState(i)) for i in range(path.getStateCount())])

    def _state(self, q):
        s = self.si.allocState()
        self.joints.write(s, q)
        return s

    def plan(self, T_tcp, planner: str = "RRTConnect", objective: str = "length", seed: int = 1,
             start=None) -> Attempt:
        """Plan from ``start`` (default: the first scan configuration) to a TCP pose in the base frame."""
        check_planner(planner)  # bad names are bad input for every pose, not only the reachable ones
        check_objective(objective)
        start = self.cell.scan() if start is None else np.asarray(start, float)
        try:
            ik = self.ik.solve(T_tcp, ref=start)
        except BinpickError:
            raise
        except Exception as e:  # a solver failure is an outcome, not a crash of the sweep
            return Attempt("error", seed, message=f"IK: {e}")
        if ik.outcome or planner == IK_ONLY:
            return Attempt(ik.outcome or "success", seed, len(ik.branches), len(ik.valid),
                           goal=ik.valid[0].copy() if ik.valid else None)
        a = self.plan_to_configurations(ik.valid, planner, objective, seed, start)
        a.n_branches = len(ik.branches)
        return a

    def _solve(self, si, goals, planner, objective, seed, start, att):
        """One seeded OMPL solve + simplification on ``si``: (interpolated waypoints, first colliding state
        of the dense re-check or None), or None when no exact solution was found. Adds the planner's and the
        simplifier's times to ``att``."""
        og, ob, st = _og(), self._ob, self.settings
        self._ou.RNG.setSeed(_ompl_seed(seed))
        ss = og.SimpleSetup(si)
        s0 = self._state(start)
        ss.setStartState(s0)
        goal = ob.GoalStates(si)
        goal_states = [self._state(q) for q in goals]
        for g in goal_states:
            goal.addState(g)
        ss.setGoal(goal)
        obj = self.objective(objective, si)
        ss.setOptimizationObjective(obj)
        spec = PLANNERS[planner]
        p = spec.factory(si)
        if spec.projection:  # the cell's projection joints
            self._projection = self.joints.projection(self.cell.projection)
            p.setProjectionEvaluator(self._projection)  # (kept until the next attempt: a Python one has no owner)
        ss.setPlanner(p)
        if st.budget == "time":
            ss.solve(float(st.time_limit))
        else:
            ss.solve(self._termination(att, check_budget(planner, st), st.wall_cap * st.time_limit))
        att.planning_time = np.nansum([att.planning_time, ss.getLastPlanComputationTime()])
        if not ss.haveExactSolutionPath():
            return None
        raw = og.PathGeometric(ss.getSolutionPath())
        if st.simplify:
            # MoveIt simplifies within the time left of the planning budget, which makes the result depend on
            # machine load. OMPL's simplifier stops by itself once no step improves the path, so we let it
            # converge (bounded by a generous cap): the same seed then gives the same path anywhere.
            self._simplify(ss.simplifySolution, att)
            att.simplify_time = np.nansum([att.simplify_time, ss.getLastSimplificationTime()])
        Q = self._waypoints(ss.getSolutionPath())
        hit = self._path_check(Q)
        if hit is not None and st.simplify and self.si_repair is not None and si is not self.si_repair:
            # Shortcuts validated at the coarse resolution clip thin walls most often: first redo only the
            # simplification of the raw solution, with the finer motion checks.
            self._simplify(lambda cap: og.PathSimplifier(self.si_repair, goal, obj).simplify(raw, cap), att)
            Q2 = self._waypoints(raw)
            if self._path_check(Q2) is None:
                att.repaired = True
                return Q2, None
        return Q, hit

    def _termination(self, att, checks: int, wall_s: float):
        """OMPL stops once ``att`` has made ``checks`` more state-validity checks; a wall-clock safety net at
        ``wall_s`` flags the attempt (``wall_capped``) if it is what fires. Evaluated by the planner between its
        iterations, on its own thread: no timer thread, so the stopping point is a function of the seed."""
        count = self.checks_so_far  # the Python counters and the compiled check's C counter
        limit, deadline = count() + checks, time.monotonic() + wall_s

        def done() -> bool:
            if count() >= limit:
                return True
            if time.monotonic() > deadline:  # the safety net only: reported, see the module doc
                att.wall_capped = True
                return True
            return False
        return self._ob.PlannerTerminationCondition(done)

    def _simplify(self, simplify, att) -> None:
        """Run ``simplify(limit)`` to convergence: OMPL's simplifier stops by itself once no step improves the
        path, so its only limit is a wall-clock guard against pathological cases. Under budget=checks a
        simplification the guard stopped flags the attempt (the solve's termination condition, evaluated at
        every simplifier step, cost 1.4x per RRTConnect attempt for a limit never reached: bench_budget.py)."""
        t0 = time.monotonic()
        simplify(float(self.settings.simplify_time_cap))
        if self.settings.budget == "checks" and time.monotonic() - t0 >= self.settings.simplify_time_cap:
            att.wall_capped = True

    def _path_check(self, Q):
        """The check of a returned path (module doc): a colliding state, or None. The certificate (with the
        continuous clearance) is kept for the attempt's record."""
        st = self.settings
        if not st.certify:
            self._certificate = None
            return first_collision(Q, self.checker, self.radii, st.dense_check_mm / 1000.0)
        self._certificate = self.certifier.certify(Q, clearance=st.path_clearance)
        return self._certificate.collision_at

    def plan_to_configurations(self, goals, planner: str, objective: str, seed: int, start) -> Attempt:
        """:meth:`_plan_to_configurations`, with the compiled check's calls counted in ``n_checks``."""
        self._calls0 = self.compiled.calls if self.compiled is not None else 0
        self.checker.new_attempt()
        att = self._plan_to_configurations(goals, planner, objective, seed, start)
        att.n_checks = self.checks_so_far()
        return att

    def checks_so_far(self) -> int:
        """State-validity checks of the current attempt so far (``n_checks``); cheap, readable while OMPL plans."""
        return self.count.n + (self.compiled.calls - self._calls0 if self.compiled is not None else 0)

    def _plan_to_configurations(self, goals, planner: str, objective: str, seed: int, start) -> Attempt:
        """Plan with the fast motion validation. If the path check (certificate or dense re-check) finds a
        collision (a thin wall clipped between two checked states) and ``repair_check_mm`` > 0: re-simplify the
        raw solution with the finer motion checks (certified motions when ``certify``), and if that is not
        enough, plan once more (same seed) with them. Times add up; the attempt is marked ``repaired``. What
        still fails the check is the thesis's ``path_invalid``."""
        check_planner(planner)
        check_objective(objective)
        st = self.settings
        att = Attempt("error", seed, len(goals), len(goals))
        self.count.n = 0
        try:
            si = self.si if PLANNERS[planner].last_valid else self.si_motion
            found = self._solve(si, goals, planner, objective, seed, start, att)
            if found is None:
                att.outcome = "not_found"
                return att
            Q, hit = found
            if hit is not None and self.si_repair is not None:  # the raw solution itself clipped: plan again
                again = self._solve(self.si_repair, goals, planner, objective, seed, start, att)
                if again is not None and again[1] is None:
                    (Q, hit), att.repaired = again, True
        except BinpickError:
            raise
        except Exception as e:
            att.outcome, att.message = "error", f"{type(e).__name__}: {e}"
            return att
        att.goal = self.joints.wrapped(Q[-1])
        att.waypoints = len(Q)
        att.path_length = path_length(Q)
        att.execution_time = execution_time(Q, self.vmax, self.amax)
        if st.keep_path:
            att.path = Q
        if hit is not None:
            att.outcome, att.collision_at = "path_invalid", hit
            # (a certified contact at distance 0 is not a collision for the boolean check: name its pair)
            pairs = self.checker.colliding_pairs(hit) or ([self._certificate.pair] if st.certify else [])
            att.message = ("certificate: " if st.certify else "dense re-check: ") + ", ".join(
                f"{a}-{b}" for a, b in pairs)
            return att
        if st.path_clearance:  # the certificate's is continuous (it checked this Q last), else at the waypoints
            att.min_clearance = (self._certificate.min_clearance if st.certify else min_clearance(Q, self.checker))
        att.outcome = "success"
        return att
