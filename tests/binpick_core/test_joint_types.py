"""Any joint type a URDF has: continuous joints planned on their angle (the Kinova Jaco2 of example-robot-data),
mimic joints following their leader and prismatic joints planned (the Panda's fingers), a frame name shared by a
link and a fixed joint (the Unitree Z1's gripperStator). Truth: pinocchio's own model of the file as written
(continuous joints as their cos/sin pair, mimic joints as independent joints)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from binpick_core import BinpickError
from binpick_core.cell.build import CONTINUOUS_RANGE, build_cell
from binpick_core.cell.geometry_io import resolve

ERD = "package://example-robot-data/robots/"
KINOVA = {"urdf": ERD + "kinova_description/robots/kinova.urdf",
          "srdf": ERD + "kinova_description/srdf/kinova.srdf",
          "base_frame": "base", "tip_frame": "j2s6s200_end_effector", "group": "end_effector", "ik": "numeric"}
KINOVA_SCAN = [0.0, 2.9, 1.3, -2.07, 1.4, 0.0]


def _cell(robot, scan, tmp_path, **more):
    return build_cell({"name": "t", "robot": robot, "scan_configurations": {"s": scan}, "acm": {"samples": 200},
                       **more}, cache_dir=tmp_path)


@pytest.fixture(scope="module")
def kinova(tmp_path_factory):
    return _cell(KINOVA, KINOVA_SCAN, tmp_path_factory.mktemp("acm"))


def _as_written(path):
    return pin.buildModelFromUrdf(resolve(path, (), "test"))


def test_continuous_joints_are_one_angle_each_in_plus_minus_pi(kinova):
    written = _as_written(KINOVA["urdf"])
    assert written.nq == 9 and written.nv == 6  # three continuous joints: cos/sin pairs in pinocchio
    assert kinova.nq == 6 and kinova.planned == tuple(range(6))
    continuous = [i for i, j in enumerate(range(1, written.njoints)) if written.joints[j].nq == 2]
    assert continuous == [0, 3, 5]
    np.testing.assert_array_equal(kinova.lower[continuous], CONTINUOUS_RANGE[0])
    np.testing.assert_array_equal(kinova.upper[continuous], CONTINUOUS_RANGE[1])
    # the revolute joints keep the URDF's limits and every joint its velocity
    np.testing.assert_allclose(kinova.lower[[1, 2, 4]], [0.820304748437, 0.331612557879, 0.523598775598])
    np.testing.assert_allclose(kinova.velocity_limits, [0.628318530718] * 3 + [0.837758040957] * 3)


def test_continuous_angles_give_the_poses_of_the_cos_sin_model(kinova):
    written = _as_written(KINOVA["urdf"])
    data = written.createData()
    fid = written.getFrameId(KINOVA["tip_frame"])
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = rng.uniform(kinova.lower, kinova.upper)
        qw = []
        for k, j in enumerate(range(1, written.njoints)):
            qw += [np.cos(q[k]), np.sin(q[k])] if written.joints[j].nq == 2 else [q[k]]
        pin.framesForwardKinematics(written, data, np.array(qw))
        want = (kinova.base_pose.inverse() * data.oMf[fid]).homogeneous
        np.testing.assert_allclose(kinova.tcp_pose(q), want, atol=1e-12)


@pytest.mark.parametrize("continuous", ["so2", "bounds"])
def test_a_continuous_arm_plans_on_its_angles(kinova, continuous):
    from binpick_core.planning.planner import PathPlanner, PlanSettings
    planner = PathPlanner(kinova, PlanSettings(time_limit=5.0, keep_path=True, continuous=continuous))
    goal = kinova.tcp_pose(kinova.lock([0.8, 2.6, 1.6, -1.5, 1.9, 0.7]))
    a = planner.plan(goal, "RRTConnect", "length", seed=1)
    assert a.outcome == "success"
    bounded = [1, 2, 4]  # the revolute joints stay inside their limits; continuous ones step the short way
    assert np.all(a.path[:, bounded] >= kinova.lower[bounded] - 1e-9)
    assert np.all(a.path[:, bounded] <= kinova.upper[bounded] + 1e-9)
    assert np.abs(np.diff(a.path, axis=0)).max() < np.pi
    if continuous == "bounds":
        assert np.all(np.abs(a.path) <= np.pi + 1e-9)
    assert np.all(np.abs(a.goal) <= np.pi + 1e-9)  # the goal configuration is recorded wrapped
    np.testing.assert_allclose(kinova.tcp_pose(a.path[-1]), goal, atol=1e-6)


PANDA = {"urdf": ERD + "panda_description/urdf/panda.urdf", "srdf": ERD + "panda_description/srdf/panda.srdf",
         "base_frame": "panda_link0", "tip_frame": "panda_hand_tcp", "ik": "numeric"}
PANDA_READY = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]


def test_a_mimic_joint_follows_its_leader(tmp_path):
    cell = _cell({**PANDA, "group": "arm", "locked": {"panda_finger_joint1": 0.03}}, PANDA_READY, tmp_path)
    assert "panda_finger_joint2" not in cell.planned_joints and cell.nq == 8
    written = _as_written(PANDA["urdf"])  # no mimic: finger 2 is a joint of its own
    data, d2 = written.createData(), cell.model.createData()
    q = cell.scan()
    pin.framesForwardKinematics(written, data, np.r_[q, 0.03])
    pin.framesForwardKinematics(cell.model, d2, q)
    for link in ("panda_leftfinger", "panda_rightfinger"):
        np.testing.assert_allclose(d2.oMf[cell.model.getFrameId(link)].homogeneous,
                                   data.oMf[written.getFrameId(link)].homogeneous, atol=1e-12)
    # a locked value for the follower must be the one it follows
    _cell({**PANDA, "group": "arm", "locked": {"panda_finger_joint1": 0.03, "panda_finger_joint2": 0.03}},
          PANDA_READY, tmp_path)
    with pytest.raises(BinpickError, match=r"cell.robot.locked.panda_finger_joint2: mimics panda_finger_joint1"):
        _cell({**PANDA, "group": "arm", "locked": {"panda_finger_joint1": 0.03, "panda_finger_joint2": 0.01}},
              PANDA_READY, tmp_path)


def test_sweep_bounds_hold_for_a_planned_prismatic_joint_and_its_mimic(tmp_path):
    """Planning the finger (prismatic, with a mimic follower): no vertex moves farther than the bound
    Σ r_j |Δq_j| of binpick_core.collision.sweep_bounds between two configurations (vertices moved by FK)."""
    from binpick_core.collision.sweep_bounds import geometry_sweep_radii
    joints = [f"panda_joint{i}" for i in range(1, 8)] + ["panda_finger_joint1"]
    cell = _cell({**PANDA, "joints": joints}, PANDA_READY + [0.02], tmp_path)
    assert 7 in cell.planned and cell.upper[7] == pytest.approx(0.04)
    r = geometry_sweep_radii(cell)
    gm, model = cell.mesh_model, cell.model
    data, gd = model.createData(), pin.GeometryData(gm)
    rng = np.random.default_rng(0)
    fingers = [g for g, go in enumerate(gm.geometryObjects) if "finger" in go.name]
    assert fingers

    def points(q):
        pin.updateGeometryPlacements(model, data, gm, gd, q)
        out = []
        for g in fingers:
            geom = gm.geometryObjects[g].geometry
            if hasattr(geom, "vertices"):
                V = np.asarray(geom.vertices(), float)
            else:  # a box: its corners
                h = np.asarray(geom.halfSide)
                V = np.array([[x, y, z] for x in (-h[0], h[0]) for y in (-h[1], h[1]) for z in (-h[2], h[2])])
            M = gd.oMg[g]
            out.append(V @ np.asarray(M.rotation).T + np.asarray(M.translation))
        return out

    worst = 0.0
    for _ in range(200):
        a = rng.uniform(cell.lower, cell.upper)
        dq = np.zeros(cell.nq)
        dq[7] = rng.uniform(-0.01, 0.01)  # the finger alone: the bound is tight-ish there
        dq[rng.integers(7)] = rng.uniform(-0.01, 0.01)
        b = np.clip(a + dq, cell.lower, cell.upper)
        for g, Pa, Pb in zip(fingers, points(a), points(b)):
            moved = float(np.linalg.norm(Pb - Pa, axis=1).max())
            bound = float(r[g] @ np.abs(b - a))
            assert moved <= bound + 1e-12, (gm.geometryObjects[g].name, moved, bound)
            worst = max(worst, moved / bound)
    assert worst > 0.3  # the bound is not vacuous


Z1 = {"urdf": ERD + "z1_description/urdf/z1.urdf", "base_frame": "link00", "tip_frame": "gripperStator",
      "ik": "numeric", "joints": [f"joint{i}" for i in range(1, 7)], "locked": {"jointGripper": 0.0}}


def test_a_name_shared_by_a_link_and_a_fixed_joint_is_the_link_in_one_line(tmp_path, capfd):
    cell = _cell(Z1, [0.0, 1.5, -1.0, -0.54, 0.0, 0.0], tmp_path)
    assert cell.model.frames[cell.tip_frame_id].type == pin.BODY
    err = [l for l in capfd.readouterr().err.splitlines() if "gripperStator" in l]
    assert err and set(err) == {"note: cell.robot.tip_frame: 'gripperStator' names 2 frames (fixed_joint, body); "
                                "using the body frame"}
