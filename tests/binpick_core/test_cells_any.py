"""Any robot, any cell: the shipped UR10 and Panda cells compose, build and sweep end to end; per-joint limits
from the URDF drive the execution time and the Fig 8.4 bound; the Panda plans its 7-joint arm group only."""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET

import numpy as np
import pyarrow.parquet as pq
import pytest

from binpick_core.cell.build import CellSpec, build_cell
from binpick_core.planning.metrics import execution_time, path_length
from sweep_helpers import compose, tiny_spec

pytestmark = pytest.mark.slow  # sweeps, Ray or subprocesses: outside the `-m "not slow"` loop


def _cell(name, tmp_path_factory):
    return build_cell(CellSpec.from_dict(compose([f"cell={name}"])["cell"]), cache_dir=tmp_path_factory.mktemp("acm"))


@pytest.fixture(scope="module")
def ur10(tmp_path_factory):
    return _cell("ur10", tmp_path_factory)


@pytest.fixture(scope="module")
def panda(tmp_path_factory):
    return _cell("panda", tmp_path_factory)


def _urdf_velocities(urdf: str, joints) -> np.ndarray:
    """Velocity limits read straight from the URDF's <limit velocity=...> (not through pinocchio)."""
    root = ET.parse(urdf).getroot()
    v = {j.get("name"): float(j.find("limit").get("velocity")) for j in root.iter("joint") if j.find("limit") is not None}
    return np.array([v[j] for j in joints])


def test_composition_inherits_only_when_asked():
    thesis = compose([])["cell"]
    ur10 = compose(["cell=ur10"])["cell"]
    assert ur10["name"] == "ur10_cell" and ur10["obstacles"] == thesis["obstacles"]  # from `defaults: [sintef_ur5]`
    assert ur10["tool"] == thesis["tool"] and ur10["robot"]["limits"]["velocity"] is None
    panda = compose(["cell=panda"])["cell"]  # no defaults list: nothing of the thesis cell
    assert [o["name"] for o in panda["obstacles"]] == ["table", "pillar"]
    assert [p["name"] for p in panda["tool"]["parts"]] == ["hand_camera"]
    no_bin = CellSpec.from_dict(compose(["cell=no_bin"])["cell"])
    assert not no_bin.bin.enabled and [o.name for o in no_bin.obstacles] == ["pedestal", "kinect_post", "kinect_arm"]
    assert no_bin.tool == CellSpec.default().tool
    # documented keys need no ++ now: the composed cell holds every field
    assert compose(["cell.bin.yaw=0.3"])["cell"]["bin"]["yaw"] == 0.3


def test_ur10_execution_time_by_hand_from_its_urdf(ur10):
    from binpick_core.planning.planner import PathPlanner
    v = _urdf_velocities(ur10.spec.resolved_urdf(), ur10.joint_names)
    np.testing.assert_array_equal(v, [2.16, 2.16, 3.15, 3.2, 3.2, 3.2])
    planner = PathPlanner(ur10)
    np.testing.assert_array_equal(planner.vmax, v)
    np.testing.assert_array_equal(planner.amax, np.full(6, 3.14159265))  # the YAML's (the URDF has none)
    q0 = ur10.scan()
    a = 3.14159265
    # 3 rad on the base alone: reaches 2.16 rad/s (3 ≥ 2.16²/a): t = 3/2.16 + 2.16/a
    Q = np.array([q0, q0 + [3.0, 0, 0, 0, 0, 0]])
    assert execution_time(Q, planner.vmax, planner.amax) == pytest.approx(3 / 2.16 + 2.16 / a, rel=1e-12)
    # wrist 3 (3.2 rad/s): 3 rad stay below cruise speed (3 < 3.2²/a): t = 2·√(3/a); 3.4 rad reach it
    Q = np.array([q0, q0 + [0, 0, 0, 0, 0, 3.0]])
    assert execution_time(Q, planner.vmax, planner.amax) == pytest.approx(2 * math.sqrt(3 / a), rel=1e-12)
    Q = np.array([q0, q0 + [0, 0, 0, 0, 0, 3.4]])
    assert execution_time(Q, planner.vmax, planner.amax) == pytest.approx(3.4 / 3.2 + 3.2 / a, rel=1e-12)
    # base and wrist 3 together: the base is the most loaded joint and sets the time
    Q = np.array([q0, q0 + [3.0, 0, 0, 0, 0, 3.0]])
    assert execution_time(Q, planner.vmax, planner.amax) == pytest.approx(3 / 2.16 + 2.16 / a, rel=1e-12)
    # 0.5 rad on the shoulder: never reaches 2.16 rad/s (0.5 < 2.16²/a): t = 2·√(0.5/a)
    Q = np.array([q0, q0 + [0, 0.5, 0, 0, 0, 0]])
    assert execution_time(Q, planner.vmax, planner.amax) == pytest.approx(2 * math.sqrt(0.5 / a), rel=1e-12)


