"""The synthetic detector: reproducible by seed, piles that overlap in height, exposed outward-normal grasps
inside the bin, 100 per quadrant in the seed's order."""

import numpy as np
import pytest

from binpick_core import BinpickError
from binpick_core.cell.build import BinSpec
from binpick_core.ranking.detector import DIAMETER, SyntheticDetector, detect, make_scene
from binpick_core.ranking.grasp_io import QUADRANTS, quadrant_of


@pytest.fixture(scope="module")
def scene():
    return make_scene(7)


@pytest.fixture(scope="module")
def grasps(scene):
    return detect(scene)


def test_reproducible_by_seed(scene, grasps):
    again = make_scene(7)
    assert len(again.parts) == len(scene.parts)
    assert all(np.array_equal(a.center, b.center) and a.standing == b.standing for a, b in zip(scene.parts, again.parts))
    g2 = detect(again)
    assert np.array_equal(g2.d, grasps.d) and np.array_equal(g2.v, grasps.v)
    assert g2.quadrant.tolist() == grasps.quadrant.tolist() and np.array_equal(g2.rank, grasps.rank)
    other = detect(make_scene(8))
    assert other.d.shape != grasps.d.shape or not np.allclose(other.d, grasps.d)
    sd = SyntheticDetector(7).grasps()
    assert np.array_equal(sd.d, grasps.d)


def test_cylinders_lying_and_standing_overlap_in_height():
    scenes = [make_scene(s) for s in range(4)]
    parts = [p for sc in scenes for p in sc.parts]
    assert all(p.radius == pytest.approx(DIAMETER / 2) for p in parts)
    assert any(p.standing for p in parts) and any(not p.standing for p in parts)
    lying_on_top = [p for p in parts if not p.standing and p.center[2] > DIAMETER / 2 + 1e-6]
    assert lying_on_top  # parts rest on other parts
    assert max(sc.heightmap.max() for sc in scenes) > DIAMETER + 0.01
    for sc in scenes:  # inside the bin, under the height cap
        w, l = sc.bin.inner
        assert sc.heightmap.max() <= 0.07 + 1e-9
        for p in sc.parts:
            ends = [p.center + s * p.length / 2 * p.axis for s in (-1, 1)]
            for e in ends:
                assert abs(e[0]) <= w / 2 + 1e-9 and abs(e[1]) <= l / 2 + 1e-9
    # the length is configurable: standing parts are that tall
    sc = make_scene(3, length=0.045, standing_fraction=1.0, n_parts=5)
    assert all(p.length == 0.045 for p in sc.parts)
    standing = [p for p in sc.parts if p.standing]  # the others landed on an uneven support and toppled
    assert len(standing) >= 3 and all(p.center[2] == pytest.approx(0.045 / 2) for p in standing)
    assert sc.heightmap.max() == pytest.approx(0.045)


def test_grasps_per_quadrant_in_the_seeds_order(grasps):
    for q in QUADRANTS:
        sel = grasps.quadrant == q
        assert sel.sum() == 100
        assert sorted(grasps.rank[sel].tolist()) == list(range(1, 101))
        order = np.argsort(grasps.rank[sel])
        score = grasps.extra["score"][sel][order]
        assert np.all(np.diff(score) <= 1e-12)  # best first
    assert quadrant_of(grasps.d, BinSpec()).tolist() == grasps.quadrant.tolist()
    # the score is ½ (v·z_world) + ½ (v·u_camera), camera 0.55 m above the bin centre by default
    cam = np.asarray(BinSpec().center) + [0, 0, 0.55]
    u = (cam - grasps.d) / np.linalg.norm(cam - grasps.d, axis=1, keepdims=True)
    assert np.allclose(grasps.extra["score"], 0.5 * grasps.v[:, 2] + 0.5 * np.einsum("ij,ij->i", grasps.v, u))


def test_grasps_are_exposed_outward_normals_inside_the_bin(scene, grasps):
    b = scene.bin
    local = grasps.d - np.asarray(b.center)  # yaw 0: bin frame = base frame shifted
    w, l = b.inner
    assert np.all(np.abs(local[:, 0]) <= w / 2 - 0.01 + 1e-9) and np.all(np.abs(local[:, 1]) <= l / 2 - 0.01 + 1e-9)
    assert np.allclose(np.linalg.norm(grasps.v, axis=1), 1.0)
    assert np.all(grasps.v[:, 2] > -0.2)  # they face the camera above
    for k in range(0, len(grasps), 7):
        p = scene.parts[grasps.extra["part"][k]]
        rel = local[k] - p.center
        along = rel @ p.axis
        radial = rel - along * p.axis
        kind = grasps.extra["surface"][k]
        if kind == "side":  # on the curved surface, v (up to the 2° noise) points away from the axis
            assert np.linalg.norm(radial) == pytest.approx(p.radius, abs=1e-9)
            assert grasps.v[k] @ radial / p.radius > np.cos(np.radians(10))
        else:  # a flat end: |along| = L/2, v along ±axis
            assert abs(along) == pytest.approx(p.length / 2, abs=1e-9)
            assert abs(grasps.v[k] @ p.axis) > np.cos(np.radians(10))
        # nothing of the pile lies above a top grasp point by more than the height-map resolution
        assert local[k, 2] >= scene.height_at(local[k, :2]) - 0.004 or kind != "top"


def test_rotated_bin_and_camera_and_bad_parameters():
    b = BinSpec(center=(0.5, 0.1, -0.03), yaw=0.5)
    g = detect(make_scene(2, bin_spec=b), per_quadrant=20, camera=(0.5, 0.1, 0.6))
    assert len(g) == 80
    assert quadrant_of(g.d, b).tolist() == g.quadrant.tolist()
    inv = np.linalg.inv(b.pose)
    local = g.d @ inv[:3, :3].T + inv[:3, 3]
    assert np.all(np.abs(local[:, 0]) <= 0.12 + 1e-9) and np.all(np.abs(local[:, 1]) <= 0.17 + 1e-9)
    with pytest.raises(BinpickError, match="detector.length"):
        make_scene(0, length=0.5)
    with pytest.raises(BinpickError, match="detector.n_parts"):
        make_scene(0, n_parts=0)
    with pytest.raises(BinpickError, match="detector.camera"):
        detect(make_scene(0, n_parts=3), camera=(0, 0))
