"""Eq 8.1–8.3 (geometry.bin_transform, transform_grasp: the one implementation behind ranking and placement) on
corners written down by hand."""

import numpy as np
import pytest

from binpick_core import BinpickError
from binpick_core.geometry import bin_transform, transform_grasp

# a 0.2 × 0.4 m bin, corner 0 at the origin, corner 0 → 1 its short side along base +x
OLD = np.array([[0, 0, 0], [0.2, 0, 0], [0.2, 0.4, 0], [0, 0.4, 0]], float)


def test_minus_90_degrees_by_hand():
    """The old bin turned by −90° about base z, (x, y) → (y, −x), then moved by (0.5, 0.3, 0): its corners are
    (0.5, 0.3), (0.5, 0.1), (0.9, 0.1), (0.9, 0.3). Short sides (0.2, 0, 0) and (0, −0.2, 0): cos α = 0, the
    cross product's z = 0.2·(−0.2) = −0.04 < 0 → α = −90°; p = n_0 − Rz(−90°)·o_0 = (0.5, 0.3, 0). A grasp at
    (0.1, 0.1, 0.03), tool x along base +x, tool z down → (0.1, −0.1) + p = (0.6, 0.2, 0.03), tool x along
    base −y (tool y (0, −1, 0) → (−1, 0, 0)), tool z still down."""
    new = np.array([[0.5, 0.3, 0], [0.5, 0.1, 0], [0.9, 0.1, 0], [0.9, 0.3, 0]])
    tr = bin_transform(OLD, new)
    assert tr["alpha"] == pytest.approx(-np.pi / 2, abs=1e-15) and tr["alpha_deg"] == pytest.approx(-90.0)
    np.testing.assert_allclose(tr["T2"], [[0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], atol=1e-15)
    np.testing.assert_allclose(tr["p"], [0.5, 0.3, 0], atol=1e-15)
    np.testing.assert_allclose(tr["T"], tr["T1"] @ tr["T2"], atol=0)
    assert tr["corner_residual"] < 1e-15
    G = np.array([[1, 0, 0, 0.1], [0, -1, 0, 0.1], [0, 0, -1, 0.03], [0, 0, 0, 1.0]])
    want = np.array([[0, -1, 0, 0.6], [-1, 0, 0, 0.2], [0, 0, -1, 0.03], [0, 0, 0, 1.0]])
    np.testing.assert_allclose(transform_grasp(tr, G), want, atol=1e-15)
    np.testing.assert_allclose(transform_grasp(tr["T"], np.stack([G, G])), [want, want], atol=1e-15)  # batch
    # T_tp^ee acts in the grasp's own frame: 0.1 m along its own z (base −z)
    T4 = np.eye(4)
    T4[2, 3] = 0.1
    np.testing.assert_allclose(transform_grasp(tr, G, T4)[:3, 3], [0.6, 0.2, -0.07], atol=1e-15)


def test_half_turn_by_hand():
    """Turned by 180° and moved to corner 0 = (1, 1, 0.1): cos α = −1, cross product 0 → α = π (not −π);
    Rz(π) = diag(−1, −1, 1), p = (1, 1, 0.1); corner 2 (0.2, 0.4, 0) → (0.8, 0.6, 0.1)."""
    new = np.array([[1, 1, 0.1], [0.8, 1, 0.1], [0.8, 0.6, 0.1], [1, 0.6, 0.1]])
    tr = bin_transform(OLD, new)
    assert tr["alpha"] == pytest.approx(np.pi, abs=1e-15)
    np.testing.assert_allclose(tr["T"][:3, :3], np.diag([-1.0, -1.0, 1.0]), atol=1e-15)
    np.testing.assert_allclose(tr["p"], [1, 1, 0.1], atol=1e-15)
    np.testing.assert_allclose(tr["T"][:3, :3] @ OLD[2] + tr["p"], [0.8, 0.6, 0.1], atol=1e-15)


def test_a_different_bin_gives_its_residual_or_is_refused():
    """New bin 0.2 × 0.5 with the same corner 0: the corner differences are 0, 0, 0.1 and 0.1 along y, so p is
    their mean (0, 0.05, 0) and every corner is 5 cm off (the residual); with a tolerance it is refused."""
    new = np.array([[0, 0, 0], [0.2, 0, 0], [0.2, 0.5, 0], [0, 0.5, 0]], float)
    tr = bin_transform(OLD, new)
    assert tr["alpha"] == 0.0
    np.testing.assert_allclose(tr["p"], [0, 0.05, 0], atol=1e-15)
    assert tr["corner_residual"] == pytest.approx(0.05, abs=1e-15)
    with pytest.raises(BinpickError, match=r"not the same bin moved in the plane \(corners differ by 50.0 mm"):
        bin_transform(OLD, new, tol=1e-3)


def test_bad_bins_are_refused_with_one_line():
    with pytest.raises(BinpickError, match=r"4 inner-bottom corners .* got shape \(3, 3\)"):
        bin_transform(OLD[:3], OLD)
    with pytest.raises(BinpickError, match="short side of a bin has zero length"):
        bin_transform(np.array([[0, 0, 0], [0, 0, 0.2], [0, 0.4, 0.2], [0, 0.4, 0]], float), OLD)
