"""Automated bin placement (§7.4) on hand-built level maps with known answers; Eq 8.1–8.3 on hand cases;
the keep-away rule; the per-orientation table (Table 7.3 / B.1)."""

import math

import numpy as np
import pyarrow as pa
import pytest

from binpick_core import BinpickError
from binpick_core.cell.build import BinSpec
from binpick_core.reachability.grasps import make_grasp_set
from binpick_core.geometry import bin_transform, transform_grasp
from binpick_core.reachability.orientation_tables import describe_orientations
from binpick_core.reachability.placement import (LevelMap, Placement, best_level, level_averages, orientation_table, place_bin,
                                    place_from_map, rect_distance_to_origin)


FAST = {"step": 0.02, "yaw_step_deg": 10.0}  # coarser search than the default (0.01 m, 5°) keeps the tests quick


def grid_map(fn, x=(0.0, 1.0), y=(-0.6, 0.6), step=0.05):
    xs = np.arange(x[0], x[1] + 1e-9, step)
    ys = np.arange(y[0], y[1] + 1e-9, step)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    return LevelMap.from_points(X.ravel(), Y.ravel(), fn(X, Y).ravel())


def inside(p: Placement, x, y):
    """Is the base-frame point (x, y) inside the placement's inner rectangle?"""
    c, s = math.cos(p.yaw), math.sin(p.yaw)
    dx, dy = x - p.center[0], y - p.center[1]
    u, v = c * dx + s * dy, -s * dx + c * dy
    return abs(u) <= p.inner[0] / 2 + 1e-9 and abs(v) <= p.inner[1] / 2 + 1e-9


def test_single_patch_is_covered_with_the_right_orientation():
    # a 0.32 (x) x 0.44 (y) patch of 100 % at (0.7, 0.2) on a 10 % background: the bin (0.26 x 0.36) fits only
    # with its long side along y (yaw near 0; at ±90° it would not fit)
    lm = grid_map(lambda X, Y: np.where((np.abs(X - 0.7) <= 0.16) & (np.abs(Y - 0.2) <= 0.22), 100.0, 10.0))
    p = place_bin(lm, min_base_distance=0.3, tie_tol=0.0, **FAST)
    assert p.score == pytest.approx(100.0)
    assert abs(p.yaw) <= math.radians(20)
    for cx, cy in p.corners()[:, :2]:
        assert abs(cx - 0.7) <= 0.16 + 1e-9 and abs(cy - 0.2) <= 0.22 + 1e-9
    assert inside(p, 0.7, 0.2)
    # rotated patch (long side along x): the bin turns by 90°
    lm = grid_map(lambda X, Y: np.where((np.abs(X - 0.6) <= 0.22) & (np.abs(Y + 0.2) <= 0.16), 100.0, 10.0))
    p = place_bin(lm, min_base_distance=0.3, tie_tol=0.0, **FAST)
    assert p.score == pytest.approx(100.0) and abs(abs(p.yaw) - math.pi / 2) <= math.radians(20)
    assert inside(p, 0.6, -0.2)


def test_points_method_counts_covered_grid_points():
    lm = grid_map(lambda X, Y: np.where((np.abs(X - 0.7) <= 0.16) & (np.abs(Y - 0.2) <= 0.22), 100.0, 0.0))
    p = place_bin(lm, method="points", tie_tol=0.0, **FAST)
    assert p.score == pytest.approx(100.0) and inside(p, 0.7, 0.2)


def test_keep_away_rule_hard_minimum_distance():
    # the best patch is close to the base: with a 0.5 m minimum it is rejected, the second best wins
    def f(X, Y):
        near = (np.abs(X - 0.35) <= 0.16) & (np.abs(Y) <= 0.22)
        far = (np.abs(X - 0.8) <= 0.16) & (np.abs(Y - 0.3) <= 0.22)
        return np.where(near, 100.0, np.where(far, 80.0, 0.0))
    lm = grid_map(f)
    near = place_bin(lm, min_base_distance=0.1, tie_tol=0.0, **FAST)
    assert near.score == pytest.approx(100.0) and inside(near, 0.35, 0.0)
    far = place_bin(lm, min_base_distance=0.5, tie_tol=0.0, **FAST)
    assert far.score == pytest.approx(80.0) and inside(far, 0.8, 0.3)
    assert far.base_distance >= 0.5 - 1e-9
    assert far.base_distance == pytest.approx(rect_distance_to_origin(far.center, far.yaw, far.inner))
    with pytest.raises(BinpickError, match="min_base_distance"):
        place_bin(lm, min_base_distance=5.0, **FAST)


