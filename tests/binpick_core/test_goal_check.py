"""GoalCheck (the ranking's batched goal test) against the planner's own goal test: PathPlanner.plan with the
IK-only pseudo-planner (IKSolver.solve on the exact checker), on detector grasps and on random poses in and
around the bin that take every shortcut of the batched check."""

import numpy as np
import pytest

from binpick_core.collision.checker import CollisionChecker
from binpick_core.collision.acm import robot_geoms
from binpick_core.ranking.detector import detect, make_scene
from binpick_core.ranking.goal_check import GoalCheck
from binpick_core.reachability.grasps import DOWN, rot_x, rot_y, rot_z
from binpick_core.planning.ik import IKSolver
from binpick_core.planning.planner import IK_ONLY, PathPlanner


def pose(p, R):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def planner_verdicts(cell, T):
    pp = PathPlanner(cell)  # the sweep's planner, default (exact) checker
    return np.array([{"success": "ok"}.get(o, o) for o in (pp.plan(t, IK_ONLY).outcome for t in T)], object)


def test_goal_check_equals_the_planners_ik_verdict(cell):
    """400 detector grasps, a pose far outside reach and one into a bin wall."""
    gc = GoalCheck(cell)
    c = np.asarray(cell.spec.bin.center)
    T = np.concatenate([detect(make_scene(3)).poses(), pose([3.0, 0, 0], DOWN)[None],
                        pose(c + [0.13, 0.0, 0.035], DOWN)[None]])
    got = gc(T)
    assert np.array_equal(got, planner_verdicts(cell, T))
    assert got[-2] == "no_ik" and got[-1] == "goal_in_collision"
    assert {"ok", "goal_in_collision"} <= set(got[:-2])


@pytest.mark.parametrize("checker", ["filtered", "exact"])
def test_goal_check_equals_the_planner_on_random_poses_through_every_path(cell, checker):
    """600 random poses in and around the bin (walls, floor, 10 cm beyond, tilted up to 70° from straight
    down, any spin): verdicts equal the planner's, and the poses cover every way GoalCheck reaches one
    (classified independently here with the exact checker on IKSolver's branches)."""
    rng = np.random.default_rng(7)
    b = cell.spec.bin
    half = np.array([b.inner[0] / 2 + 0.1, b.inner[1] / 2 + 0.1])
    n = 600
    local = np.column_stack([rng.uniform(-half, half, (n, 2)), rng.uniform(-0.02, 0.25, n)])
    P = local @ b.pose[:3, :3].T + b.pose[:3, 3]
    R = [rot_z(s) @ rot_x(a) @ rot_y(t) @ DOWN
         for s, a, t in zip(rng.uniform(-np.pi, np.pi, n), rng.uniform(-1.2, 1.2, n), rng.uniform(-0.4, 0.4, n))]
    T = np.array([pose(p, r) for p, r in zip(P, R)])
    got = GoalCheck(cell, checker)(T)
    assert np.array_equal(got, planner_verdicts(cell, T))

    ik, ck = IKSolver(cell), CollisionChecker(cell)
    last, robot = cell.model.njoints - 1, robot_geoms(cell)
    gos = cell.mesh_model.geometryObjects
    tool = {cell.geom_links[g] for g in range(len(gos)) if gos[g].parentJoint == last}
    env = {cell.geom_links[g] for g in range(len(gos)) if g not in robot}
    ways = {"no_ik": 0, "first free": 0, "tool hits": 0, "later free": 0, "all hit, no tool": 0}
    for t in T:
        br = sorted(ik.solve(t, ref=cell.scan(), check_collision=False).branches,
                    key=lambda q: np.linalg.norm(q - cell.scan()))
        if not br:
            ways["no_ik"] += 1
        elif not ck.in_collision(br[0]):
            ways["first free"] += 1
        elif any({a, b} & tool and {a, b} & env for a, b in ck.colliding_pairs(br[0])):
            ways["tool hits"] += 1
        elif any(not ck.in_collision(q) for q in br[1:]):
            ways["later free"] += 1
        else:
            ways["all hit, no tool"] += 1
    assert min(ways.values()) >= 3, ways


def test_goal_check_refuses_an_unknown_checker(cell):
    from binpick_core import BinpickError
    with pytest.raises(BinpickError, match="goal_check.checker: 'fast' is not one of"):
        GoalCheck(cell, "fast")


