"""Bin grasp set: size, stable ids, points inside the bin, proper rotations."""

from __future__ import annotations

import numpy as np
import pytest

from binpick_core import BinpickError
from binpick_core.reachability.grasps import DOWN, make_grasp_set, orientation_set

REGION = {"type": "bin", "counts": [14, 20]}


@pytest.fixture(scope="module")
def gs(cell):
    return make_grasp_set(REGION, cell.spec)


def test_size(gs):
    assert len(gs) == 14 * 20 * 27 == 7560
    assert gs.n_points == 280 and gs.n_orientations == 27


def test_ids_are_stable(cell, gs):
    again = make_grasp_set(dict(REGION), cell.spec)
    P1, P2 = gs.poses(range(len(gs))), again.poses(range(len(again)))
    assert np.array_equal(P1, P2)
    # pose(g) is deterministic and poses() is pose() per id
    for g in (0, 1, 26, 27, 4321, 7559):
        assert np.array_equal(gs.pose(g), gs.pose(g)) and np.array_equal(gs.pose(g), P1[g])
    with pytest.raises(IndexError):
        gs.pose(len(gs))


def test_id_layout_by_hand(cell, gs):
    """grasp_id = point_id·27 + orientation_id, point ids row-major over (ix, iy), cell-centred grid."""
    b = cell.spec.bin
    w, l = b.inner
    cx, cy, cz = b.center

    def point(ix, iy):
        return np.array([cx - w / 2 + (ix + 0.5) * w / 14, cy - l / 2 + (iy + 0.5) * l / 20, cz + 0.035])

    R = orientation_set()
    for ix, iy, o in [(0, 0, 0), (0, 1, 5), (1, 0, 26), (13, 19, 13), (7, 3, 0)]:
        g = (ix * 20 + iy) * 27 + o
        T = gs.pose(g)
        assert np.allclose(T[:3, 3], point(ix, iy), atol=1e-12), (ix, iy)
        assert np.allclose(T[:3, :3], R[o], atol=1e-15)
        assert np.array_equal(T[3], [0, 0, 0, 1])
        p, oo = gs.split([g])
        assert p[0] == ix * 20 + iy and oo[0] == o
        assert tuple(gs.points.index[p[0]]) == (ix, iy, 0)
    # orientation (tilt_x 0°, tilt_y 0°, spin 0°) = index (1·3 + 1)·3 + 0 = 12 is straight down
    assert np.allclose(R[12], DOWN)
    assert not np.allclose(R[13], DOWN)


def test_points_strictly_inside_the_bin(cell, gs):
    b = cell.spec.bin
    C = b.corners()
    lo, hi = C[:, :2].min(axis=0), C[:, :2].max(axis=0)
    xy = gs.points.xyz[:, :2]
    assert np.all(xy > lo) and np.all(xy < hi)
    # at least half a grid cell from every wall
    assert np.all(xy - lo >= np.array(b.inner) / np.array([14, 20]) / 2 - 1e-12)
    assert np.all(hi - xy >= np.array(b.inner) / np.array([14, 20]) / 2 - 1e-12)
    assert np.allclose(gs.points.xyz[:, 2], b.center[2] + 0.035)
    assert len(np.unique(gs.points.xyz.round(12), axis=0)) == 280


def test_rotations_are_proper(gs):
    R = gs.rotations
    assert R.shape == (27, 3, 3)
    for r in R:
        assert np.abs(r.T @ r - np.eye(3)).max() < 1e-12
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
        # the approach (tool z) points down, tilted at most 30° about x then 30° about y
        assert r[2, 2] <= -np.cos(np.deg2rad(30)) ** 2 + 1e-12
    assert len(np.unique(R.round(9), axis=0)) == 27


def test_rotated_bin(cell):
    gs = make_grasp_set({"type": "bin", "counts": [3, 4], "yaw": np.pi / 2}, cell.spec)
    c = np.array(cell.spec.bin.center)
    d = gs.points.xyz - c
    w, l = cell.spec.bin.inner
    # bin x (short side) now along base y
    assert np.all(np.abs(d[:, 1]) < w / 2) and np.all(np.abs(d[:, 0]) < l / 2)
    assert np.abs(d[:, 0]).max() > w / 2  # long side really along base x


def test_bad_regions(cell):
    with pytest.raises(BinpickError, match="region.type"):
        make_grasp_set({"type": "sphere"}, cell.spec)
    with pytest.raises(BinpickError, match="region.counts"):
        make_grasp_set({"type": "bin", "counts": [0, 3]}, cell.spec)
    with pytest.raises(BinpickError, match="region.counts"):
        make_grasp_set({"type": "bin", "counts": [3, 3, 3]}, cell.spec)
    with pytest.raises(BinpickError, match="orientations.tilts"):
        make_grasp_set({"type": "bin", "orientations": {"tilts": 2}}, cell.spec)
    with pytest.raises(BinpickError, match="region.boxes"):
        make_grasp_set({"type": "boxes", "boxes": []}, cell.spec)


@pytest.mark.parametrize("region,field", [
    ({"type": "bin", "counts": 14}, "region.counts"),
    ({"type": "bin", "counts": [14.5, 20]}, r"region.counts\[0\]"),
    ({"type": "bin", "counts": [True, 20]}, r"region.counts\[0\]"),  # YAML's yes is not a count
    ({"type": "bin", "height": "low"}, "region.height"),
    ({"type": "bin", "yaw": [0.1]}, "region.yaw"),
    ({"type": "bin", "count": [3, 3]}, "region.count"),
    ({"type": "bin", "orientations": {"tilt_deg": 90}}, "region.orientations.tilt_deg"),
    ({"type": "bin", "orientations": {"tilt": 20}}, "region.orientations.tilt"),
    ({"type": "bin", "orientations": {"spins_deg": ["a"]}}, r"region.orientations.spins_deg\[0\]"),
    ({"type": "boxes", "boxes": [{"lo": [0, 0, 0], "hi": [1, 1, 1], "counts": [2, 2]}]}, r"region.boxes\[0\].counts"),
    ({"type": "boxes", "boxes": [{"lo": [0, 0], "hi": [1, 1, 1], "counts": [2, 2, 2]}]}, r"region.boxes\[0\].lo"),
    ({"type": "boxes", "boxes": [{"lo": [0, 0, 0], "hi": [1, 1, 1], "counts": [2, 2, 2], "offset": [1, 0, 0]}]},
     r"region.boxes\[0\].offset"),
])
def test_every_region_field_is_checked(cell, region, field):
    with pytest.raises(BinpickError, match=f"^{field}: "):
        make_grasp_set(region, cell.spec)


def test_box_grid_includes_corners(cell):
    gs = make_grasp_set({"type": "boxes", "boxes": [{"lo": [0, 0, 0], "hi": [1, 2, 3], "counts": [2, 3, 4]}],
                         "orientations": {"tilts": 1, "spins_deg": [0]}}, cell.spec)
    assert len(gs) == 24
    assert np.allclose(gs.points.xyz[0], [0, 0, 0]) and np.allclose(gs.points.xyz[-1], [1, 2, 3])
    assert np.allclose(gs.points.xyz[1], [0, 0, 1])  # iz fastest
    assert np.allclose(gs.rotations[0], DOWN)
