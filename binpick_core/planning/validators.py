"""OMPL's state-validity and motion checkers of a :class:`~binpick_core.planning.planner.PathPlanner`, at module
level: each is given what it checks with (the planner's collision checker, its joint space) and the
:class:`CheckCount` the planner owns, counts every check it makes there, and the planner reads the count after
``solve`` (``n_checks``, the work budget). Imported with OMPL, when a planner is built (``PlanSettings`` alone
loads no OMPL)."""

from __future__ import annotations

import numpy as np
from ompl import base as ob


class CheckCount:
    """State-validity checks of the current attempt made through Python (the compiled check counts its own in C);
    the planner resets it when an attempt starts."""

    __slots__ = ("n",)

    def __init__(self):
        self.n = 0


class Validity(ob.StateValidityChecker):
    """The exact checker as OMPL's state validity checker (the Python path: without the compiled check; and
    always the clearance objective's, which reads ``clearance``, ``clearance_along`` and ``motion``)."""

    def __init__(self, si, checker, joints, count: CheckCount):
        super().__init__(si)
        self.checker, self.joints, self.count = checker, joints, count

    def isValid(self, s):
        self.count.n += 1
        return not self.checker.in_collision(self.joints.read(s))

    def clearance(self, s):
        return self.checker.clearance(self.joints.read(s))

    def clearance_along(self, Q):  # batched, for the clearance objective
        return self.checker.clearance_along(Q)

    def motion(self, s1, s2):  # (a, b) of a motion, for the clearance objective
        return self.joints.motion(s1, s2)


_ORDERS: dict = {}


def bisection_order(n: int):
    """Interior indices 1..n-1 in bisection order (coarse to fine) like OMPL's DiscreteMotionValidator:
    a colliding stretch is found after few checks."""
    if n not in _ORDERS:
        order, seen, queue = [], set(), [(0, n)]
        while queue:
            lo, hi = queue.pop(0)
            mid = (lo + hi) // 2
            if lo < mid < hi and mid not in seen:
                seen.add(mid)
                order.append(mid)
                queue += [(lo, mid), (mid, hi)]
        _ORDERS[n] = order
    return _ORDERS[n]


class SweptMotionValidator(ob.MotionValidator):
    """Discrete motion check with a Cartesian spacing: states are placed so that no robot point moves more than
    ``swept_mm`` between two checks (joint steps weighted by the sweep radii), instead of a fixed joint-space
    resolution that lets the far-out tool jump through thin bin walls."""

    def __init__(self, si, checker, joints, count: CheckCount, radii, swept_mm: float):
        super().__init__(si)
        self.checker, self.joints, self.count = checker, joints, count
        self.radii, self.step = radii, max(swept_mm, 1e-3) / 1000.0

    def checkMotion(self, s1, s2, *_):
        a, b = self.joints.motion(s1, s2)
        self.count.n += 1
        if self.checker.in_collision(b):
            return False
        n = int(np.ceil(float(self.radii @ np.abs(b - a)) / self.step))
        for k in bisection_order(n):
            self.count.n += 1
            if self.checker.in_collision(a + (k / n) * (b - a)):
                return False
        return True


class CertifiedMotionValidator(ob.MotionValidator):
    """A motion is valid iff its certificate holds: the repaired path then passes the path check. OMPL's discrete
    check at the space's resolution runs first (``refute``): a state it finds in collision refutes the motion at
    a fraction of a certificate's cost (most motions the repair tries collide; measured in
    docs/performance.md)."""

    def __init__(self, si, checker, joints, count: CheckCount, certifier):
        super().__init__(si)
        self.checker, self.joints, self.count, self.certifier = checker, joints, count, certifier
        self.space, self.refute = si.getStateSpace(), True

    def checkMotion(self, s1, s2, *_):
        n = self.space.validSegmentCount(s1, s2)
        self.count.n += n  # the work a discrete check of the motion is (the budget's unit)
        a, b = self.joints.motion(s1, s2)
        if self.refute and self.checker.motion_in_collision(a, b, n):
            return False
        return self.certifier.certify(np.array([a, b]), clearance=False).free
