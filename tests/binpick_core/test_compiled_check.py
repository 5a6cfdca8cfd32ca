"""The compiled state check (binpick_core/collision/compiled_check.py): active on this machine, the Python
checker's verdicts and plans attempt by attempt, a Python exception in coal's finish surfacing from ``solve``,
and every guard failing over to the Python checker with one warning line."""

from __future__ import annotations

import numpy as np
import pytest

from binpick_core.collision import compiled_check as cc
from binpick_core.collision.exact_filter import FilteredChecker
from binpick_core.planning import planner as planning
from binpick_core.planning.planner import PathPlanner, PlanSettings
from binpick_core.reachability.grasps import make_grasp_set

SETTINGS = dict(time_limit=5.0, keep_path=True)
# (planner, objective, grasp): attempts that find a path well inside the time limit (a timed-out attempt's
# n_checks depends on the speed), over OMPL's validator (LBKPIECE1), the former per-motion one (RRTConnect) and
# our Python planner (SBL), with the clearance objective (its checker is the Python one)
ATTEMPTS = [("RRTConnect", "length", 3000), ("RRTConnect", "clearance", 5000), ("LBKPIECE1", "length", 5000),
            ("LBKPIECE1", "clearance", 3500), ("SBL", "work", 6750), ("SBL", "statecost", 4000)]
REACHABLE = 3000


@pytest.fixture(scope="module")
def tables(cell, tmp_path_factory):
    """A default cache holding the cell's certificate tables (none proven), so ``filtered`` is the filter."""
    cache = tmp_path_factory.mktemp("certs")
    c = FilteredChecker(cell, cache_dir=cache).certs
    c._unsaved = 1
    c.save()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("BINPICK_CACHE", str(cache))
        yield cache


@pytest.fixture(scope="module")
def compiled(cell, tables):
    return PathPlanner(cell, PlanSettings(**SETTINGS))


@pytest.fixture(scope="module")
def python(cell, tables):
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(planning, "compiled_check", lambda *_: None)
        return PathPlanner(cell, PlanSettings(**SETTINGS))


@pytest.fixture(scope="module")
def grasps(cell):
    return make_grasp_set({"type": "bin", "counts": [14, 20]}, cell.spec)


def _record(a):
    return (a.outcome, a.waypoints, a.n_checks, a.repaired, np.nan_to_num(a.min_clearance, nan=-1.0).item(),
            None if a.path is None else a.path.tobytes())


def test_compiled_check_is_active_here(compiled, cell):
    """On this machine (the CI's) OMPL checks states through the compiled check: a changed ompl wheel, nanobind
    or toolchain that trips a guard fails here instead of planning at the Python checker's speed."""
    from binpick_core.collision import _ompl_state_check  # noqa: F401  built by `pip install -e .`
    assert isinstance(compiled.checker, FilteredChecker)
    assert compiled.compiled is not None
    assert compiled.si_motion is compiled.si  # OMPL's DiscreteMotionValidator for every planner
    rng = np.random.default_rng(3)
    s, verdicts = compiled.si.allocState(), []
    for q in rng.uniform(cell.lower, cell.upper, (300, cell.nq)):
        s[0:cell.nq] = q.tolist()
        before = compiled.compiled.calls
        verdicts.append(compiled.si.isValid(s))
        assert compiled.compiled.calls == before + 1  # the C counter (n_checks, a work budget) counts each check
        assert verdicts[-1] == (not compiled.checker.in_collision(q))
    assert 0.1 < np.mean(verdicts) < 0.9


@pytest.mark.slow
def test_same_attempts_as_the_python_checker(compiled, python, grasps):
    """Attempt by attempt: the same outcome, path, waypoints, n_checks (weights.phi4: checks), repair and
    continuous clearance with the compiled check (OMPL's validator everywhere) as with the Python checker (the
    per-motion validator, OMPL's for the KPIECE family)."""
    assert python.compiled is None and python.si_motion is not python.si
    found = 0
    for planner, objective, g in ATTEMPTS:
        a = python.plan(grasps.pose(g), planner, objective, seed=g)
        b = compiled.plan(grasps.pose(g), planner, objective, seed=g)
        assert _record(a) == _record(b), (planner, objective, g)
        found += a.outcome == "success"
        assert a.n_checks > 100
    assert found == len(ATTEMPTS)


def test_a_python_error_in_the_finish_surfaces(compiled, cell, grasps, monkeypatch):
    """An exception raised by coal's finish (Python, called from the C++ functor) surfaces from OMPL's call,
    and an attempt records it as its error, as with the Python checker."""
    def broken(q, nf, nu):
        raise ValueError("boom")
    goal = compiled.plan(grasps.pose(REACHABLE), "IK").goal  # (IK checks through the Python finish too)
    monkeypatch.setattr(compiled.checker, "_finish", broken)
    s = compiled.si.allocState()
    rng = np.random.default_rng(0)
    for q in rng.uniform(cell.lower, cell.upper, (200, cell.nq)):  # a state that needs coal
        nf, nu = compiled.checker.flag(q)
        if nf:
            break
    s[0:cell.nq] = q.tolist()
    with pytest.raises(ValueError, match="boom"):
        compiled.si.isValid(s)
    a = compiled.plan_to_configurations([goal], "RRTConnect", "length", REACHABLE, cell.scan())
    assert a.outcome == "error" and a.message == "ValueError: boom"


