"""The exact filter (planning.checker=filtered): covers enclose their meshes, certificates are sound, and the
filtered checker's verdict equals coal's exact one on > 20k states (uniform, near the scan pose, on the collision
boundary, and the states a planner checks)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from binpick_core import BinpickError
from binpick_core.collision.checker import CollisionChecker
from binpick_core.collision.grid_tables import pair_joints
from binpick_core.collision.exact_filter import FilteredChecker, prepare
from binpick_core.collision.sphere_covers import _mesh_arrays
from binpick_core.reachability.grasps import make_grasp_set
from binpick_core.planning.planner import PathPlanner, PlanSettings
from test_collision import _configs


@pytest.fixture(scope="module")
def filtered(cell, tmp_path_factory):
    return FilteredChecker(cell, cache_dir=tmp_path_factory.mktemp("certs"), lazy=True)


def test_every_cover_encloses_its_mesh(cell, filtered, rng):
    """Independent of the construction: every vertex, and random points on every triangle, lie in a sphere."""
    gos = cell.mesh_model.geometryObjects
    assert filtered.covers, "no mesh covers at all"
    for g, (C, r) in filtered.covers.items():
        M = gos[g].placement
        geom = gos[g].geometry
        if not hasattr(geom, "num_tris"):
            continue
        V, T = _mesh_arrays(geom)
        w = rng.dirichlet(np.ones(3), (len(T), 4))  # 4 random points per triangle
        P = np.vstack([V, np.einsum("tkc,tcx->tkx", w, V[T]).reshape(-1, 3)])
        P = P @ M.rotation.T + M.translation  # the cover lives in the joint's frame
        d = np.min(np.linalg.norm(P[:, None] - C[None], axis=2) - r[None], axis=1)
        assert d.max() <= 0.0, f"{cell.geom_links[g]}: a point {d.max():.2e} m outside its cover"
        assert r.max() < 0.06  # tight enough to be of use


def test_pair_joints_follow_the_tree(cell):
    m = cell.model
    names = {m.names[j]: j for j in range(m.njoints)}
    fore, w2 = names["elbow_joint"], names["wrist_2_joint"]
    assert sorted(j for j, _ in pair_joints(m, fore, w2)) == [names["wrist_1_joint"], w2]
    assert sorted(j for j, _ in pair_joints(m, 0, names["shoulder_lift_joint"])) == [1, 2]


def _planner_states(cell):
    """States OMPL's planners really check (recorded from seeded attempts)."""
    pp = PathPlanner(cell, PlanSettings(time_limit=1.0, checker="exact", per_motion=False))
    seen, exact = [], pp.checker.in_collision
    pp.checker.in_collision = lambda q: (seen.append(np.array(q, float)), exact(q))[1]
    gs = make_grasp_set({"type": "bin", "counts": [14, 20]}, cell.spec)
    for g in np.random.default_rng(3).choice(len(gs), 40, replace=False):  # until 8000 states (certified paths
        # are checked by distances, not by in_collision, so a planned attempt records fewer states)
        pp.plan(gs.pose(int(g)), "RRTConnect", "length", seed=int(g))
        if len(seen) > 8000:
            break
    return np.array(seen)


def test_same_verdicts_as_coal(cell, checker, filtered):
    Q = np.vstack([_configs(cell, checker, 12000, 3000, 400, seed=11), _planner_states(cell)])
    assert len(Q) >= 20000
    want = np.array([checker.in_collision(q) for q in Q])
    got = np.array([filtered.in_collision(q) for q in Q])
    assert 0.1 < want.mean() < 0.9  # both verdicts are well represented
    diff = np.flatnonzero(want != got)
    assert diff.size == 0, f"{diff.size} of {len(Q)} verdicts differ, first at q = {Q[diff[0]].tolist()}"
    again = np.array([filtered.in_collision(q) for q in Q[:3000]])  # with the certificates now computed
    assert np.array_equal(again, want[:3000])
    assert filtered.flagged_states < 0.9 * filtered.checks  # the filter does clear states
    assert (filtered.certs.states == 1).sum() > 1000  # and the certificates prove cells


