"""SBL (binpick_core/planning/sbl.py, a Python port of OMPL's lazy bi-directional planner): it solves the bin problems
RRTConnect solves, its lazily validated paths are valid at the planner's resolution, seeds replay, a 2-D toy
with a narrow gap, the PDF port, time limits, clear(), and a clean interpreter exit."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from binpick_core.collision.acm import acm_path
from binpick_core.reachability.grasps import make_grasp_set
from binpick_core.collision.sweep_bounds import dense_states, joint_sweep_radii
from binpick_core.planning.planner import PathPlanner, PlanSettings, _ompl_seed
from binpick_core.planning.sbl import PDF, SBL

N_GRASPS = 20


@pytest.fixture(scope="module")
def planner(cell):
    return PathPlanner(cell, PlanSettings(time_limit=2.0, keep_path=True))


@pytest.fixture(scope="module")
def reachable(planner, cell):
    """N_GRASPS bin grasps spread over the bin with a collision-free IK branch, with those branches."""
    grasps = make_grasp_set({"type": "bin", "counts": [14, 20]}, cell.spec)
    rng = np.random.default_rng(2024)
    out = []
    for g in rng.permutation(len(grasps)):
        T = grasps.pose(int(g))
        ik = planner.ik.solve(T, ref=cell.scan())
        if ik.valid:
            out.append((int(g), T, [np.asarray(q, float) for q in ik.valid]))
        if len(out) == N_GRASPS:
            break
    assert len(out) == N_GRASPS
    return out


@pytest.fixture(scope="module")
def comparison(planner, reachable):
    """Both planners through the production path (PathPlanner.plan), same seed per grasp."""
    return {g: {p: planner.plan(T, p, "length", seed=g) for p in ("RRTConnect", "SBL")} for g, T, _ in reachable}


def raw_solve(pp, goals, seed, time_limit=2.0, start=None):
    """As PathPlanner.plan_to_configurations, but return the raw planner path (no simplification)."""
    ou.RNG.setSeed(_ompl_seed(seed))
    ss = og.SimpleSetup(pp.si)
    s0 = pp._state(pp.cell.scan() if start is None else start)
    ss.setStartState(s0)
    goal = ob.GoalStates(pp.si)
    gstates = [pp._state(q) for q in goals]
    for g in gstates:
        goal.addState(g)
    ss.setGoal(goal)
    sbl = SBL(pp.si)
    ss.setPlanner(sbl)
    status = ss.solve(float(time_limit))
    out = dict(status=status.asString(), exact=ss.haveExactSolutionPath(), stats=dict(sbl.stats),
               time=ss.getLastPlanComputationTime())
    if out["exact"]:
        path = ss.getSolutionPath()
        st = [path.getState(i) for i in range(path.getStateCount())]
        out["Q"] = np.array([s[0:pp.nq] for s in st])
        out["edges_ok"] = [pp.si.checkMotion(a, b) for a, b in zip(st[:-1], st[1:])]
        out["states_ok"] = [pp.si.isValid(s) for s in st]
        del st, path
    del ss, goal, gstates, s0, sbl
    return out


# --- (1) the bin problems ------------------------------------------------------------------------------------

def test_sbl_solves_what_rrtconnect_solves(comparison):
    found = {p: {g for g, r in comparison.items() if r[p].outcome in ("success", "path_invalid")}
             for p in ("RRTConnect", "SBL")}
    success = {p: {g for g, r in comparison.items() if r[p].outcome == "success"} for p in ("RRTConnect", "SBL")}
    for g, r in comparison.items():
        assert r["SBL"].outcome in ("success", "path_invalid", "not_found"), (g, r["SBL"].outcome, r["SBL"].message)
    print(f"\nfound: RRTConnect {len(found['RRTConnect'])}, SBL {len(found['SBL'])}, both "
          f"{len(found['RRTConnect'] & found['SBL'])} of {len(comparison)}; success (5 mm re-check): RRTConnect "
          f"{len(success['RRTConnect'])}, SBL {len(success['SBL'])}")
    assert len(found["RRTConnect"]) >= N_GRASPS // 2  # the comparison means something
    assert len(found["RRTConnect"] & found["SBL"]) >= 0.9 * len(found["RRTConnect"])
    assert len(success["SBL"]) >= 0.9 * len(success["RRTConnect"]) - 1


def test_sbl_production_paths(cell, comparison):
    """Successful SBL attempts: start at the scan configuration, end at an IK branch of the grasp."""
    n = 0
    for g, r in comparison.items():
        a = r["SBL"]
        if a.outcome != "success":
            continue
        n += 1
        assert np.allclose(a.path[0], cell.scan(), atol=1e-12)
        assert np.array_equal(a.path[-1], a.goal)
        assert np.all(a.path >= cell.lower - 1e-12) and np.all(a.path <= cell.upper + 1e-12)
        assert 0 < a.planning_time < 2.0 + 0.5
    assert n >= N_GRASPS // 2


# --- (2) lazy validation never returns a path in collision --------------------------------------------------

def test_raw_paths_valid_at_planner_resolution(cell, checker, planner, reachable):
    radii = joint_sweep_radii(cell)
    n_paths = n_dense = bad_dense = paths_with_dense_hits = 0
    stats = []
    for g, _, goals in reachable:
        r = raw_solve(planner, goals, seed=g)
        if not r["exact"]:
            continue
        n_paths += 1
        Q = r["Q"]
        assert np.allclose(Q[0], cell.scan(), atol=1e-12)
        assert min(np.abs(Q[-1] - q).max() for q in goals) < 1e-12  # ends at one of the goal roots
        assert all(r["states_ok"]), g
        assert all(r["edges_ok"]), (g, r["edges_ok"])  # zero collisions at the planner's own resolution
        hits = 0
        for q in dense_states(Q, radii, 0.002):  # a far finer check than the planner's 0.03 rad
            n_dense += 1
            hits += checker.mesh_in_collision(q)
        bad_dense += hits
        paths_with_dense_hits += hits > 0
        stats.append(r["stats"])
    print(f"\nraw SBL paths: {n_paths}; 2 mm pure-mesh re-check: {bad_dense} of {n_dense} states collide, on "
          f"{paths_with_dense_hits} paths; lazily checked edges {sum(s['edges_checked'] for s in stats)}, "
          f"removed motions {sum(s['motions_removed'] for s in stats)}")
    assert n_paths >= N_GRASPS // 2


# --- (3) seeded replay ------------------------------------------------------------------------------------

def test_same_seed_replays_same_path(cell, planner, reachable, comparison):
    g, T, goals = next(x for x in reachable if comparison[x[0]]["SBL"].outcome == "success")
    a = planner.plan(T, "SBL", "length", seed=77)
    planner.plan(reachable[1][1], "SBL", "length", seed=5)  # something in between
    b = planner.plan(T, "SBL", "length", seed=77)
    fresh = PathPlanner(cell, PlanSettings(time_limit=2.0, keep_path=True))  # a replay in a new worker
    c = fresh.plan(T, "SBL", "length", seed=77)
    assert a.outcome == b.outcome == c.outcome == "success"
    assert np.array_equal(a.path, b.path) and np.array_equal(a.path, c.path)
    ra, rb = raw_solve(planner, goals, 91), raw_solve(fresh, goals, 91)
    assert ra["exact"] and np.array_equal(ra["Q"], rb["Q"]) and ra["stats"] == rb["stats"]
    others = [raw_solve(planner, goals, s) for s in (92, 93, 94)]
    assert any(o.get("Q") is None or o["Q"].shape != ra["Q"].shape or not np.array_equal(o["Q"], ra["Q"])
               for o in others)


# --- (4) a 2-D toy: a wall with a narrow gap --------------------------------------------------------------

WALL = (0.45, 0.55)
GAP = (0.47, 0.53)


def _toy_si(gap=True, resolution=0.002):
    ou.setLogLevel(ou.LogLevel.LOG_NONE)  # as PathPlanner: no "seed changed" errors on reseeding
    space = ob.RealVectorStateSpace(2)
    space.setBounds(0.0, 1.0)
    si = ob.SpaceInformation(space)

    def valid(s):
        x, y = s[0], s[1]
        return not (WALL[0] < x < WALL[1] and not (gap and GAP[0] < y < GAP[1]))

    si.setStateValidityChecker(valid)
    si.setStateValidityCheckingResolution(resolution)  # fraction of the extent √2: 2.8 mm < the wall's 10 cm
    si.setup()
    return si, space, valid


def _toy_problem(si, goals=((0.9, 0.1),), start=(0.1, 0.9)):
    ss = og.SimpleSetup(si)
    s = si.allocState()
    s[0], s[1] = start
    ss.setStartState(s)
    gs = ob.GoalStates(si)
    gst = []
    for q in goals:
        g = si.allocState()
        g[0], g[1] = q
        gs.addState(g)
        gst.append(g)
    ss.setGoal(gs)
    return ss, (s, gs, gst)


def _tree_consistent(sbl):
    """Grid, sizes, PDF weights and parent/child links agree in both trees."""
    for tree in (sbl._t_start, sbl._t_goal):
        motions = list(tree.motions())
        assert tree.size == len(motions)
        assert len(tree.pdf) == len(tree.grid)
        for coord, c in tree.grid.items():
            assert c.motions and tree.pdf.data[c.pdf_index] is c
            assert tree.pdf.weight(c) == pytest.approx(1.0 / len(c.motions))
            for m in c.motions:
                assert m.coord == coord
        ids = {id(m) for m in motions}
        for m in motions:
            if m.parent is None:
                assert m.valid and m.root is m
            else:
                assert id(m.parent) in ids and m in m.parent.children and m.root is m.parent.root
            assert all(id(ch) in ids for ch in m.children)
        assert sum(tree.pdf.tree[0]) == pytest.approx(tree.pdf.tree[-1][0])


def test_toy_wall_with_gap():
    si, _, valid = _toy_si()
    removed = 0
    for seed in (1, 2, 3, 4):
        ou.RNG.setSeed(seed)
        ss, keep = _toy_problem(si, goals=((0.9, 0.1), (0.9, 0.5), (0.8, 0.9)))
        sbl = SBL(si)
        ss.setPlanner(sbl)
        status = ss.solve(10.0)
        assert status.asString() == "Exact solution" and ss.haveExactSolutionPath()
        path = ss.getSolutionPath()
        st = [path.getState(i) for i in range(path.getStateCount())]
        Q = np.array([s[0:2] for s in st])
        assert np.array_equal(Q[0], [0.1, 0.9])
        assert any(np.array_equal(Q[-1], g) for g in ((0.9, 0.1), (0.9, 0.5), (0.8, 0.9)))
        assert all(si.checkMotion(a, b) for a, b in zip(st[:-1], st[1:]))
        for a, b in zip(Q[:-1], Q[1:]):  # dense, independent of OMPL's motion validator
            for t in np.linspace(0.0, 1.0, 2001):
                x = a + t * (b - a)
                assert not (WALL[0] < x[0] < WALL[1] and not GAP[0] < x[1] < GAP[1]), (seed, x)
        # it crosses the wall, so through the gap
        crossing = [(a, b) for a, b in zip(Q[:-1], Q[1:]) if min(a[0], b[0]) <= WALL[0] and max(a[0], b[0]) >= WALL[1]]
        assert crossing
        assert sbl.getRange() == pytest.approx(0.2 * np.sqrt(2.0))
        assert sbl.getProjectionEvaluator().getCellSizes() == pytest.approx([0.05, 0.05])
        assert 1 <= sum(m.parent is None for m in sbl._t_goal.motions()) <= 3
        _tree_consistent(sbl)
        removed += sbl.stats["motions_removed"]
        del st, path
        ss.clear()
        assert sbl._t_start.size == sbl._t_goal.size == 0 and not sbl._t_start.grid
    assert removed > 0  # the lazy edge checks did reject and prune edges through the wall


def test_toy_no_gap_respects_the_time_limit():
    si, _, _ = _toy_si(gap=False)
    ou.RNG.setSeed(5)
    ss, keep = _toy_problem(si)
    sbl = SBL(si)
    ss.setPlanner(sbl)
    t = time.perf_counter()
    status = ss.solve(0.3)
    elapsed = time.perf_counter() - t
    assert status.asString() == "Timeout" and not ss.haveExactSolutionPath()
    assert 0.3 <= elapsed < 1.0
    assert sbl.stats["iterations"] > 100 and sbl.stats["motions_removed"] > 0
    _tree_consistent(sbl)
    # a second solve continues on the same trees (as OMPL's), clear() empties them
    n = sbl._t_start.size + sbl._t_goal.size
    ss.solve(0.1)
    assert sbl._t_start.size + sbl._t_goal.size > n
    ss.clear()
    assert sbl._t_start.size == sbl._t_goal.size == 0


def test_toy_planner_data_and_range():
    si, _, _ = _toy_si()
    ou.RNG.setSeed(11)
    ss, keep = _toy_problem(si)
    sbl = SBL(si)
    sbl.setRange(0.05)
    ss.setPlanner(sbl)
    assert ss.solve(10.0).asString() == "Exact solution"
    assert sbl.getRange() == 0.05
    path = ss.getSolutionPath()
    Q = np.array([path.getState(i)[0:2] for i in range(path.getStateCount())])
    assert np.abs(np.diff(Q, axis=0)).max() <= 0.05 + 1e-12  # sampleNear: a box of half-width range
    pd = ob.PlannerData(si)
    sbl.fillPlannerData(pd)
    n = sbl._t_start.size + sbl._t_goal.size
    assert pd.numStartVertices() == 1 and pd.numGoalVertices() == 1
    # the connect motion duplicates a state of the other tree but is its own vertex (as in OMPL)
    assert pd.numVertices() == n and pd.numEdges() == n - 2 + 1


# --- the PDF port ----------------------------------------------------------------------------------------

class _E:
    __slots__ = ("name", "pdf_index")

    def __init__(self, name):
        self.name = name


def test_pdf_matches_cumulative_weights():
    rng = np.random.default_rng(3)
    pdf, live = PDF(), []
    for step in range(600):
        op = rng.random()
        if op < 0.5 or not live:
            e = _E(step)
            pdf.add(e, float(rng.uniform(0.01, 1.0)))
            live.append(e)
        elif op < 0.8:
            pdf.update(live[rng.integers(len(live))], float(rng.uniform(0.01, 1.0)))
        else:
            pdf.remove(live.pop(rng.integers(len(live))))
        assert len(pdf) == len(live)
        assert sorted(e.name for e in pdf.data) == sorted(e.name for e in live)
        w = np.array(pdf.tree[0])
        assert all(pdf.data[i].pdf_index == i for i in range(len(pdf)))
        assert pdf.tree[-1][0] == pytest.approx(w.sum())
        for r in rng.random(5).tolist() + [0.0, 1.0]:
            k = min(int(np.searchsorted(np.cumsum(w), r * w.sum(), side="left")), len(w) - 1)
            got = pdf.sample(r)
            assert got is pdf.data[k] or abs(np.cumsum(w)[k] - r * w.sum()) < 1e-9
    with pytest.raises(ValueError):
        PDF().sample(0.5)


# --- lifetimes: a script using SBL exits cleanly -----------------------------------------------------------

def test_interpreter_exits_cleanly_after_sbl(cell, tmp_path):
    acm_path(cell, tmp_path).write_text(cell.acm.to_srdf(cell.spec.name))  # reuse this session's ACM
    script = textwrap.dedent(f"""
        import numpy as np
        from binpick_core.cell.build import build_cell
        from binpick_core.reachability.grasps import make_grasp_set
        from binpick_core.planning.planner import PathPlanner, PlanSettings
        from binpick_core.planning.sbl import SBL
        from ompl import base as ob, geometric as og, util as ou
        cell = build_cell(cache_dir={str(tmp_path)!r})
        pp = PathPlanner(cell, PlanSettings(time_limit=2.0))
        grasps = make_grasp_set({{"type": "bin", "counts": [14, 20]}}, cell.spec)
        outcomes = [pp.plan(grasps.pose(g), "SBL", "length", seed=g).outcome for g in (4828, 1430, 3854)]
        # and a planner, setup and path left alive at exit, referenced from module globals
        ss = og.SimpleSetup(pp.si)
        ss.setStartState(pp._state(cell.scan()))
        goal = ob.GoalStates(pp.si)
        goal.addState(pp._state(pp.ik.solve(grasps.pose(4828)).valid[0]))
        ss.setGoal(goal)
        planner = SBL(pp.si)
        ss.setPlanner(planner)
        status = ss.solve(2.0)
        path = ss.getSolutionPath()
        print("OUT", outcomes, status.asString(), path.getStateCount())
    """)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    assert "OUT [" in r.stdout and "Exact solution" in r.stdout
