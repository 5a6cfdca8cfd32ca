"""The hull-first checker against the pure mesh check, and both against python-fcl (a second library)."""

from __future__ import annotations

import fcl
import numpy as np
import pinocchio as pin
import pytest
import coal


def _configs(cell, checker, n_uniform, n_scan, n_boundary, seed):
    """Uniform in the limits, near the scan configuration, and pairs straddling the collision boundary."""
    rng = np.random.default_rng(seed)
    Q = [rng.uniform(cell.lower, cell.upper, (n_uniform, cell.nq))]
    scan = cell.scan()
    near = scan + rng.normal(0.0, 0.35, (n_scan, cell.nq))
    Q.append(np.clip(near, cell.lower, cell.upper))
    # bisect between a free and a colliding configuration down to ~1e-4 rad: both sides are near contact
    out = []
    while len(out) < n_boundary:
        a = np.clip(scan + rng.normal(0.0, 0.5, cell.nq), cell.lower, cell.upper)
        b = rng.uniform(cell.lower, cell.upper)
        if checker.mesh_in_collision(a) or not checker.mesh_in_collision(b):
            continue
        for _ in range(14):
            m = 0.5 * (a + b)
            if checker.mesh_in_collision(m):
                b = m
            else:
                a = m
        out += [a, b]
    Q.append(np.array(out[:n_boundary]).reshape(-1, cell.nq))
    return np.vstack(Q)


def _exact(gd):
    """The checker's narrow-phase settings (cold-started GJK, tight tolerance) on a reference GeometryData."""
    import warnings
    for req in gd.collisionRequests:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            req.enable_cached_gjk_guess = False
        req.gjk_tolerance = 1e-9
    return gd


def _hull_in_collision(cell, q, data, gd):
    return bool(pin.computeCollisions(cell.model, data, cell.hull_model, gd, q, True))


def test_hull_first_equals_pure_mesh_on_10000_configurations(cell, checker):
    Q = _configs(cell, checker, 7000, 2000, 1400, seed=1)
    assert len(Q) >= 10000
    fast = np.array([checker.in_collision(q) for q in Q])
    ref = np.array([checker.mesh_in_collision(q) for q in Q])
    bad = np.flatnonzero(fast != ref)
    assert bad.size == 0, f"{bad.size} disagreements, first at q={Q[bad[0]]}: fast={fast[bad[0]]}"
    # the sample is not trivial: both answers occur often, and hulls touch without meshes touching often,
    # so the mesh stage of the hull-first checker was really exercised
    data, gd = cell.model.createData(), _exact(pin.GeometryData(cell.hull_model))
    hull = np.array([_hull_in_collision(cell, q, data, gd) for q in Q])
    assert 0.2 < ref.mean() < 0.8
    assert np.all(hull[ref])  # hull ⊇ mesh
    assert (hull & ~ref).sum() > 200


def test_colliding_pairs_match_per_pair_mesh_results(cell, checker):
    Q = _configs(cell, checker, 1500, 500, 200, seed=2)
    gm = cell.mesh_model
    gd, data = _exact(pin.GeometryData(gm)), cell.model.createData()
    links = cell.geom_links
    for q in Q:
        pin.computeCollisions(cell.model, data, gm, gd, q, False)
        expect = {(links[p.first], links[p.second])
                  for p, r in zip(gm.collisionPairs, gd.collisionResults) if r.isCollision()}
        got = checker.colliding_pairs(q)
        assert len(got) == len(set(got))
        assert set(got) == expect, q
        assert bool(got) == checker.in_collision(q)


def test_hull_model_contains_the_meshes(cell):
    """Every mesh vertex lies inside its convex hull (hull ⊇ mesh is what makes the pre-filter exact)."""
    for go_m, go_h in zip(cell.mesh_model.geometryObjects, cell.hull_model.geometryObjects):
        assert go_m.name == go_h.name and go_m.parentJoint == go_h.parentJoint
        assert np.allclose(go_m.placement.homogeneous, go_h.placement.homogeneous)
        g = go_m.geometry
        if not isinstance(g, coal.BVHModelBase):
            continue
        h = go_h.geometry
        assert isinstance(h, coal.ConvexBase)
        V = np.asarray(g.vertices())
        P = np.asarray(h.points())
        # each hull facet plane has every mesh vertex on its inner side
        c = P.mean(axis=0)
        for k in range(h.num_polygons):
            tri = h.polygons(k)
            a, b, d = (P[tri[i]] for i in range(3))
            n = np.cross(b - a, d - a)
            n /= np.linalg.norm(n)
            if np.dot(n, c - a) > 0:
                n = -n
            assert np.max((V - a) @ n) < 1e-9, go_m.name
    assert [tuple((p.first, p.second)) for p in cell.mesh_model.collisionPairs] == \
        [tuple((p.first, p.second)) for p in cell.hull_model.collisionPairs]


