"""Path metrics: joint-space length, waypoint count and execution time (the sweep-radius bounds, the dense
re-check and the clearance along a path are :mod:`binpick_core.collision.sweep_bounds`).

Execution time follows the checked geometric path exactly: collinear waypoints are merged into straight joint
segments and each segment is run rest-to-rest with a synchronized trapezoidal velocity profile under per-joint
velocity and acceleration limits (the standard time-optimal profile for a straight line in joint space).
Stopping at corners is what following a piecewise-linear path *exactly* requires; blending corners (as
MoveIt's parabolic parameterization does) would leave the collision-checked path.
"""

from __future__ import annotations

import math

import numpy as np


def path_length(Q: np.ndarray) -> float:
    """Sum of Euclidean joint-space segment lengths [rad]."""
    Q = np.asarray(Q, float)
    return float(np.linalg.norm(np.diff(Q, axis=0), axis=1).sum()) if len(Q) > 1 else 0.0


def moveit_waypoint_count(length: float, max_extent: float, minimum: int = 10) -> int:
    """MoveIt's interpolateSolution: max(floor(0.5 + length / (extent/100)), minimum_waypoint_count)."""
    return max(int(math.floor(0.5 + length / (max_extent / 100.0))), minimum)


def straight_segments(Q: np.ndarray, tol: float = 1e-9) -> list[np.ndarray]:
    """Merge consecutive collinear, same-direction segments; drop zero-length ones."""
    Q = np.asarray(Q, float)
    keep = [Q[0]]
    for i in range(1, len(Q)):
        if np.linalg.norm(Q[i] - keep[-1]) < tol:
            continue
        if len(keep) >= 2:
            a, b = keep[-1] - keep[-2], Q[i] - keep[-1]
            if np.dot(a, b) > 0 and np.linalg.norm(_perp(a, b)) <= 1e-9 * max(1.0, np.linalg.norm(b)):
                keep[-1] = Q[i]
                continue
        keep.append(Q[i])
    return [keep[i + 1] - keep[i] for i in range(len(keep) - 1)]


def _perp(a, b):
    """Component of b orthogonal to a (any dimension)."""
    na = np.dot(a, a)
    return b - (np.dot(a, b) / na) * a if na > 0 else b


def segment_time(delta: np.ndarray, vmax: np.ndarray, amax: np.ndarray) -> float:
    """Rest-to-rest time along one straight joint segment with a synchronized trapezoid."""
    L = float(np.linalg.norm(delta))
    if L == 0:
        return 0.0
    u = np.abs(delta) / L
    nz = u > 0
    v = float(np.min(vmax[nz] / u[nz]))  # path-speed limit from the most loaded joint
    a = float(np.min(amax[nz] / u[nz]))
    if L >= v * v / a:  # reaches cruise speed
        return L / v + v / a
    return 2.0 * math.sqrt(L / a)


def execution_time(Q, vmax, amax) -> float:
    """Time [s] to execute the waypoint path exactly (see module doc)."""
    vmax = np.broadcast_to(np.asarray(vmax, float), np.asarray(Q).shape[1:])
    amax = np.broadcast_to(np.asarray(amax, float), np.asarray(Q).shape[1:])
    return float(sum(segment_time(d, vmax, amax) for d in straight_segments(Q)))
