"""Reducer on hand-built shards: OR over reps, means over successes only, Eq 8.5 edge cases, +inf, overlaps."""

import math

import numpy as np
import pytest

from binpick_core.reachability.reduce import build_map, log_minmax
from results.reduce import load_attempts
from sweep_helpers import row, write_shards


def as_dict(m):
    return {r["grasp_id"]: r for r in m.to_pylist()}


W = {"alpha": 1.0, "beta": 1.0, "delta": 1.0}


def test_or_over_repetitions_and_means_over_successes_only(tmp_path):
    write_shards(tmp_path, {
        0: [row(0, "success", length=2.0, ptime=0.2, etime=4.0), row(1, "not_found"), row(2, "no_ik")],
        1: [row(0, "not_found"), row(1, "success", length=3.0, ptime=0.3, etime=1.0), row(2, "no_ik")],
        2: [row(0, "success", length=4.0, ptime=0.4, etime=2.0), row(1, "path_invalid"), row(2, "no_ik")],
    })
    m = as_dict(build_map(load_attempts(str(tmp_path)), W))
    assert [m[g]["reachable"] for g in (0, 1, 2)] == [True, True, False]
    assert [m[g]["success_count"] for g in (0, 1, 2)] == [2, 1, 0]
    assert all(m[g]["repetitions"] == 3 for g in (0, 1, 2))
    # means over the successful repetitions only (the failures' 5 s planning time must not count)
    assert m[0]["path_length"] == pytest.approx(3.0) and m[0]["planning_time"] == pytest.approx(0.3)
    assert m[0]["execution_time"] == pytest.approx(3.0)
    assert m[1]["planning_time"] == pytest.approx(0.3)
    assert math.isinf(m[2]["cost"]) and math.isnan(m[2]["phi3"])
    assert m[2]["ik_exists"] is False and m[0]["ik_exists"] is True


def test_the_successful_repetitions_are_kept_in_repetition_order_with_their_goals(tmp_path):
    def ok(g, rep, length):
        r = row(g, "success", length=length, ptime=0.1 * (rep + 1), etime=2 * length)
        return {**r, "goal": [float(rep), 0.0, 0.0, 0.0, 0.0, float(g)]}
    write_shards(tmp_path, {0: [ok(0, 0, 2.0), row(1, "not_found")], 1: [row(0, "not_found"), row(1, "no_ik")],
                            2: [ok(0, 2, 4.0), row(1, "not_found")]})
    m = as_dict(build_map(load_attempts(str(tmp_path), exclude=("path",)), W))
    assert m[0]["rep_path_length"] == [2.0, 4.0] and m[0]["rep_execution_time"] == [4.0, 8.0]
    assert m[0]["rep_planning_time"] == pytest.approx([0.1, 0.3]) and m[0]["rep_n_checks"] == [7, 7]
    assert m[0]["rep_goal"] == [[0.0, 0, 0, 0, 0, 0], [2.0, 0, 0, 0, 0, 0]]
    assert m[0]["path_length"] == pytest.approx(np.mean(m[0]["rep_path_length"]))  # the mean is of these
    assert m[1]["rep_path_length"] is None and m[1]["rep_goal"] is None  # no success: no repetitions


def test_map_does_not_depend_on_the_order_the_attempts_come_in(tmp_path):
    """The same attempts in any row order (shards read in another order, by another node) give the same map, bit
    for bit: 0.1 + 0.2 + 0.3 and 0.3 + 0.2 + 0.1 differ in the last bit, so the means must add in a fixed order."""
    write_shards(tmp_path, {rep: [row(g, "success", length=v, ptime=v / 7, etime=3 * v) for g in range(4)]
                            for rep, v in enumerate((0.1, 0.2, 0.3, 0.7, 1.1))})
    attempts = load_attempts(str(tmp_path))
    want = build_map(attempts, W)
    assert (0.1 + 0.2) + 0.3 != 0.1 + (0.2 + 0.3)  # the premise: order matters in floating point
    for seed in range(6):
        shuffled = attempts.take(np.random.default_rng(seed).permutation(attempts.num_rows))
        assert build_map(shuffled, W).equals(want)


