"""Map query and re-ranking on hand-built maps where the right answer is known: φ1-then-φ2 matching, ties,
∞ last, trust flags, the §9.2 joint match, Eq 8.1–8.3 against a hand-computed case, the geodesic distance,
frame completion, grasp files (good and bad) and the CLI."""

import csv
import math

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from binpick_core import BinpickError
from binpick_core.cell.build import BinSpec, CellSpec
from binpick_core.reachability.grasps import DOWN, orientation_set, rot_x, rot_y, rot_z
from binpick_core.reachability.map import (ReachabilityMap, geodesic_distance, load_map, match_scan, matrix_to_quat,
                              quat_angle, quat_to_matrix)
from binpick_core.ranking.grasp_io import complete_frames, quadrant_of
from binpick_core.ranking.ranker import (Grasps, Ranker, RankSettings, bin_transform, rank, read_grasps,
                                  transform_grasps)
from results.rank import main as rank_main

INF = math.inf


def hand_map(points, rots, reachable, phi, index=None, extra=None, planner="P"):
    """A map table: test grasp id = point · len(rots) + orientation; phi: (n_points·n_rots, 3), NaN if unreachable."""
    P, M = len(points), len(rots)
    n = P * M
    pid, oid = np.divmod(np.arange(n), M)
    xyz = np.asarray(points, float)[pid]
    q = matrix_to_quat(np.asarray(rots, float)[oid])
    phi = np.asarray(phi, float).reshape(n, 3)
    reach = np.asarray(reachable, bool).reshape(n)
    idx = np.zeros((P, 3), int) if index is None else np.asarray(index, int)
    cols = {"planner": [planner] * n, "objective": ["O"] * n, "region": ["R"] * n, "grasp_id": np.arange(n),
            "point_id": pid, "orientation_id": oid, "ix": idx[pid, 0], "iy": idx[pid, 1], "iz": idx[pid, 2],
            "box": np.zeros(n, int), "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
            "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3], "reachable": reach,
            "phi3": phi[:, 0], "phi4": phi[:, 1], "phi5": phi[:, 2],
            "cost": np.where(reach, phi.sum(1), np.inf)}
    cols.update(extra or {})
    return pa.table(cols)


def pose(p, R):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


ROTS3 = [DOWN, rot_x(0.5) @ DOWN, rot_y(0.5) @ DOWN]


def two_point_map():
    """Points A = (0, 0, 0) [grid 0,0] and B = (0.1, 0, 0) [grid 1,0]; 3 orientations each.
    A: o0 reachable cost 0.6, o1 reachable 0.3, o2 unreachable; B: all reachable, costs 0.9, 0.1, 0.2."""
    phi = [[0.2, 0.2, 0.2], [0.1, 0.1, 0.1], [np.nan] * 3,
           [0.3, 0.3, 0.3], [0.0, 0.05, 0.05], [0.1, 0.05, 0.05]]
    reach = [True, True, False, True, True, True]
    return ReachabilityMap.from_table(hand_map([[0, 0, 0], [0.1, 0, 0]], ROTS3, reach, phi,
                                               index=[[0, 0, 0], [1, 0, 0]]))


# ---- geodesic distance ------------------------------------------------------------------------------------
def test_geodesic_distance_known_rotations():
    I = np.eye(3)
    assert geodesic_distance(I, I) == pytest.approx(0.0, abs=1e-15)
    assert geodesic_distance(rot_z(np.pi / 2), I) == pytest.approx(np.pi / 2, abs=1e-15)
    assert geodesic_distance(rot_x(np.pi), I) == pytest.approx(np.pi, abs=1e-15)
    assert geodesic_distance(DOWN, I) == pytest.approx(np.pi, abs=1e-15)  # DOWN is a half turn about x
    # relative, symmetric and independent of a common left factor
    A = rot_x(0.3) @ rot_y(-0.7)
    assert geodesic_distance(A @ rot_z(0.4), A) == pytest.approx(0.4, abs=1e-14)
    assert geodesic_distance(rot_y(1.1), rot_x(0.2)) == pytest.approx(geodesic_distance(rot_x(0.2), rot_y(1.1)))
    # tiny angles keep their digits (arccos of the trace would lose them)
    assert geodesic_distance(rot_z(1e-9), I) == pytest.approx(1e-9, rel=1e-6)
    assert geodesic_distance(rot_z(np.pi - 1e-9), I) == pytest.approx(np.pi - 1e-9, abs=1e-12)


def test_geodesic_distance_is_the_norm_of_the_matrix_logarithm(rng):
    from scipy.linalg import logm
    R = quat_to_matrix(rng.normal(size=(20, 4)))
    for a, b in zip(R[:10], R[10:]):
        L = np.real(logm(a @ b.T))
        assert geodesic_distance(a, b) == pytest.approx(np.linalg.norm(L, 2), abs=1e-7)  # 2-norm, Eq 8.8
    # the quaternion form used inside the index agrees
    assert np.allclose(quat_angle(matrix_to_quat(R[:10]), matrix_to_quat(R[10:])), geodesic_distance(R[:10], R[10:]),
                       atol=1e-12)
    assert np.allclose(quat_to_matrix(matrix_to_quat(R)), R, atol=1e-12)


# ---- matching ---------------------------------------------------------------------------------------------
def test_match_nearest_point_first_then_orientation():
    m = two_point_map()
    # both points hold the same 3 orientations; the position picks the point, then the rotation the orientation
    T = [pose([0.03, 0, 0], rot_x(0.45) @ DOWN),  # A, o1: φ2 = 0.05
         pose([0.07, 0, 0], rot_y(0.3) @ DOWN),   # B, o2: φ2 = 0.2 (o0 would be 0.3)
         pose([0.049, 0.0, 0.0], DOWN)]            # A (4.9 vs 5.1 cm), o0 exactly
    mt = m.match(np.array(T)[:, :3, 3], np.array(T)[:, :3, :3])
    assert mt.grasp_id.tolist() == [1, 5, 0]
    assert mt.phi1 == pytest.approx([0.03, 0.03, 0.049])
    assert mt.phi2 == pytest.approx([0.05, 0.2, 0.0], abs=1e-12)
    ref = match_scan(m, np.array(T)[:, :3, 3], np.array(T)[:, :3, :3])
    assert ref.grasp_id.tolist() == [1, 5, 0]