def test_limit_overrides_and_scaling(tmp_path):
    d = compose(["cell=ur10", "cell.acm.samples=200", "cell.robot.limits.velocity_scaling=0.5",
                 "cell.robot.limits.acceleration_scaling=0.25",
                 "++cell.robot.limits.joints.elbow_joint={velocity: 1.0, acceleration: 2.0, lower: -2.5, upper: 2.5}"])
    c = build_cell(CellSpec.from_dict(d["cell"]), cache_dir=tmp_path)
    np.testing.assert_allclose(c.velocity_limits, 0.5 * np.array([2.16, 2.16, 1.0, 3.2, 3.2, 3.2]))
    np.testing.assert_allclose(c.acceleration_limits, 0.25 * np.array([3.14159265] * 2 + [2.0] + [3.14159265] * 3))
    assert (c.lower[2], c.upper[2]) == (-2.5, 2.5)


@pytest.fixture(scope="module")
def tiny_sweeps(local_ray, tmp_path_factory):
    from sweep.run import run_sweep
    out = {}
    for name in ("ur10", "panda"):
        spec = tiny_spec(tmp_path_factory.mktemp(name), [f"cell={name}", "sweep.repetitions=1", "store_waypoints=true"])
        out[name] = (spec, run_sweep(spec, progress=False))
    return out


def test_ur10_tiny_sweep_and_the_fig84_bound(tiny_sweeps, ur10):
    from results import thesis_ch8 as ch8
    from results.reduce import load_attempts
    spec, out = tiny_sweeps["ur10"]
    m = pq.read_table(out["map"])
    vmax, amax = ch8._robot_limits(m)  # from the map's resolved cell
    np.testing.assert_array_equal(vmax, [2.16, 2.16, 3.15, 3.2, 3.2, 3.2])
    rows = load_attempts(spec.root, exclude=("goal",)).to_pylist()
    ok = [r for r in rows if r["outcome"] == "success"]
    assert ok, "no UR10 path in the tiny sweep"
    v = _urdf_velocities(ur10.spec.resolved_urdf(), ur10.joint_names)
    for r in ok:
        Q = np.array(r["path"])
        assert r["execution_time"] == pytest.approx(execution_time(Q, v, 3.14159265), rel=1e-12)
        assert r["execution_time"] >= ch8.min_execution_time(r["path_length"], vmax=vmax, amax=amax) - 1e-12
    cfg = m.schema.metadata[b"config"].decode()
    assert "ur10_joint_limited_robot.urdf" in cfg and '"sha256"' in cfg  # the map says which cell it is of


def test_panda_plans_only_its_arm(tiny_sweeps, panda):
    from results.reduce import load_attempts
    spec, out = tiny_sweeps["panda"]
    assert panda.planned_joints == [f"panda_joint{i}" for i in range(1, 8)]
    rows = load_attempts(spec.root, exclude=()).to_pylist()
    ok = [r for r in rows if r["outcome"] == "success"]
    assert ok, "no Panda path in the tiny sweep"
    fingers = [panda.joint_names.index("panda_finger_joint1")]  # finger 2 mimics finger 1: no coordinate of q
    assert "panda_finger_joint2" not in panda.joint_names
    for r in ok:
        Q = np.array(r["path"])
        assert Q.shape[1] == 8
        np.testing.assert_array_equal(Q[:, fingers], 0.04)  # locked open, exactly
        assert r["path_length"] == pytest.approx(path_length(Q[:, :7]), rel=1e-12)  # radians of the 7 arm joints
        assert np.all(Q[:, :7] >= panda.lower[:7] - 1e-12) and np.all(Q[:, :7] <= panda.upper[:7] + 1e-12)
        np.testing.assert_allclose(panda.tcp_pose(Q[-1])[:3, 3], [r["x"], r["y"], r["z"]], atol=1e-6)


def test_panda_numeric_ik_moves_only_the_group(panda):
    from binpick_core.planning.ik import IKSolver
    ik = IKSolver(panda)
    assert ik.method == "numeric"
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = panda.lock(rng.uniform(panda.lower[:7], panda.upper[:7]))
        r = ik.solve(panda.tcp_pose(q), ref=panda.scan(), check_collision=False)
        assert r.branches
        for b in r.branches:
            assert np.abs(panda.tcp_pose(b) - panda.tcp_pose(q)).max() < 1e-8
            assert b[7] == 0.04