def test_keep_away_tie_break_moves_the_bin_away_from_the_base():
    # uniform map: every placement scores 100 → the one farthest from the base (the far corner of the map)
    lm = grid_map(lambda X, Y: np.full(X.shape, 100.0), x=(0.0, 1.0), y=(0.0, 1.0))
    p = place_bin(lm, min_base_distance=0.3, **FAST)
    assert p.score == pytest.approx(100.0)
    corners = p.corners()[:, :2]
    assert corners.max() <= 1.0 + 1e-9 and corners.min() >= -1e-9  # whole bin on the map
    # farthest possible nearest point: the rectangle in the corner (1, 1)
    assert max(np.hypot(*c) for c in corners) == pytest.approx(math.sqrt(2), abs=0.02)
    # two equal patches at different distances: the farther one
    def f(X, Y):
        a = (np.abs(X - 0.45) <= 0.16) & (np.abs(Y - 0.3) <= 0.22)
        b = (np.abs(X - 0.8) <= 0.16) & (np.abs(Y - 0.7) <= 0.22)
        return np.where(a | b, 100.0, 0.0)
    p = place_bin(grid_map(f, x=(0.0, 1.0), y=(0.0, 1.0)), min_base_distance=0.1, tie_tol=0.0, **FAST)
    assert p.score == pytest.approx(100.0) and inside(p, 0.8, 0.7)


def test_interpolation_never_extrapolates_and_respects_gaps():
    lm = grid_map(lambda X, Y: 100.0 * X, x=(0.0, 1.0), y=(0.0, 1.0), step=0.5)
    assert lm.interpolate([0.25, 0.75], [0.5, 0.5]) == pytest.approx([25.0, 75.0])
    assert np.isnan(lm.interpolate([1.01], [0.5])[0])
    vals = lm.values.copy()
    vals[2, 2] = np.nan  # an unmapped corner point
    gap = LevelMap(lm.xs, lm.ys, vals)
    assert np.isnan(gap.interpolate([0.9], [0.9])[0]) and np.isfinite(gap.interpolate([0.2], [0.2])[0])


def test_placement_outputs_are_usable_configs():
    lm = grid_map(lambda X, Y: np.where(np.abs(Y) < 0.3, 90.0, 20.0))
    p = place_bin(lm, **FAST)
    region = p.region(counts=(4, 5))
    gs = make_grasp_set(region)  # a valid bin region; its grid points lie inside the new bin, 'height' above it
    for x, y, z in gs.points.xyz:
        assert inside(p, x, y) and z == pytest.approx(p.center[2] + region["height"])
    b = BinSpec.from_dict(p.cell_bin())
    np.testing.assert_allclose(b.corners(), p.corners(), atol=1e-12)
    assert p.center[2] == pytest.approx(lm.z - 0.035)