def test_position_wins_over_orientation_in_the_thesis_match():
    """Sequential (thesis): a grasp nearer A matches A although B's test grasp is cheaper; the joint match
    trades φ1 against φ2 only, never against the cost."""
    phi = [[0.5] * 3] * 2 + [[0.0] * 3] * 2
    m = ReachabilityMap.from_table(hand_map([[0, 0, 0], [0.1, 0, 0]], [DOWN, rot_x(1.0) @ DOWN], [True] * 4, phi,
                                            index=[[0, 0, 0], [1, 0, 0]]))
    T = np.array([pose([0.04, 0, 0], rot_x(0.9) @ DOWN)])
    s = Ranker(m, estimate="nearest").score_poses(T)
    assert s.grasp_id.tolist() == [1] and s.phi2[0] == pytest.approx(0.1)
    # joint: both points hold the same rotations, so φ2 ties and φ1 decides: still A
    s = Ranker(m, estimate="nearest", chi=1.0, psi=1.0, tolerance=0.2).score_poses(T)
    assert s.grasp_id.tolist() == [1]


def test_joint_match_trades_distance_against_rotation():
    """A holds only DOWN, B only a 1-rad tilt. A grasp 4 cm from A, 6 cm from B, tilted 1 rad: the thesis takes A
    (φ2 = 1); the joint match with ψ takes B (φ2 = 0) when ψ·1/π > χ·(0.06 − 0.04)/φ1_max."""
    rows = hand_map([[0, 0, 0], [0.1, 0, 0]], [DOWN, rot_x(1.0) @ DOWN], [True] * 4,
                    [[0.1] * 3, [0.9] * 3, [0.9] * 3, [0.2] * 3], index=[[0, 0, 0], [1, 0, 0]])
    keep = pa.array([True, False, False, True])  # A: o0 only; B: o1 only (grasp ids 0 and 3)
    m = ReachabilityMap.from_table(rows.filter(keep))
    T = np.array([pose([0.04, 0, 0], rot_x(1.0) @ DOWN)])
    assert Ranker(m, estimate="nearest").score_poses(T).grasp_id.tolist() == [0]
    s = Ranker(m, estimate="nearest", chi=1.0, psi=1.0, tolerance=0.1).score_poses(T)
    assert s.grasp_id.tolist() == [3]
    # hand-computed J' = χ·φ1/φ1_max + ψ·φ2/π + α·φ3 + β·φ4 + δ·φ5 = 0.06/0.1 + 0 + 0.6
    assert s.cost[0] == pytest.approx(0.6 + 0.6) and s.match_cost[0] == pytest.approx(0.6)
    # a small ψ does not pay for the extra 2 cm: A again (0.4 + 1/π·0.1 < 0.6)
    assert Ranker(m, estimate="nearest", chi=1.0, psi=0.1, tolerance=0.1).score_poses(T).grasp_id.tolist() == [0]
    # explicit sequential match with χ, ψ: the thesis's match, with the extended cost
    s = Ranker(m, estimate="nearest", chi=1.0, psi=1.0, tolerance=0.1, match="sequential").score_poses(T)
    assert s.grasp_id.tolist() == [0] and s.cost[0] == pytest.approx(0.4 + 1.0 / np.pi + 0.3)


def test_ties_go_to_the_lower_point_and_the_lower_grasp_id():
    m = two_point_map()
    # exactly half-way between A and B: point A (lower id); rotation half-way between o1 (x +0.5) and o0
    T = np.array([pose([0.05, 0, 0], rot_x(0.25) @ DOWN)])
    for s in (m.match(T[:, :3, 3], T[:, :3, :3]), match_scan(m, T[:, :3, 3], T[:, :3, :3])):
        assert s.grasp_id.tolist() == [0]
        assert s.phi2[0] == pytest.approx(0.25)


def test_costs_ties_keep_detector_order_and_unreachable_last():
    m = two_point_map()
    d = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.0, 0, 0], [0.1, 0, 0], [0.0, 0.0, 0.0]])
    R = [rot_y(0.5) @ DOWN, rot_x(0.5) @ DOWN, rot_x(0.5) @ DOWN, rot_x(0.5) @ DOWN, DOWN]
    # grasp 0 → A o2 (unreachable), 1 → B o1 (0.1), 2 → A o1 (0.3), 3 → B o1 (0.1, tie with 1), 4 → A o0 (0.6)
    v = -np.array([r[:, 2] for r in R])  # outward normal = −(tool z)
    s = Ranker(m, estimate="nearest").score_poses(np.array([pose(p, r) for p, r in zip(d, R)]))
    assert s.grasp_id.tolist() == [2, 4, 1, 4, 0]
    assert s.reachable.tolist() == [False, True, True, True, True]
    assert s.cost[0] == INF and s.cost[1] == pytest.approx(0.1) and s.cost[4] == pytest.approx(0.6)
    g = Grasps.from_arrays(d, v, rank=[1, 2, 3, 4, 5])
    r = Ranker(m, estimate="nearest").rank(g, scores=s)  # scored from the exact poses above
    assert r.order.tolist() == [1, 3, 2, 4, 0]  # ties 1, 3 in detector order; ∞ last
    assert r.new_rank.tolist() == [1, 2, 3, 4, 5]
    assert r.grasps.rank.tolist() == [2, 4, 3, 5, 1]
    # two unreachable grasps stay in detector order at the end
    s2 = Ranker(m, estimate="nearest").score_poses(np.array([pose(d[0], R[0]), pose(d[1], R[1]), pose(d[0], R[0])]))
    r2 = Ranker(m, estimate="nearest").rank(Grasps.from_arrays(d[:3], v[:3], rank=[3, 1, 2]), scores=s2)
    assert r2.order.tolist() == [1, 2, 0]