def test_log_minmax_normalization_hand_computed():
    v = np.array([1.0, 10.0, 100.0])
    np.testing.assert_allclose(log_minmax(v), [0.0, 0.5, 1.0])
    np.testing.assert_allclose(log_minmax(np.array([3.0, 3.0])), [0.0, 0.0])  # all equal
    np.testing.assert_allclose(log_minmax(np.array([7.0])), [0.0])  # one reachable grasp
    # a zero takes the smallest positive value: it is the best, never -inf / nan
    np.testing.assert_allclose(log_minmax(np.array([0.0, 1.0, 100.0])), [0.0, 0.0, 1.0])
    assert log_minmax(np.array([0.0, 0.0])).tolist() == [0.0, 0.0]


def test_cost_is_weighted_sum_and_inf_when_unreachable(tmp_path):
    write_shards(tmp_path, {0: [row(0, "success", 1.0, 0.01, 2.0), row(1, "success", 10.0, 0.1, 2.0),
                                row(2, "success", 100.0, 1.0, 2.0), row(3, "goal_in_collision")]})
    m = as_dict(build_map(load_attempts(str(tmp_path)), {"alpha": 2.0, "beta": 1.0, "delta": 5.0}))
    # phi3 = phi4 = 0, .5, 1 ; phi5 all equal -> 0
    assert [m[g]["cost"] for g in (0, 1, 2)] == pytest.approx([0.0, 1.5, 3.0])
    assert math.isinf(m[3]["cost"]) and m[3]["reachable"] is False


def test_single_reachable_grasp_normalizes_to_zero(tmp_path):
    write_shards(tmp_path, {0: [row(0, "success", 4.0, 0.5, 3.0), row(1, "no_ik")]})
    m = as_dict(build_map(load_attempts(str(tmp_path)), W))
    assert (m[0]["phi3"], m[0]["phi4"], m[0]["phi5"], m[0]["cost"]) == (0.0, 0.0, 0.0, 0.0)


def test_normalization_is_per_planner_objective_region(tmp_path):
    write_shards(tmp_path, {0: [row(0, "success", 1.0), row(1, "success", 100.0)]}, planner="A")
    write_shards(tmp_path, {0: [row(0, "success", 1000.0), row(1, "success", 10000.0)]}, planner="B")
    m = build_map(load_attempts(str(tmp_path)), W).to_pylist()
    phi3 = {(r["planner"], r["grasp_id"]): r["phi3"] for r in m}
    assert phi3 == {("A", 0): 0.0, ("A", 1): 1.0, ("B", 0): 0.0, ("B", 1): 1.0}


def test_overlap_merge_keeps_best_of_coinciding_points(tmp_path):
    """Two voxels sharing a column (§7.3.5.4): same position and orientation -> one row, the best result."""
    shared = (0.0, 0.0, -0.5)
    rows = {0: [row(0, "not_found", xyz=shared, box=0), row(1, "success", xyz=(0.2, 0, -0.5), box=0),
                row(10, "success", 2.0, xyz=shared, box=1), row(11, "success", xyz=(0.0, 0.2, -0.5), box=1)],
            1: [row(0, "not_found", xyz=shared, box=0), row(1, "success", xyz=(0.2, 0, -0.5), box=0),
                row(10, "not_found", xyz=shared, box=1), row(11, "success", xyz=(0.0, 0.2, -0.5), box=1)]}
    write_shards(tmp_path, rows)
    m = as_dict(build_map(load_attempts(str(tmp_path)), W))
    assert sorted(m) == [1, 10, 11]  # grasp 0 merged into 10, which was reachable once
    assert m[10]["reachable"] and m[10]["success_count"] == 1 and m[10]["duplicates"] == 2
    assert m[1]["duplicates"] == 1
    # same position but another orientation is not a duplicate
    write_shards(tmp_path / "b", {0: [row(0, "success", xyz=shared, oid=0), row(1, "success", xyz=shared, oid=1)]})
    assert len(build_map(load_attempts(str(tmp_path / "b")), W)) == 2