def test_eq_8_1_to_8_3_rotated_and_shifted_bin():
    cur = BinSpec(center=(0.55, 0.0, -0.035), yaw=0.0)
    new = BinSpec(center=(0.1, 0.6, 0.0), yaw=math.pi / 2)
    tr = bin_transform(cur, new)
    assert tr["alpha"] == pytest.approx(math.pi / 2)
    T = tr["T"]
    np.testing.assert_allclose(T, tr["T1"] @ tr["T2"])
    np.testing.assert_allclose(tr["T2"][:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    mapped = (T[:3, :3] @ cur.corners().T).T + T[:3, 3]
    np.testing.assert_allclose(mapped, new.corners(), atol=1e-12)
    assert tr["corner_residual"] < 1e-12
    # p is the translation between corresponding corners of the rotated current bin and the new bin
    c0 = cur.corners()[0]
    np.testing.assert_allclose(tr["p"], new.corners()[0] - tr["T2"][:3, :3] @ c0, atol=1e-12)
    # hand values: R(90°)·(0.55, 0, -0.035) = (0, 0.55, -0.035) → p = (0.1, 0.05, 0.035)
    np.testing.assert_allclose(tr["p"], [0.1, 0.05, 0.035], atol=1e-12)
    # = new pose · inverse(current pose), and grasps follow the bin (Eq 8.3, TCP poses: T4 = I)
    np.testing.assert_allclose(T, new.pose @ np.linalg.inv(cur.pose), atol=1e-12)
    G = cur.pose @ np.array([[1, 0, 0, 0.05], [0, -1, 0, 0.1], [0, 0, -1, 0.03], [0, 0, 0, 1.0]])
    np.testing.assert_allclose(transform_grasp(tr, G), new.pose @ np.linalg.inv(cur.pose) @ G, atol=1e-12)
    T4 = np.eye(4)
    T4[:3, 3] = [0, 0.06, 0.325]
    np.testing.assert_allclose(transform_grasp(tr, G, T4), T @ G @ T4, atol=1e-12)


def test_eq_8_1_sign_of_the_angle():
    cur = BinSpec(center=(0.5, 0.1, 0.0), yaw=0.4)
    for yaw in (-0.5, 0.0, 0.3, 1.2, -1.5):
        tr = bin_transform(cur, BinSpec(center=(0.6, -0.2, 0.0), yaw=yaw))
        assert tr["alpha"] == pytest.approx(yaw - 0.4, abs=1e-12)
        assert tr["corner_residual"] < 1e-12


def map_table(levels: dict, orientations=3):
    """levels: {iz: (z, fn(x, y, oid) -> bool)} on a 5 x 5 grid, two boxes (x < 0.5 / x >= 0.5)."""
    rows = {k: [] for k in ("planner", "objective", "region", "iz", "ix", "iy", "x", "y", "z", "box",
                            "orientation_id", "reachable")}
    for iz, (z, fn) in levels.items():
        for ix, x in enumerate(np.linspace(0.0, 1.0, 5)):
            for iy, y in enumerate(np.linspace(-0.5, 0.5, 5)):
                for o in range(orientations):
                    for k, v in (("planner", "P"), ("objective", "O"), ("region", "R"), ("iz", iz), ("ix", ix),
                                 ("iy", iy), ("x", x), ("y", y), ("z", z), ("box", int(x >= 0.5)),
                                 ("orientation_id", o), ("reachable", bool(fn(x, y, o)))):
                        rows[k].append(v)
    return pa.table(rows)


def test_best_level_is_the_highest_average_and_placement_uses_it():
    t = map_table({0: (-0.5, lambda x, y, o: o == 0), 1: (0.0, lambda x, y, o: o < 2 or x > 0.4)})
    lv = level_averages(t)
    assert [r["iz"] for r in lv] == [1, 0]  # highest level first
    assert lv[1]["mean"] == pytest.approx(100 / 3)
    assert best_level(t)["iz"] == 1
    p, levels = place_from_map(t, "P", "O", "R", min_base_distance=0.2, tie_tol=0.0, **FAST)
    assert [r["iz"] for r in levels] == [1, 0]
    assert p.level_iz == 1 and p.level_z == 0.0 and p.center[2] == pytest.approx(-0.035)
    assert p.score == pytest.approx(100.0)  # the strip x >= 0.5 is 100 %
    assert p.center[0] >= 0.6


def test_orientation_table_per_box_and_total():
    t = map_table({0: (0.0, lambda x, y, o: (o == 0) or (o == 1 and x >= 0.5))})
    rows, md = orientation_table(t, "P", "O", "R", orientations={"tilt_deg": 30, "tilts": 1,
                                                                  "spins_deg": [0, 120, 240]})
    by = {r["orientation_id"]: r for r in rows}
    assert by[0]["total_pct"] == 100 and by[2]["total_pct"] == 0
    assert by[1]["box0_pct"] == 0 and by[1]["box1_pct"] == 100 and by[1]["total_pct"] == pytest.approx(60)
    assert "| 1 |" in md and "box 1 %" in md


def test_orientation_descriptions_follow_the_grasp_set():
    d = describe_orientations()
    assert len(d) == 27
    gs = make_grasp_set({"type": "bin", "counts": [1, 1]})
    for k, r in enumerate(d):
        np.testing.assert_allclose(r["approach"], gs.rotations[k][:, 2], atol=1e-12)
    straight = [r for r in d if r["tilt_x_deg"] == 0 and r["tilt_y_deg"] == 0]
    assert len(straight) == 3 and all(r["comes"] == "from above" for r in straight)
    # tilted about base y by -30°: approach has +x component, the gripper comes from the -x side
    r = next(r for r in d if r["tilt_x_deg"] == 0 and r["tilt_y_deg"] == -30)
    assert r["approach"][0] > 0 and "-x" in r["comes"]