def test_proven_cells_are_free_on_the_meshes(cell, filtered, rng):
    """Random states inside cells proven free: the pair's exact mesh distance is positive there (coal distance
    on the meshes, not the hull distance at the centre the proof used)."""
    c = filtered.certs
    if (c.states == 1).sum() < 1000:  # run alone (not after test_same_verdicts_as_coal): prove cells lazily first
        for q in _configs(cell, filtered, 3000, 1000, 0, seed=12):
            filtered.in_collision(q)
    gd = pin.GeometryData(cell.mesh_model)
    data = cell.model.createData()
    checked = 0
    for ti, (k, idx, lo, n, _) in enumerate(c.rows):
        proven = np.flatnonzero(c.states[c.off[ti]:c.off[ti] + int(np.prod(n))] == 1)
        picked = rng.choice(proven, min(80, len(proven)), replace=False) if len(proven) else []
        _assert_mesh_apart(cell, data, gd, rng, int(k), idx, lo, n, picked, c.names[ti])
        checked += len(picked)
    assert checked > 200


def test_certificates_are_cached(cell, filtered, tmp_path):
    filtered.certs.path = tmp_path / filtered.certs.path.name
    filtered.certs._unsaved = 1
    filtered.certs.save()
    again = FilteredChecker(cell, cache_dir=tmp_path)
    assert again.certs.path == filtered.certs.path
    assert np.array_equal(again.certs.states, filtered.certs.states)


def test_a_planner_saves_the_cells_it_proved_explicitly(cell, tmp_path):
    """The grid cells a worker proves while planning reach the cache through ``PathPlanner.save_caches`` (called
    after every chunk), not an exit hook that a Ray worker never runs."""
    _with_tables(cell, tmp_path)
    pp = PathPlanner(cell, PlanSettings())
    pp.checker = FilteredChecker(cell, cache_dir=tmp_path, lazy=True)
    for q in np.random.default_rng(3).uniform(cell.lower, cell.upper, (300, cell.nq)):
        pp.checker.in_collision(q)
    proven = int((pp.checker.certs.states != 0).sum())
    assert proven > 0 and pp.checker.certs._unsaved  # cells proven while checking, not yet on disk
    assert int((FilteredChecker(cell, cache_dir=tmp_path).certs.states != 0).sum()) == 0
    pp.save_caches()
    assert int((FilteredChecker(cell, cache_dir=tmp_path).certs.states != 0).sum()) == proven


def _with_tables(cell, cache):
    """A certificate file for the cell in ``cache`` (no cell proven: a worker then runs the filter)."""
    c = FilteredChecker(cell, cache_dir=cache).certs
    c._unsaved = 1
    c.save()


def _assert_mesh_apart(cell, data, gd, rng, k, idx, lo, n, cells, name):
    """A random configuration inside each proven certificate cell: coal's *mesh* distance of the pair is positive
    (independent of the proof, which bounds hull distances)."""
    for cell_index in cells:
        i = np.unravel_index(cell_index, n) if len(n) > 1 else (cell_index,)
        q = rng.uniform(cell.lower, cell.upper)
        q[idx] = lo + (np.array(i) + rng.uniform(0, 1, len(idx))) * 0.01
        pin.updateGeometryPlacements(cell.model, data, cell.mesh_model, gd, q)
        pin.computeDistance(cell.mesh_model, gd, k)
        assert gd.distanceResults[k].min_distance > 0.0, (name, q.tolist())


