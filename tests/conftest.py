"""Shared fixtures: ONE default cell per test session (the ACM sampling takes a few seconds)."""

from __future__ import annotations

import numpy as np
import pytest

from binpick_core.cell.build import build_cell
from binpick_core.collision.checker import CollisionChecker


@pytest.fixture(scope="session")
def cell(tmp_path_factory):
    return build_cell(cache_dir=tmp_path_factory.mktemp("acm"))


@pytest.fixture(scope="session")
def checker(cell):
    return CollisionChecker(cell)


@pytest.fixture(scope="session")
def grasps(cell):
    """The thesis's bin grid (14 x 20 points x 27 orientations)."""
    from binpick_core.reachability.grasps import make_grasp_set
    return make_grasp_set({"type": "bin", "counts": [14, 20]}, cell.spec)


@pytest.fixture(scope="session")
def reachable(cell, checker, grasps):
    """A handful of bin grasps spread over the bin that have a collision-free IK branch."""
    from binpick_core.planning.ik import IKSolver
    ik, rng, out = IKSolver(cell, checker), np.random.default_rng(42), []
    for g in rng.permutation(len(grasps)):
        if ik.solve(grasps.pose(g)).valid:
            out.append(int(g))
        if len(out) == 6:
            break
    assert len(out) == 6
    return out


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def angdiff(a, b):
    """Elementwise difference wrapped to [-π, π)."""
    return (np.asarray(a, float) - np.asarray(b, float) + np.pi) % (2 * np.pi) - np.pi


@pytest.fixture(scope="module")
def local_ray():
    """A local Ray with 2 CPUs for one test module (the multi-node test starts its own cluster)."""
    import ray
    ray.shutdown()
    ray.init(address="local", num_cpus=2, include_dashboard=False, configure_logging=False)  # not another's Ray
    yield ray
    ray.shutdown()
