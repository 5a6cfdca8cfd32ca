"""The path certificate on a planned prismatic joint: a hand-made slider (a prismatic carriage carrying a revolute
arm) passing a thin wall beside its rail, which the arm must turn away from. Truth, written apart from
binpick_core: python-fcl's continuous collision (exact for the carriage's translations) and a fine python-fcl
re-check of the mixed motions (states no robot point is more than 0.2 mm apart by this file's own bound)."""

from __future__ import annotations

import fcl
import numpy as np
import pinocchio as pin
import pytest
from test_collision import _fcl_geometry

from binpick_core.cell.build import build_cell
from binpick_core.collision.path_certificate import PathCertifier

SLIDER = """<robot name="slider">
  <link name="base"/>
  <link name="carriage"><collision><geometry><box size="0.1 0.1 0.05"/></geometry></collision></link>
  <link name="arm"><collision><origin xyz="0.15 0 0"/><geometry><box size="0.3 0.04 0.04"/></geometry></collision>
  </link>
  <link name="tip"/>
  <joint name="slide" type="prismatic"><parent link="base"/><child link="carriage"/><origin xyz="0 0 0.5"/>
    <axis xyz="1 0 0"/><limit lower="-0.6" upper="0.6" effort="1" velocity="0.5"/></joint>
  <joint name="turn" type="revolute"><parent link="carriage"/><child link="arm"/><origin xyz="0 0 0.05"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="tip_joint" type="fixed"><parent link="arm"/><child link="tip"/><origin xyz="0.3 0 0"/></joint>
</robot>
"""
ARM_REACH = 0.31  # m: no arm point is farther from the turn axis (|(0.3, 0.02, 0.02)|)
WALL_X = 0.2


@pytest.fixture(scope="module")
def slider(tmp_path_factory):
    d = tmp_path_factory.mktemp("slider")
    (d / "slider.urdf").write_text(SLIDER)
    return build_cell({"name": "slider", "robot": {"urdf": str(d / "slider.urdf"), "base_frame": "base",
                                                   "tip_frame": "tip", "ik": "numeric", "joints": ["slide", "turn"]},
                       "obstacles": [{"name": "wall", "type": "box", "size": [0.01, 0.4, 0.4],
                                      "xyz": [WALL_X, 0.3, 0.55]}],
                       "bin": {"enabled": False}, "scan_configurations": {"s": [-0.3, 1.5708]},
                       "acm": {"samples": 300}}, cache_dir=d)


class Fcl:
    """The cell's geometries as python-fcl objects, placed by pinocchio's FK, on the checker's pairs."""

    def __init__(self, cell, pairs):
        gm = cell.mesh_model
        self.cell, self.pairs = cell, pairs
        self.geoms = [_fcl_geometry(go.geometry) for go in gm.geometryObjects]
        self.objs = [fcl.CollisionObject(g, fcl.Transform()) for g in self.geoms]
        self.data, self.gd = cell.model.createData(), pin.GeometryData(gm)

    def transforms(self, q):
        pin.updateGeometryPlacements(self.cell.model, self.data, self.cell.mesh_model, self.gd, np.asarray(q, float))
        return [fcl.Transform(np.array(M.rotation), np.array(M.translation)) for M in self.gd.oMg]

    def distance(self, q) -> float:
        for o, T in zip(self.objs, self.transforms(q)):
            o.setTransform(T)
        return min(fcl.distance(self.objs[i], self.objs[j], fcl.DistanceRequest(), fcl.DistanceResult())
                   for i, j in self.pairs)

    def translation_collides(self, a, b) -> bool:
        """fcl's continuous collision of the motion a -> b, a translation of every moving geometry."""
        Ta, Tb = self.transforms(a), self.transforms(b)
        for i, j in self.pairs:
            oi, oj = fcl.CollisionObject(self.geoms[i], Ta[i]), fcl.CollisionObject(self.geoms[j], Ta[j])
            res = fcl.ContinuousCollisionResult()
            fcl.continuousCollide(oi, Tb[i], oj, Tb[j], fcl.ContinuousCollisionRequest(), res)
            if res.is_collide:
                return True
        return False

    def fine_collides(self, a, b, step=2e-4) -> bool:
        """Any state of a -> b in collision, at states no point is more than ``step`` apart (by |Δslide| +
        reach·|Δturn|)."""
        n = int(np.ceil((abs(b[0] - a[0]) + ARM_REACH * abs(b[1] - a[1])) / step))
        return any(self.distance(a + t * (b - a)) <= 0 for t in np.linspace(0.0, 1.0, n + 1))