def test_planning_checker_setting(cell, tmp_path, monkeypatch):
    monkeypatch.setenv("BINPICK_CACHE", str(tmp_path))  # the planner's certificates go to the default cache
    with pytest.raises(BinpickError, match="planning.checker"):
        PlanSettings(checker="fast")
    # without the cell's certificate tables, "filtered" is the exact checker (the filter would be slower)
    assert type(PathPlanner(cell, PlanSettings(checker="filtered")).checker) is CollisionChecker
    _with_tables(cell, tmp_path)
    assert isinstance(PathPlanner(cell, PlanSettings(checker="filtered")).checker, FilteredChecker)
    exact = PathPlanner(cell, PlanSettings(checker="exact", per_motion=True))  # per_motion is the filter's: no effect
    assert type(exact.checker) is CollisionChecker and exact.si_motion is exact.si  # OMPL's own validator
    gs = make_grasp_set({"type": "bin", "counts": [14, 20]}, cell.spec)
    runs = {}
    for kind in ("exact", "filtered"):
        pp = PathPlanner(cell, PlanSettings(time_limit=1.0, keep_path=True, checker=kind, per_motion=False))
        runs[kind] = [pp.plan(gs.pose(g), "RRTConnect", "length", seed=g) for g in (7, 101, 250)]
    for a, b in zip(runs["exact"], runs["filtered"]):  # same verdicts, same seeds: the same paths
        assert a.outcome == b.outcome
        if a.path is not None:
            assert np.array_equal(a.path, b.path)


def test_ompl_order_is_the_discrete_motion_validators():
    """OMPL 2.0.1's DiscreteMotionValidator: FIFO of ranges [1, n-1], midpoint (lo + hi) / 2 first."""
    from binpick_core.collision.checker import ompl_order
    assert (ompl_order(8) * 8).round().astype(int).tolist() == [4, 2, 6, 1, 3, 5, 7]
    assert sorted((ompl_order(37) * 37).round().astype(int).tolist()) == list(range(1, 37))
    assert len(ompl_order(1)) == 0


def test_per_motion_validator_same_verdicts(cell, tmp_path, monkeypatch):
    """One call per motion gives OMPL's verdict on every motion, and RRTConnect the same paths (the Python
    checker's validator: with the compiled check, OMPL's own runs for every planner)."""
    import binpick_core.planning.planner as planning
    monkeypatch.setattr(planning, "compiled_check", lambda *_: None)
    monkeypatch.setenv("BINPICK_CACHE", str(tmp_path))
    _with_tables(cell, tmp_path)
    exact = PathPlanner(cell, PlanSettings(time_limit=1.0, keep_path=True, checker="exact", per_motion=False))
    fast = PathPlanner(cell, PlanSettings(time_limit=1.0, keep_path=True, checker="filtered", per_motion=True))
    assert fast.si_motion is not fast.si
    rng = np.random.default_rng(5)
    scan = cell.scan()
    s1, s2, t1, t2 = exact.si.allocState(), exact.si.allocState(), fast.si.allocState(), fast.si.allocState()
    want, got = [], []
    for _ in range(1500):
        a = np.clip(scan + rng.normal(0, 0.6, cell.nq), cell.lower, cell.upper)
        b = np.clip(a + rng.normal(0, 0.4, cell.nq), cell.lower, cell.upper)
        for s, q in ((s1, a), (s2, b), (t1, a), (t2, b)):
            s[0:cell.nq] = q.tolist()
        want.append(exact.si.checkMotion(s1, s2))
        got.append(fast.si_motion.checkMotion(t1, t2))
    assert 0.2 < np.mean(want) < 0.95
    assert want == got
    gs = make_grasp_set({"type": "bin", "counts": [14, 20]}, cell.spec)
    for g in (7, 101, 250):
        a = exact.plan(gs.pose(g), "RRTConnect", "length", seed=g)
        b = fast.plan(gs.pose(g), "RRTConnect", "length", seed=g)
        assert a.outcome == b.outcome
        assert a.n_checks == b.n_checks  # the effort counts OMPL's validator's states (weights.phi4: checks)
        if a.path is not None:
            assert np.array_equal(a.path, b.path)