def test_thesis_costs_are_the_maps_costs_and_the_order_is_algorithm_7(rng):
    """χ = ψ = 0: J equals the map's cost of the matched test grasp, and the order is a stable sort on it."""
    from binpick_core.reachability.grasps import make_grasp_set
    gs = make_grasp_set({"type": "bin", "counts": [4, 5], "height": 0.035})
    n = len(gs)
    phi = rng.uniform(0, 1, (n, 3))
    reach = rng.uniform(size=n) < 0.7
    phi[~reach] = np.nan
    pid, oid = gs.split(np.arange(n))
    q = matrix_to_quat(gs.rotations[oid])
    xyz = gs.points.xyz[pid]
    t = pa.table({"grasp_id": np.arange(n), "orientation_id": oid, "ix": gs.points.index[pid, 0],
                  "iy": gs.points.index[pid, 1], "iz": gs.points.index[pid, 2], "box": np.zeros(n, int),
                  "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2],
                  "qw": q[:, 3], "reachable": reach, "phi3": phi[:, 0], "phi4": phi[:, 1], "phi5": phi[:, 2],
                  "cost": np.where(reach, phi.sum(1), np.inf)})
    m = ReachabilityMap.from_table(t)
    b = BinSpec()
    k = 200
    local = np.column_stack([rng.uniform(-0.12, 0.12, k), rng.uniform(-0.17, 0.17, k), rng.uniform(0.0, 0.07, k)])
    d = local + np.asarray(b.center)
    v = np.column_stack([rng.normal(0, 0.3, k), rng.normal(0, 0.3, k), np.ones(k)])
    g = Grasps.from_arrays(d, v)
    r = Ranker(m, estimate="nearest", untrusted="keep").rank(g)
    T = g.poses()
    ref = match_scan(m, T[:, :3, 3], T[:, :3, :3])
    assert np.array_equal(Ranker(m, estimate="nearest").score(g).grasp_id, ref.grasp_id)  # the index = the scan over all grasps
    J = t["cost"].to_numpy()[ref.row]
    expect = sorted(range(k), key=lambda i: (J[i], i))  # Algorithm 7: sort on J, ∞ last (stable)
    assert r.order.tolist() == expect
    assert np.allclose(r.scores.cost[np.isfinite(r.scores.cost)], J[expect][np.isfinite(J[expect])])


def test_index_equals_scan_on_grid_points_and_random_poses(rng):
    """Exact grid positions and orientations (many exact ties in φ1) and random poses: same match."""
    from binpick_core.reachability.grasps import make_grasp_set
    gs = make_grasp_set({"type": "boxes", "boxes": [{"lo": [0, -0.2, -0.2], "hi": [0.4, 0.2, 0.2],
                                                     "counts": [3, 3, 3]}]})
    n = len(gs)
    pid, oid = gs.split(np.arange(n))
    q = matrix_to_quat(gs.rotations[oid])
    xyz = gs.points.xyz[pid]
    t = pa.table({"grasp_id": np.arange(n), "ix": gs.points.index[pid, 0], "iy": gs.points.index[pid, 1],
                  "iz": gs.points.index[pid, 2], "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "qx": q[:, 0],
                  "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3], "reachable": np.ones(n, bool),
                  "phi3": np.zeros(n), "phi4": np.zeros(n), "phi5": np.zeros(n)})
    m = ReachabilityMap.from_table(t)
    mid = (xyz[:-1] + xyz[1:]) / 2  # mid-points between neighbours: exact φ1 ties
    P = np.concatenate([xyz, mid, rng.uniform([-0.1, -0.3, -0.3], [0.5, 0.3, 0.3], (100, 3))])
    R = np.concatenate([gs.rotations[oid], gs.rotations[oid[:-1]], quat_to_matrix(rng.normal(size=(100, 4)))])
    a, b = m.match(P, R), match_scan(m, P, R)
    assert np.array_equal(a.grasp_id, b.grasp_id)
    assert np.allclose(a.phi1, b.phi1) and np.allclose(a.phi2, b.phi2, atol=1e-9)
    assert np.array_equal(a.grasp_id[:n], np.arange(n))  # every test grasp matches itself


def test_flags_outside_region_and_beyond_tolerance():
    # a 2 × 2 grid with 0.1 m steps: region x, y ∈ [−0.05, 0.15]
    pts = [[0, 0, 0], [0, 0.1, 0], [0.1, 0, 0], [0.1, 0.1, 0]]
    m = ReachabilityMap.from_table(hand_map(pts, [DOWN], [True] * 4, [[0.1] * 3, [0.2] * 3, [0.3] * 3, [0.4] * 3],
                                            index=[[0, 0, 0], [0, 1, 0], [1, 0, 0], [1, 1, 0]]))
    assert m.has_region
    P = np.array([[0.0, 0.0, 0.0],     # on a test point
                  [0.16, 0.1, 0.0],    # outside the region (x > 0.15), φ1 = 0.06 < tolerance
                  [0.05, 0.05, 0.09],  # inside in xy, 9 cm above: φ1 > 0.1
                  [0.1, 0.12, 0.0]])   # fine
    v = np.tile([0, 0, 1.0], (4, 1))
    g = Grasps.from_arrays(P, v, rank=[1, 2, 3, 4])
    r = Ranker(m, estimate="nearest", tolerance=0.1)
    s = r.score(g)
    assert s.outside_region.tolist() == [False, True, False, False]
    assert s.beyond_tolerance.tolist() == [False, False, True, False]
    assert s.trusted.tolist() == [True, False, False, True]
    assert s.reachable.all() and s.grasp_id.tolist() == [0, 3, 0, 3]
    out = r.rank(g)  # demote (default): trusted by cost first, then the untrusted by cost
    assert out.order.tolist() == [0, 3, 2, 1]
    assert Ranker(m, estimate="nearest", tolerance=0.1, untrusted="keep").rank(g).order.tolist() == [0, 2, 1, 3]
    dr = Ranker(m, estimate="nearest", tolerance=0.1, untrusted="drop").rank(g)
    assert dr.order.tolist() == [0, 3] and sorted(dr.dropped.tolist()) == [1, 2]
    # the optional angle tolerance
    s = Ranker(m, estimate="nearest", tolerance=1.0, angle_tolerance=0.1).score_poses(np.array([pose(P[0], rot_x(0.2) @ DOWN)]))
    assert s.beyond_tolerance.tolist() == [True]