def test_answers_do_not_depend_on_query_history(cell, checker):
    """Same q, same answer: in any order, and from a fresh checker (seeded replays rely on this)."""
    from binpick_core.collision.checker import CollisionChecker
    Q = _configs(cell, checker, 0, 0, 3000, seed=4)  # all within ~1e-4 rad of a contact
    fwd = np.array([checker.in_collision(q) for q in Q])
    perm = np.random.default_rng(0).permutation(len(Q))
    back = np.empty_like(fwd)
    back[perm] = [checker.in_collision(Q[i]) for i in perm]
    fresh = CollisionChecker(cell)
    ref = np.array([fresh.mesh_in_collision(q) for q in Q[::-1]])[::-1]
    assert np.array_equal(fwd, back)
    assert np.array_equal(fwd, ref)
    assert 0.3 < fwd.mean() < 0.7


# -- python-fcl cross-check -------------------------------------------------------------------------------

def _fcl_geometry(g):
    if isinstance(g, coal.BVHModelBase):
        V = np.asarray(g.vertices(), float)
        T = np.array([[g.tri_indices(k)[i] for i in range(3)] for k in range(g.num_tris)], dtype=np.int64)
        m = fcl.BVHModel()
        m.beginModel(len(V), len(T))
        m.addSubModel(V, T)
        m.endModel()
        return m
    if isinstance(g, coal.Box):
        return fcl.Box(*(2.0 * np.asarray(g.halfSide)))
    if isinstance(g, coal.Cylinder):
        return fcl.Cylinder(g.radius, 2.0 * g.halfLength)
    if isinstance(g, coal.Sphere):
        return fcl.Sphere(g.radius)
    raise AssertionError(f"no fcl counterpart for {type(g).__name__}")


@pytest.fixture(scope="module")
def fcl_scene(cell):
    gm = cell.mesh_model
    objs = [fcl.CollisionObject(_fcl_geometry(go.geometry), fcl.Transform()) for go in gm.geometryObjects]
    return objs


def _place(cell, objs, q, data, gd):
    pin.updateGeometryPlacements(cell.model, data, cell.mesh_model, gd, q)
    for o, M in zip(objs, gd.oMg):
        o.setTransform(fcl.Transform(np.array(M.rotation), np.array(M.translation)))


def test_fcl_geometry_matches_coal(cell, fcl_scene):
    """Sizes agree with the spec, so the two libraries really test the same objects."""
    by_name = {go.name: i for i, go in enumerate(cell.mesh_model.geometryObjects)}
    for s in list(cell.spec.tool_parts) + list(cell.spec.obstacles) + cell.spec.bin.shapes():
        g = cell.mesh_model.geometryObjects[by_name[s.name]].geometry
        if s.type == "box":
            assert np.allclose(2 * np.asarray(g.halfSide), s.dims)
        elif s.type == "cylinder":
            assert np.isclose(g.radius, s.dims[0]) and np.isclose(2 * g.halfLength, s.dims[1])


def _fcl_pair_hits(cell, objs, q, data, gd, pairs):
    _place(cell, objs, q, data, gd)
    req = fcl.CollisionRequest()
    return np.array([fcl.collide(objs[i], objs[j], req, fcl.CollisionResult()) > 0 for i, j in pairs])


def _pin_pair_hits(cell, q, data, gd):
    pin.computeCollisions(cell.model, data, cell.mesh_model, gd, q, False)
    return np.array([r.isCollision() for r in gd.collisionResults])


