"""Objectives on a tiny 2-D OMPL space with a clearance we define, against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from binpick_core import BinpickError
from binpick_core.planning.objectives import MECHANICAL_WORK_PATH_LENGTH_WEIGHT, make_objective

ob = pytest.importorskip("ompl.base")


class _Space:
    """[0,1]² with clearance = f(state); keeps every OMPL object alive."""

    def __init__(self, clearance):
        self.space = ob.RealVectorStateSpace(2)
        b = ob.RealVectorBounds(2)
        b.setLow(0.0)
        b.setHigh(1.0)
        self.space.setBounds(b)
        self.bounds = b
        self.si = ob.SpaceInformation(self.space)
        f = clearance

        class Validity(ob.StateValidityChecker):
            def isValid(self, s):
                return True

            def clearance(self, s):
                return float(f(s[0], s[1]))

        self.validity = Validity(self.si)
        self.si.setStateValidityChecker(self.validity)
        self.si.setup()
        self.states = []

    def state(self, x, y):
        s = self.si.allocState()
        s[0], s[1] = x, y
        self.states.append(s)
        return s


@pytest.fixture(scope="module")
def xspace():
    return _Space(lambda x, y: x)


@pytest.fixture(scope="module")
def vspace():
    return _Space(lambda x, y: abs(x - 0.5))


def test_length(xspace):
    o = make_objective("length", xspace.si)
    s1, s2 = xspace.state(0.1, 0.2), xspace.state(0.4, 0.6)
    assert o.motionCost(s1, s2).value() == pytest.approx(0.5, abs=1e-15)
    assert o.combineCosts(ob.Cost(0.5), ob.Cost(0.25)).value() == pytest.approx(0.75)
    assert o.isCostBetterThan(ob.Cost(0.2), ob.Cost(0.3))


def test_work_is_weighted_distance(xspace):
    o = make_objective("work", xspace.si)
    assert MECHANICAL_WORK_PATH_LENGTH_WEIGHT == 1e-5
    for (a, b) in [((0.1, 0.2), (0.4, 0.6)), ((0.9, 0.9), (0.0, 0.0)), ((0.3, 0.3), (0.3, 0.3))]:
        s1, s2 = xspace.state(*a), xspace.state(*b)
        d = math.dist(a, b)
        assert o.motionCost(s1, s2).value() == pytest.approx(1e-5 * d, rel=1e-12, abs=1e-20)
        assert o.stateCost(s1).value() == 1.0
    # summed like path length, smaller is better
    assert o.combineCosts(ob.Cost(2e-5), ob.Cost(3e-5)).value() == pytest.approx(5e-5)
    assert o.isCostBetterThan(ob.Cost(1e-5), ob.Cost(2e-5))


def test_statecost_is_trapezoid_of_one(xspace):
    o = make_objective("statecost", xspace.si)
    for (a, b) in [((0.1, 0.2), (0.4, 0.6)), ((0.0, 0.0), (1.0, 1.0)), ((0.5, 0.5), (0.51, 0.5))]:
        s1, s2 = xspace.state(*a), xspace.state(*b)
        assert o.stateCost(s1).value() == 1.0
        assert o.motionCost(s1, s2).value() == pytest.approx(math.dist(a, b), rel=1e-12)


def test_clearance_linear(xspace):
    o = make_objective("clearance", xspace.si)
    s1, s2 = xspace.state(0.7, 0.1), xspace.state(0.2, 0.9)
    assert o.stateCost(s1).value() == pytest.approx(0.7)
    assert o.motionCost(s1, s2).value() == pytest.approx(0.2)  # linear: the smaller end
    # reversed, the smaller end is the start, which OMPL's minimax leaves out: the first interior state counts
    nd = math.ceil(math.dist((0.7, 0.1), (0.2, 0.9)) / (0.01 * math.sqrt(2.0)))
    assert o.motionCost(s2, s1).value() == pytest.approx(0.2 + 0.5 / nd, rel=1e-9)


def test_clearance_memo_answers_repeats_without_evaluating_again():
    calls = []
    space = _Space(lambda x, y: calls.append(x) or x)
    o = make_objective("clearance", space.si)
    s1, s2 = space.state(0.7, 0.1), space.state(0.2, 0.9)
    first = o.motionCost(s1, s2).value()
    n = len(calls)
    assert n > 10  # the segment's states were evaluated
    assert o.motionCost(s1, s2).value() == first and len(calls) == n  # the repeat came from the memo
    o.motionCost(s2, s1)  # the reverse motion is another motion (its start is left out, not its end)
    assert len(calls) > n
    assert make_objective("clearance", space.si).motionCost(s1, s2).value() == first  # a fresh objective agrees


def test_clearance_minimum_over_the_discretized_segment(vspace):
    o = make_objective("clearance", vspace.si)
    s1, s2 = vspace.state(0.1, 0.3), vspace.state(0.9, 0.3)
    # OMPL's segment count: ceil(d / (resolution 0.01 · max extent √2))
    nd = math.ceil(0.8 / (0.01 * math.sqrt(2.0)))
    assert nd == 57 == vspace.space.validSegmentCount(s1, s2)
    # interior states x_j = 0.1 + 0.8 j/57; the closest to 0.5 are j = 28, 29 at distance 0.4/57
    expected = 0.4 / 57
    assert o.motionCost(s1, s2).value() == pytest.approx(expected, rel=1e-9)
    # both end states have clearance 0.4: the minimum really comes from the interior
    assert o.stateCost(s1).value() == pytest.approx(0.4) and o.stateCost(s2).value() == pytest.approx(0.4)
    # a short segment with one piece: only its end state counts
    a, b = vspace.state(0.495, 0.3), vspace.state(0.503, 0.3)
    assert vspace.space.validSegmentCount(a, b) == 1
    assert o.motionCost(a, b).value() == pytest.approx(0.003)
    assert o.motionCost(b, a).value() == pytest.approx(0.005)


def test_clearance_cost_algebra(xspace):
    o = make_objective("clearance", xspace.si)
    c1, c2 = ob.Cost(0.3), ob.Cost(0.1)
    assert o.isCostBetterThan(c1, c2) and not o.isCostBetterThan(c2, c1)  # larger clearance is better
    assert o.combineCosts(c1, c2).value() == 0.1 and o.combineCosts(c2, c1).value() == 0.1  # the worse one
    assert o.identityCost().value() == math.inf  # combine(identity, c) = c
    assert o.combineCosts(o.identityCost(), c1).value() == 0.3
    assert o.infiniteCost().value() == -math.inf
    assert o.isCostBetterThan(c2, o.infiniteCost())


def test_unknown_objective(xspace):
    with pytest.raises(BinpickError, match="objective") as e:
        make_objective("speed", xspace.si)
    assert "speed" in str(e.value)