def test_the_checker_setting_reaches_the_goal_check(cell, monkeypatch):
    """RankSettings.checker picks the goal check's collision checker (the CLI's --checker); unknown names fail."""
    from binpick_core import BinpickError
    from binpick_core.collision.exact_filter import FilteredChecker
    from binpick_core.ranking.ranker import Ranker, RankSettings
    from test_ranking import _grid_map
    assert type(GoalCheck(cell, "exact").checker) is CollisionChecker
    assert isinstance(GoalCheck(cell).checker, FilteredChecker)
    asked = []
    monkeypatch.setattr(GoalCheck, "for_map", staticmethod(lambda rmap, checker: asked.append(checker) or "gc"))
    m, _ = _grid_map(cell_cfg={})
    assert Ranker(m, goal_check="on").goal_check == "gc"
    assert Ranker(m, goal_check="on", checker="exact").goal_check == "gc"
    assert asked == ["filtered", "exact"]
    with pytest.raises(BinpickError, match="ranking.checker: 'fast' is not one of filtered, exact"):
        RankSettings(checker="fast")


def test_planner_order_finds_the_planners_first_goal_state(cell):
    """check(planner_order=True)'s branch is the planner's first goal state: IKSolver.solve's first valid branch
    (the order PathPlanner adds its goal states in); the verdicts are the same in either order."""
    gc, ik = GoalCheck(cell, "exact"), IKSolver(cell, CollisionChecker(cell))
    T = detect(make_scene(5)).poses()[::4]
    v, W, b, goal = gc.check(T, planner_order=True)
    assert np.array_equal(v, gc.check(T)[0])
    first_differs = 0
    for i, t in enumerate(T):
        valid = ik.solve(t, ref=cell.scan()).valid
        assert (goal[i] >= 0) == bool(valid)
        if valid:
            assert np.allclose(W[goal[i]], valid[0], atol=1e-9)
            first_differs += not np.allclose(valid[0], gc.check(t[None])[1][gc.check(t[None])[3][0]], atol=1e-9)
    assert first_differs > 0  # the planner's order is not the nearest-first order the verdict uses


def test_goal_check_equals_python_fcl_on_every_branch_of_random_poses(cell):
    """The ranking's goal check (compiled IK batch, exact filter, tool shortcut) against an independent one:
    ur-analytic-ik pose by pose, the planner's wrapping into the limits in the planner's order, and python-fcl
    (not coal) on every robot pair of every branch. Poses: the TCP poses of 150 random configurations and 250 in
    and around the bin. The verdicts, the branches and the first collision-free branch are the same."""
    import fcl
    import pinocchio as pin
    from test_collision import _exact, _fcl_geometry, _fcl_pair_hits
    from binpick_core.planning.ik import wrap_into_limits
    objs = [fcl.CollisionObject(_fcl_geometry(go.geometry), fcl.Transform()) for go in cell.mesh_model.geometryObjects]
    data, gd = cell.model.createData(), _exact(pin.GeometryData(cell.mesh_model))
    pairs = [(p.first, p.second) for p in cell.mesh_model.collisionPairs]
    rng = np.random.default_rng(26)
    T = [cell.tcp_pose(q) for q in rng.uniform(cell.lower, cell.upper, (150, cell.nq))]
    b = cell.spec.bin
    local = np.column_stack([rng.uniform(-b.inner[0] / 2 - 0.05, b.inner[0] / 2 + 0.05, 250),
                             rng.uniform(-b.inner[1] / 2 - 0.05, b.inner[1] / 2 + 0.05, 250), rng.uniform(0, 0.2, 250)])
    T += [pose(p, rot_z(s) @ rot_x(a) @ DOWN) for p, s, a in zip(local @ b.pose[:3, :3].T + b.pose[:3, 3],
                                                                    rng.uniform(-np.pi, np.pi, 250),
                                                                    rng.uniform(-1.0, 1.0, 250))]
    T = np.array(T)
    gc = GoalCheck(cell)
    verdicts, W, bounds, goal = gc.check(T, planner_order=True)
    mod, A_inv = gc.ik.ur_model
    tcp_inv = np.linalg.inv(cell.tcp.homogeneous)
    seen = set()
    for i, t in enumerate(T):
        raw = np.array(mod.inverse_kinematics(np.ascontiguousarray(A_inv @ t @ tcp_inv))).reshape(-1, 6)
        branches = wrap_into_limits(raw, cell.lower, cell.upper, cell.scan())[0] if len(raw) else raw
        assert np.array_equal(W[bounds[i]:bounds[i + 1]], branches)
        free = [k for k, q in enumerate(branches) if not _fcl_pair_hits(cell, objs, q, data, gd, pairs).any()]
        expect = "no_ik" if not len(branches) else ("ok" if free else "goal_in_collision")
        assert verdicts[i] == expect, (i, verdicts[i], expect)
        assert goal[i] == (bounds[i] + free[0] if free else -1)
        seen.add((expect, bool(free) and free[0] > 0))
    assert {("no_ik", False), ("goal_in_collision", False), ("ok", False), ("ok", True)} <= seen, seen