def test_fcl_agrees_pair_by_pair(cell, checker, fcl_scene):
    """Uniform and near-scan configurations: python-fcl and the checker give identical answers, pair by pair."""
    Q = _configs(cell, checker, 900, 300, 0, seed=3)
    assert len(Q) >= 1000
    gm = cell.mesh_model
    data, gd = cell.model.createData(), _exact(pin.GeometryData(gm))
    pairs = [(p.first, p.second) for p in gm.collisionPairs]
    links = cell.geom_links
    mismatches, n_hit = [], 0
    for q in Q:
        f = _fcl_pair_hits(cell, fcl_scene, q, data, gd, pairs)
        p = _pin_pair_hits(cell, q, data, gd)
        for k in np.flatnonzero(f != p):
            mismatches.append((q, links[pairs[k][0]], links[pairs[k][1]], bool(f[k])))
        got = checker.colliding_pairs(q)
        assert set(got) == {(links[pairs[k][0]], links[pairs[k][1]]) for k in np.flatnonzero(f)}, q
        n_hit += f.any()
        if f.any() != checker.in_collision(q) or f.any() != checker.mesh_in_collision(q):
            mismatches.append((q, "any", "any", bool(f.any())))
    assert not mismatches, f"{len(mismatches)} fcl/checker disagreements, first: {mismatches[0]}"
    assert 0.2 * len(Q) < n_hit < 0.8 * len(Q)


def test_fcl_agrees_near_contact(cell, checker, fcl_scene):
    """Configurations within ~1e-4 rad of a contact (penetrations/gaps up to ~0.1 mm): the checker agrees with
    python-fcl except inside a ±1e-6 m band where the answer is numerically undefined. (Pinocchio's default
    coal requests missed penetrations of up to 4 mm here.)"""
    Q = _configs(cell, checker, 0, 0, 1200, seed=8)
    gm = cell.mesh_model
    data, gd = cell.model.createData(), _exact(pin.GeometryData(gm))
    ddata, dgd = cell.model.createData(), pin.GeometryData(gm)
    pairs = [(p.first, p.second) for p in gm.collisionPairs]
    n_ambiguous, bad = 0, []
    for q in Q:
        f = _fcl_pair_hits(cell, fcl_scene, q, data, gd, pairs)
        fast = checker.in_collision(q)
        if f.any() == fast:
            continue
        pin.computeDistances(cell.model, ddata, gm, dgd, q)
        d = np.array([r.min_distance for r in dgd.distanceResults])
        if np.all(np.abs(d[f]) <= 1e-6) and np.min(d) > -1e-6:
            n_ambiguous += 1
        else:
            bad.append((q, fast, bool(f.any()), float(d.min())))
    assert not bad, f"{len(bad)} near-contact disagreements with fcl, first: {bad[0]}"
    assert n_ambiguous <= 3


def test_active_pairs_cover_every_robot_obstacle_pair(cell):
    """No robot-vs-scene pair is left unchecked (only static-static pairs are skipped)."""
    obstacles = {o.name for o in cell.spec.obstacles} | {s.name for s in cell.spec.bin.shapes()}
    active = {frozenset((cell.geom_links[p.first], cell.geom_links[p.second]))
              for p in cell.mesh_model.collisionPairs}
    moving = [cell.geom_links[i] for i, go in enumerate(cell.mesh_model.geometryObjects) if go.parentJoint != 0]
    assert "camera_housing" in moving and "suction_cup" in moving and "forearm_link" in moving
    for r in moving:
        for o in obstacles:
            assert frozenset((r, o)) in active, (r, o)


# -- clearance --------------------------------------------------------------------------------------------

def _environment_pairs(cell):
    """Robot–obstacle pairs whose distance can change (the clearance leaves out the constant ones)."""
    obstacles = {o.name for o in cell.spec.obstacles} | {s.name for s in cell.spec.bin.shapes()}
    links = cell.geom_links
    return [(p.first, p.second) for p in cell.mesh_model.collisionPairs
            if (links[p.first] in obstacles) != (links[p.second] in obstacles)
            and not cell.acm.constant_distance(links[p.first], links[p.second])]


def test_constant_distance_pairs_found_by_the_acm_sampling(cell, fcl_scene):
    """shoulder_link–pedestal keeps one distance in every configuration (python-fcl, 200 fresh random ones);
    it is the only constant pair of the default cell, listed in the collision report."""
    from binpick_core.collision.acm import collision_report
    assert set(cell.acm.constant) == {frozenset(("shoulder_link", "pedestal"))}
    d0 = cell.acm.constant[frozenset(("shoulder_link", "pedestal"))]
    assert abs(d0 - 0.02406) < 1e-4
    by = {go.name: i for i, go in enumerate(cell.mesh_model.geometryObjects)}
    i, j = by["shoulder_link_0"], by["pedestal"]
    data, gd = cell.model.createData(), pin.GeometryData(cell.mesh_model)
    rng = np.random.default_rng(11)
    for _ in range(200):
        _place(cell, fcl_scene, rng.uniform(cell.lower, cell.upper), data, gd)
        d = fcl.distance(fcl_scene[i], fcl_scene[j], fcl.DistanceRequest(), fcl.DistanceResult())
        assert abs(d - d0) < 1e-5
    assert "pedestal-shoulder_link 24.06 mm" in collision_report(cell)