def test_prepare_fills_only_where_it_pays(cell, tmp_path):
    """The cost model: a short run fills nothing (and builds nothing); workers then run the exact checker."""
    assert prepare(cell, 216, cache_dir=tmp_path, workers=2)["tables"] == "not worth filling"
    assert prepare(cell, 10 ** 7, checker="exact", cache_dir=tmp_path)["tables"] == "not used"
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
def test_prepare_fills_sound_tables(cell, tmp_path, rng):
    """A long run fills every cell of the used tables once (~35 CPU s); states inside the cells the fill proved
    (mostly by a neighbour's distance) have a positive exact mesh distance (coal, not the proof's bound)."""
    did = prepare(cell, 453600, cache_dir=tmp_path, workers=2)
    assert did["tables"] == "filled" and did["cells"] > 100000
    assert prepare(cell, 453600, cache_dir=tmp_path, workers=2)["tables"] == "complete"
    c = FilteredChecker(cell, cache_dir=tmp_path).certs
    gd, data = pin.GeometryData(cell.mesh_model), cell.model.createData()
    used = [(ti, row) for ti, row in enumerate(c.rows) if ti in set(c.tab_of_pair[c.tab_of_pair >= 0].tolist())]
    assert len(used) >= 2
    for ti, (k, idx, lo, n, _) in used:
        st = c.states[c.off[ti]:c.off[ti] + int(np.prod(n))]
        assert not (st == 0).any() and (st == 1).mean() > 0.5
        _assert_mesh_apart(cell, data, gd, rng, int(k), idx, lo, n, rng.choice(np.flatnonzero(st == 1), 500,
                                                                             replace=False), c.names[ti])


def test_compiled_clearance_is_the_pythons(cell, checker, filtered, rng):
    """The filtered checker's compiled bound step gives the exact checker's clearance minimum, bit for bit, on
    motions as the clearance objective costs them (14 states), on hulls and on meshes."""
    for exact, n in ((False, 600), (True, 150)):
        for _ in range(n):
            a = rng.uniform(cell.lower, cell.upper)
            b = a + rng.normal(0, 0.3, cell.nq)
            Q = np.vstack([a + (b - a) * (np.arange(1, 14) / 14)[:, None], b])
            assert filtered.clearance_along(Q, exact) == checker.clearance_along(Q, exact)
    bound, order = filtered._clearance_bounds(Q)
    want, _ = CollisionChecker._clearance_bounds(filtered, Q)
    assert np.allclose(bound, want, rtol=0, atol=1e-12) and np.all(np.diff(bound[order]) >= 0)


