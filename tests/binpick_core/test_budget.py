"""The work budget (``planning.budget: checks``): where it stops a solve, its wall-clock safety net, and that a busy
machine changes no attempt."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from binpick_core.planning.planner import PLANNERS, PathPlanner, PlanSettings, check_budget
from sweep_helpers import cpu_hogs

# one LBKPIECE1 motion check is at most this many states (the space's extent over the validation resolution)
MAX_STATES_PER_ITERATION = 600


def _attempts(pp, grasps, ids, planner):
    return [pp.plan(grasps.pose(g), planner, "length", seed=g) for g in ids]


def _equal(a, b) -> bool:
    """Every field of two attempts but the measured times."""
    for f in fields(a):
        if f.name in ("planning_time", "simplify_time"):
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if x is None or y is None or not np.array_equal(x, y):
                return False
        elif x != y and not (x != x and y != y):  # NaN == NaN
            return False
    return True


@pytest.fixture(scope="module")
def hard(cell, grasps, reachable):
    """(grasp, checks its unbudgeted LBKPIECE1 solve needs) for reachable grasps whose solve needs > 2000 checks."""
    pp = PathPlanner(cell, PlanSettings(checker="exact", simplify=False, repair_check_mm=0.0))
    out = [(g, a.n_checks) for g, a in zip(reachable, _attempts(pp, grasps, reachable, "LBKPIECE1"))
           if a.outcome == "success" and a.n_checks > 2000]
    assert out, "no reachable grasp needs a long LBKPIECE1 solve"
    return out


def test_the_default_budget_is_time_limit_times_the_reference_pace():
    s = PlanSettings(time_limit=5.0)
    assert check_budget("LBKPIECE1", s) == 5 * PLANNERS["LBKPIECE1"].check_rate
    assert check_budget("RRTConnect", PlanSettings(time_limit=2.0)) == 2 * PLANNERS["RRTConnect"].check_rate
    assert check_budget("RRTConnect", PlanSettings(max_checks=1234)) == 1234


@pytest.mark.parametrize("budget", [100, 1000])
def test_the_budget_stops_the_solve_after_its_count(cell, grasps, hard, budget):
    """A solve that needs more checks than the budget ends not_found, within one planner iteration of the count."""
    pp = PathPlanner(cell, PlanSettings(checker="exact", simplify=False, repair_check_mm=0.0, max_checks=budget))
    for g, needed in hard:
        a = pp.plan(grasps.pose(g), "LBKPIECE1", "length", seed=g)
        if needed > budget + MAX_STATES_PER_ITERATION:
            assert a.outcome == "not_found" and not a.wall_capped
            assert budget <= a.n_checks <= budget + MAX_STATES_PER_ITERATION, (g, a.n_checks)


def test_a_budget_above_the_need_changes_nothing(cell, grasps, reachable):
    """Under a budget it never reaches, every attempt equals the wall-clock one of the same seed."""
    by_time = PathPlanner(cell, PlanSettings(budget="time", keep_path=True))
    by_checks = PathPlanner(cell, PlanSettings(budget="checks", keep_path=True))
    for planner in ("RRTConnect", "LBKPIECE1"):
        for a, b in zip(_attempts(by_time, grasps, reachable, planner), _attempts(by_checks, grasps, reachable,
                                                                                   planner)):
            assert _equal(a, b) and not b.wall_capped


def test_the_wall_clock_safety_net_is_reported(cell, grasps, hard):
    """When the safety net, not the budget, ends a solve the attempt says so."""
    pp = PathPlanner(cell, PlanSettings(checker="exact", max_checks=10 ** 9, time_limit=0.001, wall_cap=2.0))
    g, needed = max(hard, key=lambda h: h[1])
    a = pp.plan(grasps.pose(g), "LBKPIECE1", "length", seed=g)
    assert a.wall_capped and a.outcome == "not_found" and a.n_checks < needed


@pytest.mark.slow
def test_a_busy_machine_changes_no_attempt(cell, grasps, reachable):
    """The same attempts planned again with a busy loop on every core beside them: identical, field by field."""
    pp = PathPlanner(cell, PlanSettings(keep_path=True))
    quiet = {p: _attempts(pp, grasps, reachable, p) for p in ("RRTConnect", "LBKPIECE1", "SBL")}
    with cpu_hogs():
        busy = {p: _attempts(pp, grasps, reachable, p) for p in quiet}
    for p in quiet:
        assert all(_equal(a, b) for a, b in zip(quiet[p], busy[p])), p
