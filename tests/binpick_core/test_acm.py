"""Allowed-collision matrix: SRDF round trip, validation, and the safety rules of what may be disabled."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from binpick_core import BinpickError
from binpick_core.collision.acm import (AllowedCollisionMatrix, acm_inputs, acm_path, candidate_pairs,
                                        load_or_compute_acm)


def _obstacles(cell):
    return {o.name for o in cell.spec.obstacles} | {s.name for s in cell.spec.bin.shapes()}


def test_srdf_round_trip(cell):
    text = cell.acm.to_srdf(cell.spec.name)
    back = AllowedCollisionMatrix.from_srdf(text, set(cell.geom_links))
    assert back == cell.acm
    assert back.disabled == cell.acm.disabled
    assert len(back.disabled) == text.count("<disable_collisions")
    assert back.to_srdf(cell.spec.name) == text


def test_srdf_round_trip_hand_made():
    acm = AllowedCollisionMatrix({frozenset(("a", "b")): "Adjacent", frozenset(("c", "a")): "User"})
    text = acm.to_srdf("r")
    assert 'link1="a" link2="b" reason="Adjacent"' in text
    assert 'link1="a" link2="c" reason="User"' in text  # sorted names
    assert AllowedCollisionMatrix.from_srdf(text) == acm
    assert acm.allowed("b", "a") and not acm.allowed("b", "c")


def test_srdf_unknown_link_is_named(cell):
    text = ('<robot name="x"><disable_collisions link1="wrist_3_link" link2="flux_capacitor" reason="User"/>'
            '</robot>')
    with pytest.raises(BinpickError, match="flux_capacitor") as e:
        AllowedCollisionMatrix.from_srdf(text, set(cell.geom_links), "cell.robot.srdf")
    assert "cell.robot.srdf" in str(e.value)


def test_srdf_bad_input():
    with pytest.raises(BinpickError, match="not valid XML"):
        AllowedCollisionMatrix.from_srdf("<robot><disable_collisions")
    with pytest.raises(BinpickError, match="link1 and link2"):
        AllowedCollisionMatrix.from_srdf('<robot><disable_collisions link1="a"/></robot>')
    # reason defaults to User
    acm = AllowedCollisionMatrix.from_srdf('<robot><disable_collisions link1="a" link2="b"/></robot>')
    assert acm.disabled == {frozenset(("a", "b")): "User"}


def test_adjacent_pairs(cell):
    d = cell.acm.disabled
    assert d[frozenset(("wrist_3_link", "camera_housing"))] == "Adjacent"
    assert d[frozenset(("base_link", "shoulder_link"))] == "Adjacent"
    assert d[frozenset(("upper_arm_link", "forearm_link"))] == "Adjacent"
    # the tool parts are one rigid body with wrist_3_link
    for p in ("camera_housing", "gripper_arm", "gripper_foot", "suction_cup"):
        assert cell.acm.allowed("wrist_3_link", p)
    # but the tool is not adjacent to the forearm: that pair is checked
    assert not cell.acm.allowed("forearm_link", "camera_housing")
    assert not cell.acm.allowed("upper_arm_link", "suction_cup")


def test_robot_obstacle_pairs_never_disabled_as_never(cell):
    obstacles = _obstacles(cell)
    for pair, reason in cell.acm.disabled.items():
        if pair & obstacles:
            assert reason == "Always", (sorted(pair), reason)
    for link in ("wrist_1_link", "wrist_2_link", "forearm_link", "camera_housing", "suction_cup"):
        for ob in ("table", "pedestal", "bin_wall_xp", "kinect_post"):
            assert not cell.acm.allowed(link, ob), (link, ob)


def test_sampled_reasons_against_independent_recount(cell):
    """Re-run the sampling independently (same seed, every candidate pair, exact settings) and check each
    sampled reason: 'Never' pairs never collide, 'Always' ones always do, active robot-robot pairs did collide
    at least once (or are not 'Never' for another reason)."""
    n, seed = cell.spec.acm_samples, cell.spec.acm_seed
    links = cell.geom_links
    pairs = [(i, j) for i, j in candidate_pairs(cell)
             if cell.acm.disabled.get(frozenset((links[i], links[j]))) not in ("Adjacent", "User")]
    gm = cell.mesh_model.copy()
    gm.removeAllCollisionPairs()
    for i, j in pairs:
        gm.addCollisionPair(pin.CollisionPair(i, j))
    gd, data = pin.GeometryData(gm), cell.model.createData()
    rng = np.random.default_rng(seed)
    count = np.zeros(len(pairs), int)
    for _ in range(n):
        pin.computeCollisions(cell.model, data, gm, gd, rng.uniform(cell.lower, cell.upper), False)
        count += [r.isCollision() for r in gd.collisionResults]
    pin.computeCollisions(cell.model, data, gm, gd, pin.neutral(cell.model), False)
    default = np.array([r.isCollision() for r in gd.collisionResults])
    obstacles = _obstacles(cell)
    n_never = 0
    for k, (i, j) in enumerate(pairs):
        pair = frozenset((links[i], links[j]))
        reason = cell.acm.disabled.get(pair)
        robot_robot = not (pair & obstacles)
        if reason == "Never":
            n_never += 1
            assert count[k] == 0 and robot_robot, sorted(pair)
        elif reason == "Always":
            assert count[k] == n, sorted(pair)
        elif reason == "Default":
            assert default[k] and robot_robot
        elif reason is None and robot_robot:
            assert count[k] > 0 and not default[k], sorted(pair)
    assert n_never > 0


def test_acm_cache_is_written_and_reused(cell, tmp_path):
    path = acm_path(cell, tmp_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(cell.acm.to_srdf("r", acm_inputs(cell)))
    assert load_or_compute_acm(cell, tmp_path) == cell.acm
    # another matrix in a file that proves itself (its inputs' and content's hashes) is what is loaded (proves the
    # cache is really read); one without them is recomputed (tests/tasks/test_fault_injection.py)
    edited = AllowedCollisionMatrix(dict(cell.acm.disabled))
    edited.disabled[frozenset(("forearm_link", "table"))] = "User"
    path.write_text(edited.to_srdf("r", acm_inputs(cell)))
    assert load_or_compute_acm(cell, tmp_path) == edited


def test_a_matrix_other_code_computed_for_this_cell_is_not_reused(cell, tmp_path, monkeypatch):
    """The ACM cache is shared by every checkout and process of a machine. A matrix computed by other code for the
    same cell (another branch, an older release; here: one without its constant-distance pairs) must not be read:
    it changes min_clearance and nothing else — the two-node map's unexplained difference of issue 13."""
    import dataclasses

    from binpick_core.collision import acm as acm_module
    from binpick_core.reachability.grasps import make_grasp_set
    from binpick_core.planning.planner import PathPlanner, PlanSettings
    (pair, constant), = cell.acm.constant.items()  # shoulder_link–pedestal: the shoulder turns about it
    other = AllowedCollisionMatrix(dict(cell.acm.disabled))
    (tmp_path / f"acm_{cell.hash}.srdf").write_text(other.to_srdf())  # the cache's name before the fix
    with monkeypatch.context() as m:
        m.setattr(acm_module, "acm_version", lambda: "0the2c0d")
        acm_path(cell, tmp_path).write_text(other.to_srdf())  # the name under other code
    monkeypatch.setattr(acm_module, "compute_acm", lambda c: cell.acm)  # (no sampling: it is computed, not read)
    assert load_or_compute_acm(cell, tmp_path) is cell.acm

    # what reading it would have done: the same paths, min_clearance capped at the constant pair's distance
    gs = make_grasp_set({"type": "bin", "counts": [2, 3]}, cell.spec)
    mine = PathPlanner(cell, PlanSettings(time_limit=2.0))
    theirs = PathPlanner(dataclasses.replace(cell, acm=other), PlanSettings(time_limit=2.0))
    for g in range(len(gs)):
        a = mine.plan(gs.pose(g), seed=g + 1)
        if a.outcome == "success" and a.min_clearance > constant + 1e-3:
            break
    else:
        pytest.fail("no path clears the pedestal by more than the shoulder's constant distance")
    b = theirs.plan(gs.pose(g), seed=g + 1)
    assert b.outcome == "success" and np.array_equal(a.goal, b.goal) and a.path_length == b.path_length
    assert (a.waypoints, a.n_checks, a.execution_time) == (b.waypoints, b.n_checks, b.execution_time)
    assert b.min_clearance == pytest.approx(constant, abs=1e-9) and constant < a.min_clearance