def test_clearance_bounds_are_below_coal_and_the_boxes_prune(cell, checker, filtered, rng):
    """Every bound of the clearance search (sphere or box, compiled) is at most coal's hull distance of its
    (state, pair) (at most 0 in contact: the search computes every pair bounded ≤ 0, penetration depths are not
    bounded), and python-fcl's mesh distance agrees that no pair is closer than its bound; the boxes raise
    the bound above the sphere's in many pairs (what saves GJK calls: the long links)."""
    import fcl
    from test_collision import _fcl_geometry
    Q = np.clip(cell.scan() + rng.normal(0, 0.7, (200, cell.nq)), cell.lower, cell.upper)
    assert filtered._chain is not None  # the UR5 chain: the compiled bounds (kernels.clearance_bounds) run
    bound, _ = filtered._clearance_bounds(Q)
    bound = bound.reshape(len(Q), -1)
    gd, data = pin.GeometryData(cell.hull_model), cell.model.createData()
    env, raised = checker.clearance_pairs, 0
    R, t = checker._fk(Q)
    c = np.einsum("nsij,sj->nsi", R[:, checker._sphere_joint], checker._sphere_centre) + t[:, checker._sphere_joint]
    c = c[:, checker._env_sphere]
    gap = np.maximum(np.maximum(checker._env_lo - c, c - checker._env_hi), 0.0)
    sphere = np.linalg.norm(gap, axis=2) - checker._env_radius
    for i, q in enumerate(Q):
        pin.computeDistances(cell.model, data, cell.hull_model, gd, q)
        hull = np.array([gd.distanceResults[k].min_distance for k in env])
        assert np.all(bound[i] <= np.maximum(hull, 0.0) + 1e-12), i
        raised += int(np.sum(bound[i] > sphere[i] + 1e-3))
    assert raised > 0.1 * bound.size
    # python-fcl (independent of coal) on the meshes of the pairs bounded closest
    gm = pin.GeometryData(cell.mesh_model)
    pin.updateGeometryPlacements(cell.model, data, cell.mesh_model, gm, Q[0])
    for p in np.argsort(bound[0])[:5]:
        a, b = checker.pairs[env[p]]
        objs = [fcl.CollisionObject(_fcl_geometry(cell.mesh_model.geometryObjects[g].geometry),
                                    fcl.Transform(gm.oMg[g].rotation, gm.oMg[g].translation)) for g in (a, b)]
        d = fcl.distance(*objs, fcl.DistanceRequest(), fcl.DistanceResult())
        assert bound[0][p] <= d + 2e-5


def test_a_remembered_verdict_is_the_meshes(cell, checker, tmp_path):
    """The verdicts an attempt remembers for the flagged states it re-checks equal a pure mesh check (every
    active pair, no filter, no hulls) of the same states, the first time and from the memo; a new attempt
    forgets them."""
    f = FilteredChecker(cell, cache_dir=tmp_path, lazy=True)
    Q = _configs(cell, checker, 1500, 1500, 300, seed=21)
    want = np.array([checker.mesh_in_collision(q) for q in Q])
    first = np.array([f.in_collision(q) for q in Q])
    remembered = len(f._verdicts)
    assert remembered > 500  # the filter flags enough of these states for the memo to matter
    calls = []
    f._coal_verdict = lambda q, nf: calls.append(1)  # from here on coal would answer wrongly (None)
    again = np.array([f.in_collision(q) for q in Q])
    assert not calls  # every flagged state came from the memo
    assert np.array_equal(first, want) and np.array_equal(again, want)
    assert 0.1 < want.mean() < 0.9
    f.new_attempt()
    assert not f._verdicts


def test_the_memo_leaves_every_attempt_as_it_was(cell, tmp_path, monkeypatch):
    """Planning with the verdict memo and without it (coal on every flagged state): the same attempts."""
    class Forgetful(dict):
        def __setitem__(self, key, value):
            pass
    _with_tables(cell, tmp_path)
    monkeypatch.setenv("BINPICK_CACHE", str(tmp_path))
    gs = make_grasp_set({"type": "bin", "counts": [14, 20]}, cell.spec)
    settings = PlanSettings(time_limit=5.0, keep_path=True)
    with_memo = PathPlanner(cell, settings)
    assert isinstance(with_memo.checker, FilteredChecker)
    without = PathPlanner(cell, settings)
    without.checker._verdicts = Forgetful()
    hits = 0
    for planner, objective, g in (("LBKPIECE1", "length", 5000), ("RRTConnect", "clearance", 3000)):
        n0 = with_memo.checker.flagged_states
        a = with_memo.plan(gs.pose(g), planner, objective, seed=g)
        hits += with_memo.checker.flagged_states - n0 - len(with_memo.checker._verdicts)
        b = without.plan(gs.pose(g), planner, objective, seed=g)
        assert (a.outcome, a.waypoints, a.n_checks, a.repaired) == (b.outcome, b.waypoints, b.n_checks, b.repaired)
        assert np.array_equal(a.path, b.path) and np.array_equal(a.min_clearance, b.min_clearance, equal_nan=True)
    assert hits > 0  # the memo did answer states