def test_numeric_ik_recovers_the_analytic_branches_on_the_ur5(cell):
    """Completeness check of the numeric IK: on 20 random reachable UR5 poses, the share of the analytic
    solutions (up to 8) that 32 seeded restarts find (docs/bring-your-own-cell.md gives the measurement)."""
    from binpick_core.planning.ik import IKSolver
    analytic, numeric = IKSolver(cell), IKSolver(cell, method="numeric")
    assert analytic.method == "analytic" and numeric.method == "numeric"
    rng = np.random.default_rng(7)
    found = total = 0
    for _ in range(20):
        T = cell.tcp_pose(rng.uniform(cell.lower, cell.upper))
        A = analytic.solve(T, check_collision=False).branches
        N = numeric.solve(T, check_collision=False).branches
        for b in N:  # every numeric solution is a true solution, and one of the analytic ones
            assert np.abs(cell.tcp_pose(b) - T).max() < 1e-8
        total += len(A)
        found += sum(any(np.abs(a - n).max() < 1e-6 for n in N) for a in A)
    assert found / total >= 0.75, (found, total)


ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _run_sweep_cli(*args, timeout=600):
    import subprocess
    import sys
    return subprocess.run([sys.executable, "-m", "sweep", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def test_a_typo_is_one_line_and_exit_2(tmp_path):
    r = _run_sweep_cli("sweep=tiny", f"output_root={tmp_path}/o", "cell.bin.yaww=0.3")
    err = [l for l in r.stderr.splitlines() if l.strip()]
    assert r.returncode == 2 and len(err) == 1 and err[0].startswith("error:") and "cell.bin.yaww" in err[0], r.stderr


def test_user_cell_from_an_outside_config_dir(tmp_path):
    """A cell written as the docs say, in its own --config-dir: a UR10 that starts from the thesis cell, with a
    mesh obstacle and a mesh tool part; it sweeps (a 1 x 2 bin grid) and its config.json records the meshes."""
    import json
    from binpick_core.cell.geometry_io import box_mesh, write_stl
    (tmp_path / "cell").mkdir()
    write_stl(str(tmp_path / "crate.stl"), *box_mesh([0.3, 0.3, 0.3]))
    write_stl(str(tmp_path / "light.stl"), *box_mesh([0.04, 0.04, 0.04]))
    (tmp_path / "cell" / "my_ur10.yaml").write_text(f"""
defaults:
  - ur10
  - _self_
name: my_ur10
obstacles:
  - {{name: pedestal, type: cylinder, radius: 0.11, length: 0.80, xyz: [0.0, 0.0, -0.4001]}}
  - {{name: table, type: box, size: [0.80, 1.20, 0.04], xyz: [0.65, 0.0, -0.065]}}
  - {{name: crate, type: mesh, file: {tmp_path / 'crate.stl'}, xyz: [-0.5, -0.5, 0.0]}}
tool:
  parts:
    - {{name: camera_housing, type: box, size: [0.12, 0.26, 0.11], xyz: [0.0, 0.0, 0.06]}}
    - {{name: gripper_arm, type: box, size: [0.03, 0.03, 0.16], xyz: [0.0, 0.10, 0.195]}}
    - {{name: gripper_foot, type: box, size: [0.03, 0.07, 0.03], xyz: [0.0, 0.08, 0.29]}}
    - {{name: suction_cup, type: cylinder, radius: 0.012, length: 0.02, xyz: [0.0, 0.06, 0.315]}}
    - {{name: light, type: mesh, file: {tmp_path / 'light.stl'}, xyz: [0.0, -0.15, 0.06]}}
acm: {{samples: 500, seed: 0}}
""")
    out = tmp_path / "out"
    r = _run_sweep_cli("--config-dir", str(tmp_path), "cell=my_ur10", "sweep=tiny", f"output_root={out}",
                       "report=false", "sweep.repetitions=1", "sweep.region_overrides.bin.counts=[1,2]")
    assert r.returncode == 0, r.stderr[-3000:]
    cfg_path = out / "latest" / "config.json"  # the sweep just run
    cfg = json.loads(cfg_path.read_text())
    assert cfg["cell"]["name"] == "my_ur10" and "kinect_post" not in json.dumps(cfg["cell"]["obstacles"])
    files = cfg["_cell"]["files"]
    assert files["obstacles[2].file"]["path"].endswith("crate.stl") and len(files["tool.parts[4].file"]["sha256"]) == 64
    assert any(j["velocity"] == 2.16 for j in cfg["_cell"]["joints"])


def test_panda_srdf_state_and_disable_collisions(panda):
    root = ET.parse(panda.spec.srdf).getroot()
    state = {j.get("name"): float(j.get("value")) for g in root.iter("group_state") if g.get("name") == "default"
             for j in g.iter("joint")}
    np.testing.assert_array_equal(panda.scan("ready")[:7], [state[f"panda_joint{i}"] for i in range(1, 8)])
    for e in root.iter("disable_collisions"):  # every SRDF pair is disabled, with the SRDF's reason
        assert panda.acm.disabled[frozenset((e.get("link1"), e.get("link2")))] == e.get("reason")
    assert panda.projection == (0, 1) and panda.spec.robot.group == "arm"
