"""OMPL's state space of a cell's joints, and q (the cell's joint vector) in and out of its states.

``continuous``: how a continuous joint (the cell's :attr:`~binpick_core.cell.build.Cell.continuous`, planned over
the whole turn) is planned. ``bounds``: one RealVectorStateSpace of every joint, the continuous ones bounded to
[-π, π] (a path never passes through ±π). ``so2``: a CompoundStateSpace of a RealVectorStateSpace of the other
joints and one SO2StateSpace per continuous joint, so a path may turn through ±π the short way. OMPL's compound
distance is the sum of its components' (the Euclidean distance of the bounded joints plus each continuous joint's
angle), as MoveIt's joint-model state space sums its joints' distances; the planners' nearest neighbours and
ranges follow it. Motions are checked at ``planning.resolution`` in joint space either way
(:meth:`JointSpace.set_resolution`). Measured against each other on the Kinova cell in
docs/bring-your-own-cell.md (benchmarks/bench_continuous.py).

Paths leave OMPL as joint vectors whose continuous joints are unwrapped (:meth:`JointSpace.unwrap`): each step is
OMPL's interpolation, the shortest arc, so the straight segments the path certificate, the path length and the
execution time read are the motion the robot makes (a joint there may leave [-π, π]; its FK is periodic).
"""

from __future__ import annotations

import math

import numpy as np

CONTINUOUS = ("bounds", "so2")


class JointSpace:
    """The state space of ``cell``'s joints under ``continuous`` (module doc) and the q <-> state conversions.
    ``layout``: per q index the (component, index) the state holds it at — index -1 for an SO2 component's
    single value — or None for a plain RealVectorStateSpace (the compiled check reads states through it)."""

    def __init__(self, cell, continuous: str = "bounds"):
        from ompl import base as ob
        self.nq = nq = cell.nq
        self.circle = tuple(cell.continuous) if continuous == "so2" else ()
        self.line = [i for i in range(nq) if i not in self.circle]  # q indices of the RealVector component
        rv = ob.RealVectorStateSpace(len(self.line)) if self.line else None
        if rv is not None:
            bounds = ob.RealVectorBounds(len(self.line))
            for k, j in enumerate(self.line):
                bounds.setLow(k, float(cell.lower[j]))
                bounds.setHigh(k, float(cell.upper[j]))
            rv.setBounds(bounds)
        if not self.circle:
            self.space, self.layout = rv, None
            return
        self.space = ob.CompoundStateSpace()
        self._parts = [rv] if rv is not None else []  # (the compound keeps raw pointers: keep them alive)
        if rv is not None:
            self.space.addSubspace(rv, 1.0)
        for _ in self.circle:
            self._parts.append(ob.SO2StateSpace())
            self.space.addSubspace(self._parts[-1], 1.0)
        first = 1 if rv is not None else 0
        layout = [None] * nq
        for k, j in enumerate(self.line):
            layout[j] = (0, k)
        for k, j in enumerate(self.circle):
            layout[j] = (first + k, -1)
        self.layout = layout
        self._first = first
        self._line = np.array(self.line, int)
        self._circle = np.array(self.circle, int)

    def set_resolution(self, si, resolution: float) -> None:
        """OMPL's discrete motion checks of ``si`` at most ``resolution`` [rad] apart in joint space (Euclidean).
        A compound space counts a motion's segments per component (the most of any): each component's are
        ``resolution`` / √(components) long, so that a step of all of them is still within ``resolution``."""
        si.setStateValidityCheckingResolution(resolution / self.space.getMaximumExtent())
        if self.layout is not None:
            step = resolution / math.sqrt(len(self._parts))
            for part in self._parts:
                part.setLongestValidSegmentFraction(step / part.getMaximumExtent())

    def read(self, s) -> np.ndarray:
        """q of OMPL state ``s``."""
        if self.layout is None:
            return np.array(s[0:self.nq])
        q = np.empty(self.nq)
        if self.line:
            q[self._line] = s[0][0:len(self.line)]
        for k, j in enumerate(self.circle):
            q[j] = s[self._first + k].value
        return q

    def write(self, s, q) -> None:
        """Set OMPL state ``s`` to ``q`` (continuous joints wrapped into [-π, π))."""
        if self.layout is None:
            s[0:self.nq] = [float(x) for x in q]
            return
        if self.line:
            s[0][0:len(self.line)] = [float(q[j]) for j in self.line]
        for k, j in enumerate(self.circle):
            s[self._first + k].value = float(wrap(q[j]))

    def motion(self, s1, s2):
        """(a, b): the q of two states such that the straight segment a -> b is OMPL's interpolation."""
        a, b = self.read(s1), self.read(s2)
        return a, self.toward(a, b)

    def toward(self, a, b) -> np.ndarray:
        """``b`` with each continuous joint moved by whole turns to within π of ``a`` (the shortest arc)."""
        if not self.circle:
            return b
        b = np.array(b, float)
        c = self._circle
        b[c] = a[c] + wrap(b[c] - a[c])
        return b

    def unwrap(self, Q) -> np.ndarray:
        """Waypoints (n × nq) with every step of a continuous joint the shortest arc (module doc)."""
        Q = np.array(Q, float)
        if self.circle:
            c = self._circle
            Q[:, c] = Q[0, c] + np.concatenate([np.zeros((1, len(c))), np.cumsum(wrap(np.diff(Q[:, c], axis=0)),
                                                                                  axis=0)])
        return Q

    def wrapped(self, q) -> np.ndarray:
        """``q`` with its continuous joints back in [-π, π)."""
        q = np.array(q, float)
        if self.circle:
            q[self._circle] = wrap(q[self._circle])
        return q

    def projection(self, joints):
        """OMPL's orthogonal projection on the q indices ``joints`` (KPIECE, SBL). On a compound space it is a
        Python one (the bindings' evaluators read a RealVector state) whose cell sizes OMPL infers by sampling
        (``inferCellSizes``: the bindings set no cell-size vector), where the RealVector one takes a 20th of each
        joint's range."""
        from ompl import base as ob
        joints = [int(j) for j in joints]
        if self.layout is None:
            return ob.RealVectorOrthogonalProjectionEvaluator(self.space, joints)
        where = [self.layout[j] for j in joints]

        class Orthogonal(ob.ProjectionEvaluator):
            def getDimension(self):
                return len(joints)

            def defaultCellSizes(self):
                pass  # (none: inferred)

            def project(self, s, out):
                for k, (c, i) in enumerate(where):
                    out[k] = s[c].value if i < 0 else s[c][i]
        return Orthogonal(self.space)


def wrap(x):
    """Angles into [-π, π)."""
    return (np.asarray(x, float) + np.pi) % (2 * np.pi) - np.pi