def test_region_of_a_bin_map_is_the_inner_bottom():
    from binpick_core.reachability.grasps import make_grasp_set
    b = BinSpec(center=(0.5, 0.1, -0.03), yaw=0.4)
    gs = make_grasp_set({"type": "bin", "counts": [3, 4], "orientations": {"tilts": 1, "spins_deg": [0]}},
                        type("C", (), {"bin": b})())
    n = len(gs)
    q = matrix_to_quat(gs.rotations[np.zeros(n, int)])
    xyz = gs.points.xyz
    m = ReachabilityMap.from_table(pa.table({
        "grasp_id": np.arange(n), "ix": gs.points.index[:, 0], "iy": gs.points.index[:, 1], "iz": gs.points.index[:, 2],
        "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3],
        "reachable": np.ones(n, bool), "phi3": np.zeros(n), "phi4": np.zeros(n), "phi5": np.zeros(n)}))
    local = np.array([[0.129, 0.179, 0.0], [-0.129, -0.179, 0.05], [0.131, 0.0, 0.0], [0.0, -0.181, 0.0]])
    world = local @ b.pose[:3, :3].T + b.pose[:3, 3]
    assert m.inside(world).tolist() == [True, True, False, False]


def test_hand_built_map_without_grid_columns_has_no_region_and_only_the_tolerance():
    t = hand_map([[0, 0, 0], [0.3, 0.1, 0]], [DOWN], [True, False], [[0.1] * 3, [np.nan] * 3])
    t = t.drop(["ix", "iy", "iz"])
    m = ReachabilityMap.from_table(t)
    assert not m.has_region
    s = Ranker(m, estimate="nearest", tolerance=0.05).score_poses(np.array([pose([5.0, 0, 0], DOWN), pose([0.31, 0.1, 0], DOWN)]))
    assert s.outside_region.tolist() == [False, False] and s.beyond_tolerance.tolist() == [True, False]
    assert s.reachable.tolist() == [False, False]
    assert s.grasp_id.tolist() == [1, 1]


def test_weights_and_map_groups():
    t1 = hand_map([[0, 0, 0]], [DOWN], [True], [[0.1, 0.2, 0.4]], planner="A")
    t2 = hand_map([[0, 0, 0]], [DOWN], [False], [[np.nan] * 3], planner="B")
    t = pa.concat_tables([t1, t2]).replace_schema_metadata({"weights": '{"alpha": 2, "beta": 1, "delta": 0}'})
    with pytest.raises(BinpickError, match=r"planners \['A', 'B'\]"):
        ReachabilityMap.from_table(t)
    with pytest.raises(BinpickError, match="no rows for planner='C'"):
        ReachabilityMap.from_table(t, planner="C")
    m = ReachabilityMap.from_table(t, planner="A")
    T = np.array([pose([0, 0, 0], DOWN)])
    assert Ranker(m, estimate="nearest").score_poses(T).cost[0] == pytest.approx(2 * 0.1 + 0.2)  # the map's weights
    assert Ranker(m, estimate="nearest", alpha=1.0, delta=1.0).score_poses(T).cost[0] == pytest.approx(0.7)
    assert Ranker(ReachabilityMap.from_table(t, planner="B"), estimate="nearest").score_poses(T).cost[0] == INF
    with pytest.raises(BinpickError, match="ranking.chi"):
        RankSettings(chi=-1)
    with pytest.raises(BinpickError, match="ranking.untrusted"):
        RankSettings(untrusted="ignore")
    for field in ("chi", "alpha", "angle_tolerance", "phi1_max", "candidates", "tolerance"):  # YAML's `yes` is a bool
        with pytest.raises(BinpickError, match=f"ranking.{field}: "):
            RankSettings(**{field: True})