def _segments(cell, fc, n, rng, slide_only):
    """Random segments with both ends free, half of them across the wall's plane with the arm turned towards the
    wall's side at the start."""
    out = []
    while len(out) < n:
        a = rng.uniform(cell.lower, cell.upper)
        if len(out) % 2:
            a[1] = rng.uniform(0.3, 2.8)  # the arm turned towards the wall's side
        b = a.copy()
        b[0] = a[0] + rng.uniform(-0.5, 0.5)
        if len(out) % 2:  # across the wall's plane
            a[0], b[0] = rng.permutation([rng.uniform(-0.5, 0.1), rng.uniform(0.3, 0.6)])
        if not slide_only:
            b[1] = a[1] + rng.uniform(-1.0, 1.0)
        b = np.clip(b, cell.lower, cell.upper)
        if fc.distance(a) > 0 and fc.distance(b) > 0:
            out.append((a, b))
    return out


def test_the_slider_is_planned_on_its_prismatic_joint(slider):
    assert slider.planned_joints == ["slide", "turn"] and slider.upper[0] == pytest.approx(0.6)


def test_prismatic_translations_agree_with_fcl_continuous_collision(slider):
    cert = PathCertifier(make_exact(slider))  # (raised "not revolute" before)
    fc = Fcl(slider, cert.checker.pairs)
    verdicts = {True: 0, False: 0}
    for a, b in _segments(slider, fc, 60, np.random.default_rng(0), slide_only=True):
        free = cert.certify(np.array([a, b]), clearance=False).free
        assert free == (not fc.translation_collides(a, b)), (a, b)
        verdicts[free] += 1
    assert verdicts[True] >= 10 and verdicts[False] >= 10  # both verdicts are seen


def test_mixed_motions_agree_with_a_fine_recheck(slider):
    cert = PathCertifier(make_exact(slider))
    fc = Fcl(slider, cert.checker.pairs)
    verdicts = {True: 0, False: 0}
    for a, b in _segments(slider, fc, 30, np.random.default_rng(1), slide_only=False):
        c = cert.certify(np.array([a, b]), clearance=False)
        if c.free:
            assert not fc.fine_collides(a, b), (a, b)
        else:  # the collision it names is on the segment and real
            t = np.dot(c.collision_at - a, b - a) / np.dot(b - a, b - a)
            np.testing.assert_allclose(c.collision_at, a + t * (b - a), atol=1e-12)
            assert fc.distance(c.collision_at) <= 1e-9
        verdicts[c.free] += 1
    assert verdicts[True] >= 5 and verdicts[False] >= 5


def test_a_jump_through_the_thin_wall_is_refused(slider):
    """Both ends free, the arm (turned towards the wall) passes the 1 cm wall between them."""
    cert = PathCertifier(make_exact(slider))
    a, b = np.array([0.0, 1.5708]), np.array([0.4, 1.5708])
    fc = Fcl(slider, cert.checker.pairs)
    assert fc.distance(a) > 0 and fc.distance(b) > 0 and fc.translation_collides(a, b)
    c = cert.certify(np.array([a, b]), clearance=False)
    assert not c.free and set(c.pair) == {"arm", "wall"}


def test_a_planned_path_of_the_slider_is_certified_and_free(slider):
    """Past the wall with the arm turned towards it at both ends: the arm must turn away, slide and turn back."""
    from binpick_core.planning.planner import PathPlanner, PlanSettings
    pp = PathPlanner(slider, PlanSettings(keep_path=True, time_limit=1.0))
    a = pp.plan_to_configurations([np.array([0.45, 1.5708])], "RRTConnect", "length", 1, slider.scan())
    assert a.outcome == "success", a.message
    assert np.abs(a.path[:, 1] - 1.5708).max() > 0.3  # it turned
    fc = Fcl(slider, pp.checker.pairs)
    assert not any(fc.fine_collides(p, q) for p, q in zip(a.path[:-1], a.path[1:]))


def make_exact(cell):
    from binpick_core.collision.checker import CollisionChecker
    return CollisionChecker(cell)
