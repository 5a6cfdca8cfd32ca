"""A MoveIt config package as the robot (conf/robots/kinova_jaco2_moveit_config, in the setup assistant's layout):
its xacro URDF expanded by the xacro package with its arguments, its SRDF, its joint_limits.yaml; the Kinova cell
built from it (conf/cell/kinova.yaml) sweeps, its paths pass the independent continuous check of the
certification tests and its execution times use joint_limits.yaml's limits and scaling factors. Truth: the YAML
file read here with plain PyYAML, the expanded URDF parsed with ElementTree."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import yaml

from binpick_core import BinpickError
from binpick_core.cell.build import CellSpec, build_cell
from sweep_helpers import compose, tiny_spec

PACKAGE = os.path.join(os.path.dirname(__file__), "..", "..", "conf", "robots", "kinova_jaco2_moveit_config")
JOINTS = [f"j2s6s200_joint_{i}" for i in range(1, 7)]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("BINPICK_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def _spec(*overrides):
    return CellSpec.from_dict(compose(["cell=kinova", "cell.acm.samples=300", *overrides])["cell"])


def _yaml_limits():
    """(velocity, acceleration) per joint as the package's joint_limits.yaml gives them, scaled by its default
    factors; a joint without an acceleration limit gets MoveIt's 1 rad/s² (the cell's robot.limits.acceleration)."""
    d = yaml.safe_load(open(os.path.join(PACKAGE, "config", "joint_limits.yaml")))
    jl = d["joint_limits"]
    v = np.array([jl[j]["max_velocity"] for j in JOINTS]) * d["default_velocity_scaling_factor"]
    a = np.array([jl[j]["max_acceleration"] if jl[j]["has_acceleration_limits"] else 1.0 for j in JOINTS])
    return v, a * d["default_acceleration_scaling_factor"]


def test_the_config_package_gives_urdf_srdf_and_limits(cache):
    spec = _spec()
    files = spec.files()
    assert files["robot.urdf"].startswith(str(cache / "urdf")) and files["robot.urdf"].endswith("kinova_jaco2.urdf")
    assert files["robot.srdf"].endswith("config/kinova_jaco2.srdf")
    assert files["robot.joint_limits"].endswith("config/joint_limits.yaml")
    assert any(p.endswith("kinova_description/meshes/arm.dae") for p in files.values())  # the included URDF's
    cell = build_cell(spec, cache_dir=cache)
    assert cell.planned_joints == JOINTS  # the SRDF's chain group
    v, a = _yaml_limits()
    np.testing.assert_allclose(cell.velocity_limits, v, rtol=1e-12)
    np.testing.assert_allclose(cell.acceleration_limits, a, rtol=1e-12)
    assert a[5] == pytest.approx(0.8)  # joint 6: no acceleration limit in the file -> 1.0 × 0.8
    # the cell's own values win over the file's
    c2 = build_cell(_spec("cell.robot.limits.velocity_scaling=1.0"), cache_dir=cache)
    np.testing.assert_allclose(c2.velocity_limits, v / 0.5, rtol=1e-12)


def test_xacro_arguments_reach_the_urdf_and_the_hash(cache):
    def mount_z(spec):
        root = ET.parse(spec.resolved_urdf()).getroot()
        j = next(e for e in root.findall("joint") if e.get("name") == "world_to_mount")
        return float(j.find("origin").get("xyz").split()[2])

    default, raised = _spec(), _spec("++cell.robot.xacro_args.mount_height='0.25'")
    assert mount_z(default) == 0.0 and mount_z(raised) == 0.25  # .setup_assistant's, then the cell's
    assert default.content_hash() != raised.content_hash()
    assert default.content_hash() == _spec().content_hash()  # expansion is deterministic


def test_a_missing_config_package_is_one_line(cache):
    with pytest.raises(BinpickError, match=r"^cell.robot.moveit_config: 'nowhere/x_moveit_config' is not a folder "
                                           r"\(looked at '.*nowhere/x_moveit_config'"):
        _spec("cell.robot.moveit_config=nowhere/x_moveit_config").files()
    with pytest.raises(BinpickError, match=r"^cell.robot.urdf: give the robot's URDF"):
        _spec("cell.robot.moveit_config=null")


@pytest.mark.slow
def test_the_kinova_cell_sweeps_and_its_paths_are_free_and_timed_by_joint_limits_yaml(local_ray, tmp_path):
    from test_certify import FclContinuousCheck

    from binpick_core.planning.metrics import execution_time
    from results.reduce import load_attempts
    from sweep.run import run_sweep
    spec = tiny_spec(tmp_path, ["cell=kinova", "store_waypoints=true"])
    out = run_sweep(spec, progress=False)
    assert os.path.isfile(out["map"])
    rows = load_attempts(spec.root, exclude=("goal",)).to_pylist()
    ok = [r for r in rows if r["outcome"] == "success"]
    assert len(ok) >= 10, f"only {len(ok)} Kinova paths in the tiny sweep"
    cell = build_cell(spec.cell_spec())
    ref = FclContinuousCheck(cell)
    v, a = _yaml_limits()
    continuous = [0, 3, 5]
    for r in ok:
        Q = np.array(r["path"])
        assert ref.check(Q) == "free", r["seed"]
        assert np.abs(np.diff(Q[:, continuous], axis=0)).max() < np.pi  # SO2: unwrapped, the short way
        assert r["execution_time"] == pytest.approx(execution_time(Q, v, a), rel=1e-12)