@pytest.mark.parametrize("guard, fails", [
    ("SETTER", "does not export"),
    ("VALUES_OFFSET", "state layout"),
    ("OMPL_VERSION", "the guards know the ABI of"),
    ("extension", "extension not built"),
])
def test_a_failed_guard_plans_with_the_python_checker(cell, tables, compiled, grasps, guard, fails, monkeypatch,
                                                      capfd):
    """Each guard failing: the Python checker (the per-motion validator), the same plan, one warning line
    saying why and what it costs."""
    import sys
    if guard == "extension":
        import binpick_core.collision
        monkeypatch.setitem(sys.modules, "binpick_core.collision._ompl_state_check", None)
        monkeypatch.delattr(binpick_core.collision, "_ompl_state_check", raising=False)
    else:
        monkeypatch.setattr(cc, guard, {"SETTER": "_ZN4ompl4base5NoSuchEv", "VALUES_OFFSET": 16,
                                        "OMPL_VERSION": "1.6.0"}[guard])
    monkeypatch.setattr(cc, "_warned", False)
    capfd.readouterr()
    pp = PathPlanner(cell, PlanSettings(**SETTINGS))
    PathPlanner(cell, PlanSettings(**SETTINGS))  # (once per process)
    err = [line for line in capfd.readouterr().err.splitlines() if "leaked" not in line]
    assert len(err) == 1 and err[0].startswith("warning: compiled state check off (") and fails in err[0], err
    assert "Python checker, same results" in err[0] and "CPU" in err[0]
    assert pp.compiled is None and pp.si_motion is not pp.si
    if guard == "SETTER":
        a = pp.plan(grasps.pose(REACHABLE), "RRTConnect", "length", seed=REACHABLE)
        b = compiled.plan(grasps.pose(REACHABLE), "RRTConnect", "length", seed=REACHABLE)
        assert a.outcome == "success" and _record(a) == _record(b)


@pytest.mark.slow
def test_a_fresh_machine_does_not_load_it(tmp_path):
    """Without the cell's certificate tables (a fresh machine's default and sweep=tiny runs: the exact checker),
    nothing of the compiled check is loaded or compiled (the cfunc costs ~12 CPU s to compile): no slower start."""
    import os
    import subprocess
    import sys
    code = ("import sys; from binpick_core.cell.build import build_cell; "
            "from binpick_core.planning.planner import PathPlanner; pp = PathPlanner(build_cell()); "
            "print(pp.compiled is None, 'binpick_core.collision.state_kernel' in sys.modules, "
            "'binpick_core.collision._ompl_state_check' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, BINPICK_CACHE=str(tmp_path)),
                         capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "False", "False"], out.stderr
    assert "compiled state check" not in out.stderr  # (not applicable: no warning either)


@pytest.fixture(scope="module")
def kinova_so2(tmp_path_factory):
    """The Kinova cell (three continuous joints) with certificate tables (none proven), and two planners on SO2
    components: the compiled check's and the Python checker's."""
    from binpick_core.cell.build import CellSpec, build_cell
    from tasks.config import compose
    cache = tmp_path_factory.mktemp("kinova")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("BINPICK_CACHE", str(cache))
        cell = build_cell(CellSpec.from_dict(compose(["cell=kinova", "cell.acm.samples=300"])["cell"]))
        c = FilteredChecker(cell).certs
        c._unsaved = 1
        c.save()
        settings = PlanSettings(continuous="so2", **SETTINGS)
        compiled = PathPlanner(cell, settings)
        mp.setattr(planning, "compiled_check", lambda *_: None)
        python = PathPlanner(cell, settings)
    return cell, compiled, python


def test_compiled_check_reads_compound_states(kinova_so2):
    """planning.continuous=so2: the functor gathers q from the compound state's RealVector and SO2 components
    (the joints in q order), with the Python checker's verdicts, counting each check."""
    cell, compiled, _ = kinova_so2
    assert cell.continuous == (0, 3, 5) and compiled.compiled is not None
    assert compiled.space.getSubspaceCount() == 4  # the three bounded joints, then one SO2 per continuous joint
    rng = np.random.default_rng(5)
    s, verdicts = compiled.si.allocState(), []
    for q in rng.uniform(cell.lower, cell.upper, (300, cell.nq)):
        compiled.joints.write(s, q)
        np.testing.assert_array_equal(compiled.joints.read(s), q)
        before = compiled.compiled.calls
        verdicts.append(compiled.si.isValid(s))
        assert compiled.compiled.calls == before + 1
        assert verdicts[-1] == (not compiled.checker.in_collision(q))
    assert 0.05 < np.mean(verdicts) < 0.95


def test_so2_plans_the_same_with_the_compiled_check(kinova_so2):
    """On SO2 components the compiled check and the Python checker give the same attempts, a turn through ±π
    among them."""
    cell, compiled, python = kinova_so2
    start = cell.scan()
    goal = start.copy()
    goal[0] = -2.9 if start[0] > 0 else 2.9  # joint 1 the short way through ±π
    goal[5] = start[5] + (1.0 if start[5] < 0 else -1.0)
    a = python.plan_to_configurations([goal], "RRTConnect", "length", 4, start)
    b = compiled.plan_to_configurations([goal], "RRTConnect", "length", 4, start)
    assert a.outcome == "success" and _record(a) == _record(b)
    assert np.abs(a.path[:, 0]).max() > np.pi  # unwrapped: it turned through ±π, not the long way
    assert a.path_length < 0.8 * np.linalg.norm(goal - start)  # shorter than the way inside [-π, π]
    np.testing.assert_allclose(cell.tcp_pose(a.path[-1]), cell.tcp_pose(goal), atol=1e-9)
    from test_certify import FclContinuousCheck
    assert FclContinuousCheck(cell).check(a.path) == "free"  # the straight unwrapped segments are the motion
    for planner in ("LBKPIECE1", "SBL"):  # projection planners: a Python projection of the compound state
        c = compiled.plan_to_configurations([goal], planner, "length", 4, start)
        assert c.outcome == "success" and np.abs(c.path[:, 0]).max() > np.pi, planner