# ---- frames, transforms -----------------------------------------------------------------------------------
def test_frame_completion_rule():
    T = complete_frames([[0.5, 0, 0]], [[0, 0, 1.0]])[0]
    assert np.allclose(T[:3, :3], DOWN)  # straight down = the test grasps' orientation 12 (tilt 0, spin 0)
    assert np.allclose(T[:3, :3], orientation_set()[12])
    v = np.array([[0.3, -0.2, 0.9], [1.0, 0, 0], [-1.0, 1e-7, 0], [0, 1.0, 0.0]])
    T = complete_frames(np.zeros((4, 3)), v)
    for k in range(4):
        R = T[k, :3, :3]
        assert np.allclose(R.T @ R, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
        assert np.allclose(R[:, 2], -v[k] / np.linalg.norm(v[k]))  # z = −v
    x, z = T[0, :3, 0], T[0, :3, 2]  # x = base x projected on the plane ⊥ z: in span(base x, z), towards base x
    assert x @ np.cross(z, [1.0, 0, 0]) == pytest.approx(0.0, abs=1e-12) and x[0] > 0
    assert np.allclose(T[1, :3, 0], [0, 1, 0]) and np.allclose(T[2, :3, 0], [0, 1, 0], atol=1e-6)  # x ∥ v: base y
    assert np.allclose(T[3, :3, 0], [1, 0, 0])


def test_bin_transform_hand_computed():
    """Old bin: centre (0.40, 0.20, 0.00), yaw 0; new: centre (0.55, 0.00, −0.035), yaw 90°. Eq 8.1: the short
    sides are (0.26, 0, 0) and (0, 0.26, 0): cos α = 0 and the cross product is +z → α = +90°.
    Old corner 0 = (0.40 − 0.13, 0.20 − 0.18, 0) = (0.27, 0.02, 0); Rz(90°) of it = (−0.02, 0.27, 0).
    New corner 0 = (0.55, 0, −0.035) + Rz(90°)(−0.13, −0.18, 0) = (0.55 + 0.18, −0.13, −0.035) = (0.73, −0.13, −0.035).
    p = (0.73 + 0.02, −0.13 − 0.27, −0.035) = (0.75, −0.40, −0.035).
    A grasp at (0.50, 0.25, 0.02) approaching along base +x → Rz(90°)·(0.50, 0.25, 0.02) + p =
    (−0.25 + 0.75, 0.50 − 0.40, 0.02 − 0.035) = (0.50, 0.10, −0.015), approaching along base +y."""
    old, new = BinSpec(center=(0.40, 0.20, 0.0), yaw=0.0), BinSpec(center=(0.55, 0.0, -0.035), yaw=np.pi / 2)
    T = bin_transform(old, new)
    assert np.allclose(T[:3, :3], rot_z(np.pi / 2), atol=1e-12)
    assert np.allclose(T[:3, 3], [0.75, -0.40, -0.035], atol=1e-12)
    Tg = pose([0.50, 0.25, 0.02], rot_y(np.pi / 2))  # tool z = base +x
    Tn = transform_grasps([Tg], old, new)[0]
    assert np.allclose(Tn[:3, 3], [0.50, 0.10, -0.015], atol=1e-12)
    assert np.allclose(Tn[:3, 2], [0, 1, 0], atol=1e-12)
    # the same through corners given as arrays, and T_tp^ee post-multiplied (acts in the grasp's own frame)
    T_tp = pose([0, 0, 0.1], np.eye(3))
    Tn2 = transform_grasps([Tg], old.corners(), new.corners(), T_tp_ee=T_tp)[0]
    assert np.allclose(Tn2[:3, 3], [0.50, 0.20, -0.015], atol=1e-12)  # 0.1 further along its own z (= base +y)
    # the bin frames agree: the grasp sits at the same place in the bin
    assert np.allclose(np.linalg.inv(new.pose) @ Tn, np.linalg.inv(old.pose) @ Tg, atol=1e-12)
    # negative angle and the d/v form
    g = Grasps.from_arrays([[0.50, 0.25, 0.02]], [[-1.0, 0, 0]])
    g2 = g.transformed(new, old)
    assert np.allclose(bin_transform(new, old)[:3, :3], rot_z(-np.pi / 2), atol=1e-12)
    back = g.transformed(old, new).transformed(new, old)
    assert np.allclose(back.d, g.d) and np.allclose(back.v, g.v)
    assert g2.d.shape == (1, 3)
    with pytest.raises(BinpickError, match="not the same bin"):
        bin_transform(old, BinSpec(inner=(0.3, 0.4)))


def test_quadrants():
    b = BinSpec(center=(0.55, 0.0, -0.035), yaw=0.0)
    pts = np.array([[0.6, 0.1, 0], [0.5, 0.1, 0], [0.6, -0.1, 0], [0.5, -0.1, 0]])
    assert quadrant_of(pts, b).tolist() == ["NE", "NW", "SE", "SW"]
    b90 = BinSpec(center=(0.55, 0.0, -0.035), yaw=np.pi / 2)  # bin x = base y, bin y = −base x
    assert quadrant_of(np.array([[0.5, 0.1, 0]]), b90).tolist() == ["NE"]


# ---- grasp files and the CLI ---------------------------------------------------------------------------------
def write_csv(path, rows, header=("quadrant", "rank", "dx", "dy", "dz", "vx", "vy", "vz")):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return str(path)


GOOD = [["NE", 1, 0.6, 0.1, 0.0, 0, 0, 1], ["NE", 2, 0.6, 0.05, 0.0, 0.1, 0, 1], ["SW", 1, 0.5, -0.1, 0.0, 0, 0, 1]]


@pytest.mark.parametrize("bad, message", [
    (["NE", 3, 0.6, "nan", 0.0, 0, 0, 1], r"row 3 \(line 4\): d \(grasp point\) must be 3 finite numbers"),
    (["NE", 3, 0.6, 0.1, 0.0, "inf", 0, 1], r"row 3 \(line 4\): v \(approach vector\) must be 3 finite"),
    (["NE", 3, 0.6, 0.1, 0.0, 0, 0, 0], r"row 3 \(line 4\): v \(approach vector\) has zero length"),
    (["NE", 3, 0.6, 0.1, 0.0, 0, 1], r"row 3 \(line 4\): has 7 fields, the header has 8"),
    (["NE", 3, 0.6, "x", 0.0, 0, 0, 1], r"row 3 \(line 4\): d \(grasp point\) must be 3 numbers, got 'x'"),
    (["NN", 3, 0.6, 0.1, 0.0, 0, 0, 1], r"row 3 \(line 4\): quadrant 'NN' is not one of"),
    (["NE", 2, 0.6, 0.1, 0.0, 0, 0, 1], r"row 3 \(line 4\): rank 2 repeats .*row 2 \(line 3\) in quadrant NE"),
    (["NE", 0.5, 0.6, 0.1, 0.0, 0, 0, 1], r"row 3 \(line 4\): rank must be an integer ≥ 1"),
])
def test_bad_grasp_files_give_one_clear_error_naming_the_row(tmp_path, bad, message):
    p = write_csv(tmp_path / "g.csv", GOOD[:2] + [bad])
    with pytest.raises(BinpickError, match=message):
        read_grasps(p)


def test_bad_grasp_arrays_and_files(tmp_path):
    with pytest.raises(BinpickError, match=r"row 1: d \(grasp point\) must be 3 numbers.*expected \(n, 3\)"):
        Grasps.from_arrays([[0, 0]], [[0, 0]])
    with pytest.raises(BinpickError, match=r"row 2: v \(approach vector\) must be 3 numbers"):
        Grasps.from_arrays([[0, 0, 0], [0, 0, 0]], [[0, 0, 1], [0, 1]])
    with pytest.raises(BinpickError, match="d has 2 rows but v has 1"):
        Grasps.from_arrays([[0, 0, 0], [0, 0, 0]], [[0, 0, 1]])
    with pytest.raises(BinpickError, match=r"row 2: v \(approach vector\) has zero length"):
        Grasps.from_arrays([[0, 0, 0], [0, 0, 0]], [[0, 0, 1], [0, 0, 0]])
    with pytest.raises(BinpickError, match=r"missing column\(s\) \['vz'\]"):
        read_grasps(write_csv(tmp_path / "m.csv", [r[:-1] for r in GOOD], header=("quadrant", "rank", "dx", "dy",
                                                                                   "dz", "vx", "vy")))
    with pytest.raises(BinpickError, match="unknown file type"):
        read_grasps(write_csv(tmp_path / "g.txt", GOOD))
    with pytest.raises(BinpickError, match="does not exist"):
        read_grasps(tmp_path / "none.csv")
    with pytest.raises(BinpickError, match="holds no grasp rows"):
        read_grasps(write_csv(tmp_path / "empty.csv", []))
    # Parquet with list columns: a wrong length names the row
    pq.write_table(pa.table({"d": [[0.6, 0.1, 0.0], [0.6, 0.1]], "v": [[0, 0, 1.0], [0, 0, 1.0]]}), tmp_path / "b.parquet")
    with pytest.raises(BinpickError, match=r"b.parquet row 2: d must be a list of 3 numbers"):
        read_grasps(tmp_path / "b.parquet")
    pq.write_table(pa.table({"dx": [0.6, None], "dy": [0.1, 0.1], "dz": [0.0, 0.0], "vx": [0.0, 0.0],
                             "vy": [0.0, 0.0], "vz": [1.0, 1.0]}), tmp_path / "n.parquet")
    with pytest.raises(BinpickError, match=r"n.parquet row 2: d \(grasp point\) must be 3 finite numbers"):
        read_grasps(tmp_path / "n.parquet")


def test_grasp_files_csv_and_parquet_read_the_same(tmp_path):
    a = read_grasps(write_csv(tmp_path / "g.csv", GOOD))
    cols = list(zip(*GOOD))
    pq.write_table(pa.table({"quadrant": list(cols[0]), "rank": list(cols[1]),
                             "d": [list(map(float, r[2:5])) for r in GOOD], "v": [list(map(float, r[5:8])) for r in GOOD]}),
                   tmp_path / "g.parquet")
    b = read_grasps(tmp_path / "g.parquet")
    assert np.allclose(a.d, b.d) and np.allclose(a.v, b.v)
    assert a.quadrant.tolist() == b.quadrant.tolist() == ["NE", "NE", "SW"] and a.rank.tolist() == [1, 2, 1]
    # no quadrant and no rank columns: file order, quadrants from the bin
    c = read_grasps(write_csv(tmp_path / "h.csv", [r[2:] for r in GOOD], header=("dx", "dy", "dz", "vx", "vy", "vz")))
    assert c.quadrant is None and c.rank.tolist() == [1, 2, 3]
    c = c.with_quadrants(BinSpec())
    assert c.quadrant.tolist() == ["NE", "NE", "SW"] and c.rank.tolist() == [1, 2, 1]


def _map_file(tmp_path):
    """A 2 × 2 map in the default bin (with the config metadata the CLI uses for quadrants and --from-bin)."""
    import json
    b = BinSpec()
    local = np.array([[-0.065, -0.09, 0.035], [-0.065, 0.09, 0.035], [0.065, -0.09, 0.035], [0.065, 0.09, 0.035]])
    pts = local + np.asarray(b.center)
    t = hand_map(pts, [DOWN], [True, True, False, True], [[0.1] * 3, [0.2] * 3, [np.nan] * 3, [0.05] * 3],
                 index=[[0, 0, 0], [0, 1, 0], [1, 0, 0], [1, 1, 0]])
    from binpick_core.typed import to_dict
    cfg = {"cell": to_dict(CellSpec.default()), "regions": {"R": {"type": "bin", "counts": [2, 2], "height": 0.035}}}
    t = t.replace_schema_metadata({"config": json.dumps(cfg), "weights": json.dumps({"alpha": 1, "beta": 1, "delta": 1})})
    pq.write_table(t, tmp_path / "map.parquet")
    return str(tmp_path / "map.parquet")


def test_cli_reranks_csv_and_parquet(tmp_path, capsys):
    mp = _map_file(tmp_path)
    c = np.asarray(BinSpec().center)
    rows = [["NE", 1, *(c + [0.06, 0.08, 0.035]), 0, 0, 1],   # → point (+,+): cost 0.15
            ["NE", 2, *(c + [0.07, 0.10, 0.035]), 0, 0, 1],   # same point, same cost: keeps detector order
            ["SE", 1, *(c + [0.06, -0.08, 0.035]), 0, 0, 1],  # → (+,−): unreachable
            ["SE", 2, *(c + [0.125, -0.01, 0.035]), 0, 0, 1],  # → (+,−) too (nearest): unreachable
            ["NW", 1, *(c + [-0.06, 0.1, 0.035]), 0, 0, 1],
            ["SW", 1, *(c + [-0.06, -0.1, 0.035]), 0, 0, 1]]
    g = write_csv(tmp_path / "g.csv", rows)
    assert rank_main(["--map", mp, "--grasps", g, "--out", str(tmp_path / "o.csv"), "--goal-check", "off",
                      "--estimate", "nearest"]) == 0
    assert "re-ranked 6 of 6 grasps" in capsys.readouterr().err
    with open(tmp_path / "o.csv") as f:
        out = list(csv.DictReader(f))
    assert [(r["quadrant"], r["new_rank"], r["detector_rank"]) for r in out] == [
        ("NW", "1", "1"), ("NE", "1", "1"), ("NE", "2", "2"), ("SW", "1", "1"), ("SE", "1", "1"), ("SE", "2", "2")]
    assert out[4]["cost"] == "inf" and out[4]["reachable"] == "False" and out[4]["goal"] == "unchecked"
    # the goal check (default: the map carries its cell): the grasps' own poses, straight down in the bin, are
    # free goals of the default cell but the one 5 mm from the +x wall (the gripper foot hits it): unreachable,
    # last; the other SE one keeps no map cost (its test grasp is unreachable)
    assert rank_main(["--map", mp, "--grasps", g, "--out", str(tmp_path / "o2.csv"), "--estimate", "nearest"]) == 0
    assert "goal check on" in capsys.readouterr().err
    with open(tmp_path / "o2.csv") as f:
        out2 = list(csv.DictReader(f))
    assert [r["goal"] for r in out2] == ["ok"] * 5 + ["goal_in_collision"]
    assert [r["reachable"] for r in out2] == ["True"] * 5 + ["False"]
    assert (out2[5]["dx"], out2[5]["dy"]) == (str(c[0] + 0.125), str(c[1] - 0.01))
    assert out2[4]["map_reachable"] == "False" and out2[4]["cost"] == "inf"
    assert float(out[1]["cost"]) == pytest.approx(0.15) and int(out[1]["matched_grasp_id"]) == 3
    assert rank_main(["--map", mp, "--grasps", g, "--out", str(tmp_path / "o.parquet"), "--chi", "1", "--psi", "1",
                      "--alpha", "2"]) == 0
    t = pq.read_table(tmp_path / "o.parquet")
    assert t.num_rows == 6 and {"phi1", "phi2", "phi3", "phi4", "phi5", "trusted"} <= set(t.column_names)
    # --from-bin: grasps detected in a bin 10 cm further along −x move by +10 cm
    moved = [[r[0], r[1], r[2] - 0.1, r[3], r[4], *r[5:]] for r in rows]
    g2 = write_csv(tmp_path / "g2.csv", moved)
    assert rank_main(["--map", mp, "--grasps", g2, "--out", str(tmp_path / "o2.csv"), "--estimate", "nearest",
                      "--from-bin", f"{c[0] - 0.1},{c[1]},{c[2]},0"]) == 0
    with open(tmp_path / "o2.csv") as f:
        out2 = list(csv.DictReader(f))
    assert [r["matched_grasp_id"] for r in out2] == [r["matched_grasp_id"] for r in out]
    assert float(out2[1]["dx"]) == pytest.approx(float(out[1]["dx"]))


def test_cli_errors_exit_2_and_write_nothing(tmp_path, capsys):
    mp = _map_file(tmp_path)
    g = write_csv(tmp_path / "g.csv", GOOD[:2] + [["NE", 3, 0.6, 0.1, 0.0, 0, 0, 0]])
    out = tmp_path / "o.csv"
    assert rank_main(["--map", mp, "--grasps", g, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: grasps g.csv row 3 (line 4): v (approach vector) has zero length")
    assert len(err.splitlines()) == 1 and not out.exists()
    assert rank_main(["--map", str(tmp_path / "nomap.parquet"), "--grasps", g, "--out", str(out)]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert rank_main(["--map", mp, "--grasps", write_csv(tmp_path / "ok.csv", GOOD), "--out", str(tmp_path / "o.txt")]) == 2
    assert capsys.readouterr().err.startswith("error: --out: ")
    assert rank_main(["--map", mp, "--grasps", write_csv(tmp_path / "ok.csv", GOOD), "--out", str(out),
                      "--tolerance", "-1"]) == 2
    assert capsys.readouterr().err.startswith("error: --tolerance: must be greater than 0") and not out.exists()
    assert rank_main(["--map", mp, "--grasps", write_csv(tmp_path / "ok.csv", GOOD), "--out", str(out),
                      "--phi1-max", "0"]) == 2
    assert capsys.readouterr().err.startswith("error: --phi1-max: ") and not out.exists()


def test_one_call_rank_and_load_map(tmp_path):
    mp = _map_file(tmp_path)
    m = load_map(tmp_path)  # the sweep folder works too
    assert len(m) == 4 and m.bin_spec() is not None
    g = Grasps.from_arrays([np.asarray(BinSpec().center) + [0.06, 0.08, 0.035]], [[0, 0, 1.0]], ["NE"])
    r = rank(load_map(mp), g, chi=0.5, estimate="nearest")
    assert len(r) == 1 and r.scores.grasp_id.tolist() == [3] and r.to_table().num_rows == 1


@pytest.mark.parametrize("chi, psi", [(1.0, 1.0), (0.2, 1.0), (1.0, 0.0), (0.0, 1.0)])
def test_joint_match_equals_a_brute_force_search(rng, chi, psi):
    """Among the test points within φ1_max (and always the nearest), the lexicographic minimum of
    (χ·φ1/φ1_max + ψ·φ2/π, φ1, φ2, grasp id), searched over every test grasp."""
    from binpick_core.reachability.grasps import make_grasp_set
    gs = make_grasp_set({"type": "bin", "counts": [3, 4], "height": 0.035})
    n = len(gs)
    pid, oid = gs.split(np.arange(n))
    q = matrix_to_quat(gs.rotations[oid])
    xyz = gs.points.xyz[pid]
    m = ReachabilityMap.from_table(pa.table({
        "grasp_id": np.arange(n), "ix": gs.points.index[pid, 0], "iy": gs.points.index[pid, 1],
        "iz": gs.points.index[pid, 2], "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "qx": q[:, 0], "qy": q[:, 1],
        "qz": q[:, 2], "qw": q[:, 3], "reachable": np.ones(n, bool), "phi3": np.zeros(n), "phi4": np.zeros(n),
        "phi5": np.zeros(n)}))
    k = 60
    P = np.asarray(BinSpec().center) + np.column_stack([rng.uniform(-0.13, 0.13, k), rng.uniform(-0.18, 0.18, k),
                                                        rng.uniform(0.0, 0.07, k)])
    R = quat_to_matrix(rng.normal(size=(k, 4)))
    fmax = 0.08
    got = m.match(P, R, "joint", chi, psi, fmax, candidates=m.n_points)
    for j in range(k):
        phi1 = np.linalg.norm(m.xyz - P[j], axis=1)
        phi2 = geodesic_distance(R[j], m.R)
        near_pt = m.point_of_row[np.argmin(phi1)]
        ok = (phi1 <= fmax) | (m.point_of_row == near_pt)
        score = chi * phi1 / fmax + psi * phi2 / np.pi
        cand = [(score[r], phi1[r], phi2[r], m.grasp_id[r]) for r in np.flatnonzero(ok)]
        assert got.grasp_id[j] == min(cand)[3]


def test_evaluation_cache_is_reused_recomputed_when_damaged_and_never_half_written(tmp_path):
    from results.evaluate import cached_json
    path = str(tmp_path / "cache" / "gt.json")
    calls = []

    def compute():
        calls.append(1)
        return [{"outcome": "success", "n": len(calls)}]

    assert cached_json(path, compute) == [{"outcome": "success", "n": 1}]
    assert cached_json(path, compute) == [{"outcome": "success", "n": 1}] and len(calls) == 1  # reused
    assert cached_json(path, compute, fresh=True)[0]["n"] == 2  # --fresh recomputes
    with open(path, "w") as f:
        f.write('[{"outcome": "succ')  # an interrupted writer of an older version
    assert cached_json(path, compute)[0]["n"] == 3

    def interrupted():
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        cached_json(str(tmp_path / "cache" / "validation.json"), interrupted)
    assert sorted(p.name for p in (tmp_path / "cache").iterdir()) == ["gt.json"]  # nothing half-written


# ---- goal check and the honest defaults ------------------------------------------------------------------
def _grid_map(cell_cfg=None):
    """The default cell's bin on a 3 × 3 grid × the thesis orientation set, every test grasp reachable."""
    import json
    from binpick_core.reachability.grasps import make_grasp_set
    gs = make_grasp_set({"type": "bin", "counts": [3, 3], "height": 0.035})
    pid, oid = gs.split(np.arange(len(gs)))
    xyz, idx = gs.points.xyz[pid], gs.points.index[pid]
    q = matrix_to_quat(gs.rotations[oid])
    n = len(gs)
    t = pa.table({"grasp_id": np.arange(n), "ix": idx[:, 0], "iy": idx[:, 1], "iz": idx[:, 2],
                  "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2],
                  "qw": q[:, 3], "reachable": np.ones(n, bool), "phi3": np.linspace(0, 1, n),
                  "phi4": np.zeros(n), "phi5": np.zeros(n)})
    if cell_cfg is not None:
        t = t.replace_schema_metadata({"config": json.dumps({"cell": cell_cfg})})
    return ReachabilityMap.from_table(t), gs


def test_goal_check_makes_a_colliding_grasp_unreachable_whatever_its_neighbour_says(cell):
    from binpick_core.ranking.ranker import GoalCheck
    m, gs = _grid_map(cell_cfg={})
    c = np.asarray(cell.spec.bin.center)
    g = Grasps.from_arrays([c + [0.0, 0.0, 0.035], c + [0.127, 0.0, 0.035]], [[0, 0, 1.0]] * 2, rank=[1, 2])
    off = Ranker(m, estimate="nearest", goal_check="off").rank(g)
    assert off.scores.reachable.all()  # the map alone vouches for both
    r = Ranker(m, estimate="nearest", goal_checker=GoalCheck(cell)).rank(g)
    assert r.scores.goal.tolist() == ["ok", "goal_in_collision"]
    assert r.scores.reachable.tolist() == [True, False] and r.scores.map_reachable.tolist() == [True, True]
    assert np.isinf(r.scores.cost[1])
    with pytest.raises(BinpickError, match="no cell config"):
        Ranker(_grid_map()[0], goal_check="on")


def test_angle_tolerance_defaults_to_the_orientation_spacing_and_outside_grasps_go_last():
    """A flipped normal (the gripper pointing up) is not vouched for by default; a grasp 47 cm outside the bin
    ranks after every in-bin grasp, even an untrusted one."""
    from binpick_core.ranking.ranker import orientation_spacing
    m, gs = _grid_map()
    spacing = orientation_spacing(m)
    R = gs.rotations
    ang = geodesic_distance(R[:, None], R[None, :])
    np.fill_diagonal(ang, np.inf)
    assert spacing == pytest.approx(ang.min(1).max(), abs=1e-9)  # by hand: the set's own nearest-neighbour angles
    assert 0.1 < spacing < math.radians(45)
    r = Ranker(m, estimate="nearest")
    assert r.settings.angle_tolerance == pytest.approx(spacing)
    c = np.asarray(BinSpec().center)
    g = Grasps.from_arrays([c + [0, 0, 0.035], c + [0.05, 0, 0.035], c + [0.47, 0, 0.035], c + [0, 0.05, 0.035]],
                           [[0, 0, 1.0], [0, 0, -1.0], [0, 0, 1.0], [0.05, 0.0, 1.0]], rank=[4, 1, 2, 3])
    s = r.score(g)
    assert s.beyond_tolerance.tolist() == [False, True, True, False]  # flipped; outside also beyond φ1
    assert s.outside_region.tolist() == [False, False, True, False]
    out = r.rank(g, by_quadrant=False)
    assert out.order.tolist()[-1] == 2 and out.order.tolist()[-2] == 1
    assert Ranker(m, estimate="nearest", angle_tolerance=None).score(g).beyond_tolerance.tolist() == [False, False, True, False]


def test_cli_out_that_cannot_be_written_is_one_line(tmp_path, capsys):
    """An --out under a file (or anywhere unwritable): one error line naming the path, exit 2, nothing written."""
    mp = _map_file(tmp_path)
    g = write_csv(tmp_path / "g.csv", [["NE", 1, *(np.asarray(BinSpec().center) + [0.06, 0.08, 0.035]), 0, 0, 1]])
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    code = rank_main(["--map", mp, "--grasps", g, "--out", str(blocker / "ranked.csv"), "--goal-check", "off"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("error: ") and "a_file" in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "g.csv", "map.parquet"]