def test_clearance_against_fcl_distance(cell, checker, fcl_scene):
    """Clearance = robot-to-environment distance on the meshes, as python-fcl computes it over the same pairs."""
    rng = np.random.default_rng(5)
    gm = cell.mesh_model
    data, gd = cell.model.createData(), pin.GeometryData(gm)
    pairs = _environment_pairs(cell)
    assert 60 < len(pairs) < len(gm.collisionPairs)  # self pairs are not part of it
    n = 0
    while n < 40:
        q = np.clip(cell.scan() + rng.normal(0, 0.4, cell.nq), cell.lower, cell.upper)
        if checker.in_collision(q):
            continue
        n += 1
        _place(cell, fcl_scene, q, data, gd)
        d_fcl = min(fcl.distance(fcl_scene[i], fcl_scene[j], fcl.DistanceRequest(), fcl.DistanceResult())
                    for i, j in pairs)
        exact = checker.clearance(q, exact=True)
        hull = checker.clearance(q)
        assert exact > 0
        assert exact == pytest.approx(d_fcl, abs=2e-5)
        assert hull <= exact + 1e-9  # hull distances are a lower bound


def test_clearance_pruning_is_exact(cell, checker):
    """The bounding-sphere/AABB pruning returns exactly the minimum over all pairs, also in contact (≤ 0) and
    for poses whose nearest pair is far down the bound order; and it ignores the robot's own links."""
    rng = np.random.default_rng(11)
    contact = 0
    for i in range(600):
        q = np.clip(cell.scan() + rng.normal(0, (0.2, 0.6, 1.2)[i % 3], cell.nq), cell.lower, cell.upper)
        exact = i % 4 == 0
        got, ref = checker.clearance(q, exact=exact), checker._clearance_all(q, exact=exact)
        assert got == ref, (q, exact)
        contact += ref <= 0
    assert contact > 10  # the contact branch was exercised
    # a self-collision alone (wrist folded onto the upper arm, far from the scene) leaves the clearance positive
    q = next(q for q in (np.clip(rng.uniform(cell.lower, cell.upper), cell.lower, cell.upper) for _ in range(20000))
             if checker.in_collision(q) and checker.clearance(q, exact=True) > 0.0)
    obstacles = {o.name for o in cell.spec.obstacles} | {s.name for s in cell.spec.bin.shapes()}
    hits = checker.colliding_pairs(q)
    assert hits and not any(a in obstacles or b in obstacles for a, b in hits)


def test_clearance_along_a_motion_is_the_minimum_over_its_states(cell, checker):
    """The batched minimum (one vectorized FK and bound step for all states, used by the clearance objective)
    equals the unpruned per-state minimum; its FK equals pinocchio's."""
    rng = np.random.default_rng(12)
    for i in range(80):
        a, b = (np.clip(cell.scan() + rng.normal(0, 0.6, cell.nq), cell.lower, cell.upper) for _ in range(2))
        Q = a + np.linspace(0.0, 1.0, 2 + i % 20)[:, None] * (b - a)  # 2..21 states: both FK paths
        exact = i % 4 == 0
        ref = min(checker._clearance_all(q, exact=exact) for q in Q)
        assert checker.clearance_along(Q, exact=exact) == pytest.approx(ref, rel=1e-12, abs=1e-15)
    Q = rng.uniform(cell.lower, cell.upper, (20, cell.nq))
    R, t = checker._fk(Q)
    data = cell.model.createData()
    for q, Rq, tq in zip(Q, R, t):
        pin.forwardKinematics(cell.model, data, q)
        for j in range(1, cell.model.njoints):
            assert np.allclose(Rq[j], data.oMi[j].rotation, atol=1e-12)
            assert np.allclose(tq[j], data.oMi[j].translation, atol=1e-12)
