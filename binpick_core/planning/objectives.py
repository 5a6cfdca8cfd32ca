"""Optimization objectives by name, faithful to OMPL's C++ definitions (ompl/base/objectives/).

The ompl 2.0.1 Python bindings expose PathLength and StateCostIntegral but not MaximizeMinClearance (a
MinimaxObjective) nor MechanicalWork, so those two are re-implemented here as Python subclasses that OMPL
calls from C++. Note what OMPL's defaults imply: MechanicalWork's state cost is the constant 1, so its motion
cost is ``pathLengthWeight · distance``, and StateCostIntegral's state cost is also 1 (a trapezoid integral of 1
is the segment length): both rank paths exactly as path length does, as they did in the thesis's MoveIt runs.
"""

from __future__ import annotations

import math

import numpy as np

from .. import BinpickError

MECHANICAL_WORK_PATH_LENGTH_WEIGHT = 0.00001  # OMPL's default pathLengthWeight


def _ob():
    from ompl import base as ob
    return ob


def _make_classes():
    ob = _ob()

    class MaximizeMinClearanceObjective(ob.OptimizationObjective):
        """OMPL MinimaxObjective + MaximizeMinClearanceObjective: a path's cost is its worst (smallest)
        state clearance along the discretized motion; larger is better. OMPL discretizes at the space's valid
        segment count; we use the segment MoveIt used in the thesis (0.01 × the maximum extent) rather than our
        5× finer collision resolution, which would make every cost evaluation 5× dearer for the same objective."""

        def __init__(self, si, checker=None):
            super().__init__(si)
            self._si = si
            # (the Python checker: when OMPL checks states through the compiled check, si's checker is OMPL's
            # wrapper of it, which has no clearance)
            self._checker = checker if checker is not None else si.getStateValidityChecker()
            self._segment = 0.01 * si.getStateSpace().getMaximumExtent()
            self._memo = {}  # motion → cost: one objective per attempt, and the simplifier re-costs segments
            self.setCostThreshold(ob.Cost(math.inf))

        def stateCost(self, s):
            return ob.Cost(self._checker.clearance(s))

        def isCostBetterThan(self, c1, c2):
            return c1.value() > c2.value()

        def identityCost(self):
            return ob.Cost(math.inf)

        def infiniteCost(self):
            return ob.Cost(-math.inf)

        def combineCosts(self, c1, c2):
            return c2 if self.isCostBetterThan(c1, c2) else c1

        def motionCost(self, s1, s2):
            """OMPL's MinimaxObjective::motionCost: the worst state cost over the interior states j/nd and s2
            (s1 is left out: it ends the previous motion). Exact repeats are answered from the memo: OMPL's
            partialShortcutPath re-costs the same path segments at every step (29–40 % of the calls)."""
            space = self._si.getStateSpace()
            n = space.getDimension()
            motion = getattr(self._checker, "motion", None)  # our checker: the joint vectors of any space
            a, b = motion(s1, s2) if motion is not None else (np.array(s1[0:n]), np.array(s2[0:n]))
            key = a.tobytes() + b.tobytes()
            if key in self._memo:
                return ob.Cost(self._memo[key])
            nd = int(math.ceil(space.distance(s1, s2) / self._segment))
            along = getattr(self._checker, "clearance_along", None)
            if along is not None:  # our checker: the whole motion in one batched call, same value
                t = np.arange(1, nd) / max(nd, 1)
                worst = along(np.vstack([a + t[:, None] * (b - a), b]))  # = RealVectorStateSpace.interpolate
            else:
                worst, test = self.stateCost(s2).value(), self._si.allocState()
                for j in range(1, nd):
                    space.interpolate(s1, s2, j / nd, test)
                    worst = min(worst, self.stateCost(test).value())
            self._memo[key] = worst
            return ob.Cost(worst)

    class MechanicalWorkOptimizationObjective(ob.OptimizationObjective):
        """OMPL MechanicalWorkOptimizationObjective with its default constant state cost."""

        def __init__(self, si, path_length_weight=MECHANICAL_WORK_PATH_LENGTH_WEIGHT):
            super().__init__(si)
            self._si = si
            self.w = path_length_weight

        def stateCost(self, s):
            return ob.Cost(1.0)

        def motionCost(self, s1, s2):
            positive = max(self.stateCost(s2).value() - self.stateCost(s1).value(), 0.0)
            return ob.Cost(positive + self.w * self._si.distance(s1, s2))

    return MaximizeMinClearanceObjective, MechanicalWorkOptimizationObjective


_CLASSES = None


def _classes():
    global _CLASSES
    if _CLASSES is None:
        _CLASSES = _make_classes()
    return _CLASSES


def _length(si, checker=None):
    return _ob().PathLengthOptimizationObjective(si)


def _clearance(si, checker=None):
    return _classes()[0](si, checker)


def _work(si, checker=None):
    return _classes()[1](si)


def _statecost(si, checker=None):
    # MoveIt enables motion-cost interpolation for this objective.
    return _ob().StateCostIntegralObjective(si, True)


OBJECTIVES = {"length": _length, "clearance": _clearance, "work": _work, "statecost": _statecost}


def make_objective(name: str, si, checker=None):
    """``checker``: the state validity checker whose clearances the ``clearance`` objective uses (default:
    ``si``'s)."""
    try:
        factory = OBJECTIVES[name]
    except KeyError:
        raise BinpickError(f"objective: unknown objective {name!r}; choose one of {sorted(OBJECTIVES)}") from None
    return factory(si, checker)
