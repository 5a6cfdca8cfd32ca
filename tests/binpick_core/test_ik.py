"""IK against pinocchio FK: every branch reproduces the pose, the generating joint vector is found, and an
independent numeric search finds no branch the analytic solver missed."""

from __future__ import annotations

import numpy as np
import pytest

from binpick_core import BinpickError
from binpick_core.planning.ik import IKSolver

from conftest import angdiff


@pytest.fixture(scope="module")
def ik(cell, checker):
    return IKSolver(cell, checker)


@pytest.fixture(scope="module")
def numeric_ik(cell, checker):
    return IKSolver(cell, checker, method="numeric")


def test_ur5_uses_analytic_solver(ik):
    assert ik.method == "analytic"


def test_analytic_branches_reproduce_random_poses(cell, ik):
    rng = np.random.default_rng(2024)
    qs = rng.uniform(cell.lower, cell.upper, (300, cell.nq))
    worst_fk = 0.0
    counts = []
    for q in qs:
        T = cell.tcp_pose(q)
        res = ik.solve(T, check_collision=False)
        assert res.branches, f"no IK branch for the FK pose of q={q}"
        counts.append(len(res.branches))
        for b in res.branches:
            b = np.asarray(b)
            assert b.shape == (cell.nq,)
            assert np.all(b >= cell.lower - 1e-12) and np.all(b <= cell.upper + 1e-12), b
            err = np.abs(cell.tcp_pose(b) - T).max()
            worst_fk = max(worst_fk, err)
            assert err <= 1e-9, f"branch {b} misses the pose of q={q} by {err:.3e}"
        # the joint vector the pose came from is one of the branches (mod 2π)
        d = min(np.abs(angdiff(b, q)).max() for b in res.branches)
        assert d < 1e-7, f"q={q} is not among the {len(res.branches)} branches (closest {d:.3e})"
        # branches are distinct
        B = np.array(res.branches)
        for i in range(len(B)):
            for j in range(i + 1, len(B)):
                assert np.abs(B[i] - B[j]).max() > 1e-9
    assert max(counts) == 8  # generic UR poses have 8 branches
    assert worst_fk <= 1e-9


def test_ik_fk_matches_cell_tcp_pose(cell, ik, rng):
    for q in rng.uniform(cell.lower, cell.upper, (20, cell.nq)):
        assert np.abs(ik.fk(q) - cell.tcp_pose(q)).max() < 1e-12


def test_valid_branches_are_the_collision_free_ones(cell, ik, checker, rng):
    seen_filtered = 0
    for q in rng.uniform(cell.lower, cell.upper, (60, cell.nq)):
        res = ik.solve(cell.tcp_pose(q))
        expect = [b for b in res.branches if not checker.mesh_in_collision(b)]
        assert len(expect) == len(res.valid)
        for a, b in zip(expect, res.valid):
            assert np.array_equal(a, b)
        seen_filtered += len(res.branches) - len(res.valid)
    assert seen_filtered > 0  # the filter was exercised


def test_analytic_is_complete_against_numeric_search(cell, ik, numeric_ik):
    """Damped least squares from many random seeds finds no solution the analytic solver lacks."""
    rng = np.random.default_rng(7)
    for q in rng.uniform(cell.lower, cell.upper, (8, cell.nq)):
        res = ik.solve(cell.tcp_pose(q), check_collision=False)
        sols = numeric_ik.numeric_all(ik.tip_pose(q), q, restarts=24, seed=11)
        assert sols
        for s in sols:
            assert np.abs(ik.tip_pose(s) - ik.tip_pose(q)).max() < 1e-8
            d = min(np.abs(angdiff(s, b)).max() for b in res.branches)
            assert d < 1e-6, f"numeric IK found {s}, not among the analytic branches"


def test_numeric_converges_from_nearby_seed(cell, numeric_ik):
    assert numeric_ik.method == "numeric"
    rng = np.random.default_rng(3)
    qs = rng.uniform(cell.lower * 0.9, cell.upper * 0.9, (60, cell.nq))
    # away from the elbow (q3 = 0) and wrist (sin q5 = 0) singularities, where two branches nearly meet
    qs = qs[(np.abs(np.sin(qs[:, 2])) > 0.3) & (np.abs(np.sin(qs[:, 4])) > 0.3)][:20]
    assert len(qs) == 20
    for q in qs:
        T_tip = numeric_ik.tip_pose(q)
        seed = q + rng.uniform(-0.05, 0.05, cell.nq)
        sol = numeric_ik.numeric(T_tip, seed)
        assert sol is not None, f"numeric IK did not converge near q={q}"
        assert np.abs(numeric_ik.tip_pose(sol) - T_tip).max() <= 1e-9
        assert np.abs(angdiff(sol, q)).max() < 1e-6  # converged to the nearby branch


def test_numeric_solve_returns_exact_branches(cell, numeric_ik):
    rng = np.random.default_rng(4)
    for q in rng.uniform(cell.lower * 0.9, cell.upper * 0.9, (3, cell.nq)):
        T = cell.tcp_pose(q)
        res = numeric_ik.solve(T, ref=q + 0.02, check_collision=False)
        assert res.branches
        for b in res.branches:
            assert np.abs(cell.tcp_pose(b) - T).max() <= 1e-9
        assert min(np.abs(angdiff(b, q)).max() for b in res.branches) < 1e-6


def test_unreachable_pose_has_no_branch(cell, ik):
    T = np.eye(4)
    T[:3, 3] = [3.0, 0.0, 0.0]
    res = ik.solve(T)
    assert res.branches == () and res.outcome == "no_ik"


def test_bad_pose_raises(ik):
    with pytest.raises(BinpickError, match="grasp pose"):
        ik.solve(np.eye(3))
    T = np.eye(4)
    T[0, 3] = np.nan
    with pytest.raises(BinpickError, match="grasp pose"):
        ik.solve(T)
