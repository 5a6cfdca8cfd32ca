"""Cell building: bad input raises BinpickError naming the field; hashes and caches behave."""

from __future__ import annotations

import copy
import os
import shutil

import numpy as np
import pytest

from binpick_core import BinpickError
from binpick_core.cell.build import CellSpec, build_cell
from binpick_core.collision.acm import acm_path

THESIS = CellSpec.default().to_dict()  # conf/cell/sintef_ur5.yaml


def _spec(**over):
    """The thesis cell with sections merged over (mappings key by key, lists replaced: Hydra's rule)."""
    d = copy.deepcopy(THESIS)
    d["acm"]["samples"] = 200
    for k, v in over.items():
        if k in ("robot", "tool", "bin", "acm") and isinstance(v, dict):
            d[k].update(v)
        else:
            d[k] = v
    return d


SMALL = _spec()


def test_binpick_error_is_value_error():
    assert issubclass(BinpickError, ValueError)


@pytest.mark.parametrize("value,kw,ok", [
    (3, {}, True), (2.5, {"above": 0}, True), (np.float64(1), {}, True), (np.int64(4), {"integer": True}, True),
    (0, {"above": 0}, False), (-1, {"minimum": 0}, False), (float("inf"), {}, False), (float("nan"), {}, False),
    (True, {}, False), ("3", {}, False), (None, {}, False), (3.0, {"integer": True}, False),
])
def test_checked_number(value, kw, ok):
    from binpick_core import checked_number
    if ok:
        assert checked_number(value, "a.b", **kw) == value
    else:
        with pytest.raises(BinpickError, match=r"^a\.b: must be"):
            checked_number(value, "a.b", **kw)


def test_default_cell(cell):
    assert cell.nq == 6
    assert cell.joint_names[0] == "shoulder_pan_joint"
    assert np.allclose(cell.lower, -np.pi) and np.allclose(cell.upper, np.pi)
    assert np.array_equal(cell.scan(), THESIS["scan_configurations"]["north"])
    assert np.array_equal(cell.scan("north"), cell.scan())
    with pytest.raises(BinpickError, match="south"):
        cell.scan("south")
    # at the scan configuration the flange (tool0) looks straight down from ~0.55-0.6 m over the bin centre
    import pinocchio as pin
    data = cell.model.createData()
    pin.framesForwardKinematics(cell.model, data, cell.scan())
    F = (cell.base_pose.inverse() * data.oMf[cell.tip_frame_id]).homogeneous
    assert np.allclose(F[:3, 2], [0, 0, -1], atol=1e-3)
    assert np.allclose(F[:2, 3], cell.spec.bin.center[:2], atol=0.01)
    assert 0.5 < F[2, 3] - cell.spec.bin.center[2] < 0.65
    names = [go.name for go in cell.mesh_model.geometryObjects]
    for s in list(cell.spec.tool.parts) + list(cell.spec.obstacles) + cell.spec.bin.shapes():
        assert s.name in names
    assert cell.spec == CellSpec.default()
    assert CellSpec.from_dict(cell.spec.to_dict()) == cell.spec  # to_dict round trip


def test_tcp_pose_against_hand_chain(cell):
    """tcp_pose = base⁻¹ · tool0 · tcp, with the TCP 0.325 m along tool0's z and 0.06 m along its y."""
    import pinocchio as pin
    q = np.array([0.3, -1.1, 0.9, -0.4, 1.2, 0.7])
    data = cell.model.createData()
    pin.framesForwardKinematics(cell.model, data, q)
    tool0 = data.oMf[cell.model.getFrameId("tool0")].homogeneous
    base = data.oMf[cell.model.getFrameId("base_link")].homogeneous
    offset = np.eye(4)
    offset[:3, 3] = [0.0, 0.06, 0.325]
    assert np.abs(cell.tcp_pose(q) - np.linalg.inv(base) @ tool0 @ offset).max() < 1e-12


def test_missing_urdf(tmp_path):
    path = str(tmp_path / "no_such_robot.urdf")
    with pytest.raises(BinpickError, match=r"cell\.robot\.urdf") as e:
        build_cell(_spec(robot={"urdf": path}), cache_dir=tmp_path)
    assert "no_such_robot.urdf" in str(e.value)


def test_malformed_urdf(tmp_path):
    path = tmp_path / "garbage.urdf"
    path.write_text("this is <not a robot\x00 at all")
    with pytest.raises(BinpickError, match=r"cell\.robot\.urdf") as e:
        build_cell(_spec(robot={"urdf": str(path)}), cache_dir=tmp_path)
    assert "garbage.urdf" in str(e.value)


def test_urdf_without_joints(tmp_path):
    path = tmp_path / "rock.urdf"
    path.write_text('<robot name="rock"><link name="base_link"/><link name="tool0"/>'
                    '<joint name="j" type="fixed"><parent link="base_link"/><child link="tool0"/></joint></robot>')
    with pytest.raises(BinpickError, match=r"cell\.robot\.urdf"):
        build_cell(_spec(robot={"urdf": str(path)}), cache_dir=tmp_path)


@pytest.mark.parametrize("field", ["tip_frame", "base_frame"])
def test_unknown_frames(tmp_path, field):
    with pytest.raises(BinpickError, match=rf"cell\.robot\.{field}") as e:
        build_cell(_spec(robot={field: "flange_of_doom"}), cache_dir=tmp_path)
    assert "flange_of_doom" in str(e.value)


def test_missing_srdf(tmp_path):
    with pytest.raises(BinpickError, match=r"cell\.robot\.srdf"):
        build_cell(_spec(robot={"srdf": str(tmp_path / "nope.srdf")}), cache_dir=tmp_path)


def test_srdf_with_unknown_link(tmp_path):
    srdf = tmp_path / "user.srdf"
    srdf.write_text('<robot name="r"><disable_collisions link1="forearm_link" link2="hamster"/></robot>')
    with pytest.raises(BinpickError, match="hamster") as e:
        build_cell(_spec(robot={"srdf": str(srdf)}), cache_dir=tmp_path)
    assert "cell.robot.srdf" in str(e.value)


def test_user_srdf_pairs_are_disabled(tmp_path):
    srdf = tmp_path / "user.srdf"
    srdf.write_text('<robot name="r"><disable_collisions link1="forearm_link" link2="kinect_post" '
                    'reason="User"/></robot>')
    c = build_cell(_spec(robot={"srdf": str(srdf)}), cache_dir=tmp_path)
    assert c.acm.disabled[frozenset(("forearm_link", "kinect_post"))] == "User"
    active = {frozenset((c.geom_links[p.first], c.geom_links[p.second])) for p in c.mesh_model.collisionPairs}
    assert frozenset(("forearm_link", "kinect_post")) not in active
    assert frozenset(("forearm_link", "table")) in active


def _table_only_collision(cell, checker):
    rng = np.random.default_rng(0)
    for _ in range(20000):
        q = np.clip(cell.scan() + rng.normal(0, 0.6, cell.nq), cell.lower, cell.upper)
        hits = checker.colliding_pairs(q)
        if hits and all("table" in h for h in hits):
            return q, hits
    raise AssertionError("no configuration found that only hits the table")


def test_scan_configuration_in_collision(cell, checker, tmp_path):
    q, hits = _table_only_collision(cell, checker)
    assert checker.mesh_in_collision(q)
    spec = _spec(scan_configurations={"north": list(cell.scan()), "dive": [float(x) for x in q]})
    with pytest.raises(BinpickError, match=r"cell\.scan_configurations\.dive") as e:
        build_cell(spec, cache_dir=tmp_path)
    assert "collision" in str(e.value) and "table" in str(e.value)


def test_scan_configuration_out_of_limits(cell, tmp_path):
    q = list(cell.scan())
    q[1] = 3.5
    with pytest.raises(BinpickError, match=r"cell\.scan_configurations\.high") as e:
        build_cell(_spec(scan_configurations={"high": q}), cache_dir=tmp_path)
    assert "shoulder_lift_joint" in str(e.value) and "limits" in str(e.value)


def test_scan_configuration_bad_values(tmp_path):
    with pytest.raises(BinpickError, match=r"cell\.scan_configurations\.short"):
        build_cell(_spec(scan_configurations={"short": [0.0, 0.0, 0.0]}), cache_dir=tmp_path)
    with pytest.raises(BinpickError, match=r"cell\.scan_configurations\.nan"):
        CellSpec.from_dict(_spec(scan_configurations={"nan": [0, 0, float("nan"), 0, 0, 0]}))
    with pytest.raises(BinpickError, match=r"cell\.scan_configurations"):
        CellSpec.from_dict(_spec(scan_configurations={}))


@pytest.mark.parametrize("d, field", [
    ({"robots": {}}, "cell.robots"),
    ({"robot": {"ik": "magic"}}, "cell.robot.ik"),
    ({"robot": {"colour": "red"}}, "cell.robot.colour"),
    ({"robot": {"limits": {"velocity": 0}}}, "cell.robot.limits.velocity"),
    ({"robot": {"limits": {"acceleration": -1}}}, "cell.robot.limits.acceleration"),
    ({"robot": {"limits": {"velocity_scaling": 1.5}}}, "cell.robot.limits.velocity_scaling"),
    ({"robot": {"limits": {"joints": {"elbow_joint": {"velocty": 1}}}}}, "cell.robot.limits.joints.elbow_joint.velocty"),
    ({"robot": {"group": "arm"}}, "cell.robot.group"),  # an SRDF group without an SRDF
    ({"obstacles": [{"name": "x", "type": "mesh"}]}, "cell.obstacles[0].file"),
    ({"obstacles": [{"name": "x", "type": "box", "size": [1, 1, 1], "scale": [2, 2, 2]}]}, "cell.obstacles[0].scale"),
    ({"obstacles": [{"name": "x", "type": "plane", "link": "tool0"}]}, "cell.obstacles[0].link"),
    ({"robot": {"urdf": 5}}, "cell.robot.urdf"),
    ({"robot": "ur5"}, "cell.robot"),
    ({"acm": {"samples": 10}}, "cell.acm.samples"),
    ({"obstacles": [{"name": "x", "type": "cone", "radius": 1}]}, r"cell.obstacles[0].type"),
    ({"obstacles": [{"name": "x", "type": "box", "size": [1, 1]}]}, r"cell.obstacles[0].size"),
    ({"obstacles": [{"name": "x", "type": "box", "size": [1, 0, 1]}]}, r"cell.obstacles[0]"),
    ({"obstacles": [{"type": "box", "size": [1, 1, 1]}]}, r"cell.obstacles[0].name"),
    ({"obstacles": [{"name": "x", "type": "cylinder", "radius": 0.1}]}, r"cell.obstacles[0].length"),
    ({"tool": {"tcp": {"xyz": [0, 0]}}}, "cell.tool.tcp.xyz"),
    ({"bin": {"inner": [0.2, -0.1]}}, "cell.bin.inner"),
    ({"bin": {"wall_height": 0}}, "cell.bin.wall_height"),
    ({"bin": {"center": [0, 0]}}, "cell.bin.center"),
    # unknown keys and non-numbers: a typo must not silently keep the default
    ({"bin": {"heigth": 0.2}}, "cell.bin.heigth"),
    ({"bin": {"wall_height": "tall"}}, "cell.bin.wall_height"),
    ({"bin": {"enabled": "no"}}, "cell.bin.enabled"),
    ({"acm": {"sample": 500}}, "cell.acm.sample"),
    ({"tool": {"tcp": {"xzy": [0, 0, 0]}}}, "cell.tool.tcp.xzy"),
    ({"robot": {"limits": {"velocity": "fast"}}}, "cell.robot.limits.velocity"),
    ({"obstacles": [{"name": "a", "type": "box", "size": [1, 1, 1], "radius": 2}]}, "cell.obstacles[0].radius"),
])
def test_spec_validation_names_the_field(d, field):
    with pytest.raises(BinpickError) as e:
        CellSpec.from_dict(_spec(**d))
    assert str(e.value).startswith(field), str(e.value)
    assert e.value.field.startswith(field.split("[")[0])  # the path travels as data too


def test_duplicate_and_clashing_names(tmp_path):
    box = {"type": "box", "size": [0.1, 0.1, 0.1]}
    with pytest.raises(BinpickError, match="'table'"):
        CellSpec.from_dict(_spec(tool={"parts": [{"name": "table", **box}]}))
    with pytest.raises(BinpickError, match="wrist_1_link"):
        build_cell(_spec(obstacles=[{"name": "wrist_1_link", "xyz": [2, 2, 2], **box}]), cache_dir=tmp_path)


def test_content_hash_tracks_spec_and_urdf(tmp_path):
    a = CellSpec.default()
    assert a.content_hash() == CellSpec.default().content_hash()
    assert CellSpec.from_dict(_spec(bin={"yaw": 0.1})).content_hash() != a.content_hash()
    urdf = tmp_path / "ur5.urdf"
    shutil.copy(a.resolved_urdf(), urdf)
    s1 = CellSpec.from_dict(_spec(robot={"urdf": str(urdf)}))
    h1 = s1.content_hash()
    assert h1 == CellSpec.from_dict(SMALL).content_hash()  # the same bytes elsewhere: the same cell (a node's shipped copy, a moved folder)
    with open(urdf, "a") as f:
        f.write("\n<!-- edited -->\n")
    assert s1.content_hash() != h1


def test_acm_cache_file_written(tmp_path):
    c = build_cell(SMALL, cache_dir=tmp_path)
    f = acm_path(c, tmp_path)
    assert f.is_file()
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]
    c2 = build_cell(SMALL, cache_dir=tmp_path)  # from the cache
    assert c2.acm == c.acm and c2.hash == c.hash


# Today's DEFAULT_SPEC (the Python dict of defaults this schema replaced), frozen as it was: the YAML thesis cell
# must be the same cell.
FROZEN_DEFAULT_SPEC = {
    "name": "sintef_ur5",
    "robot": {"urdf": None, "srdf": None, "package_dirs": [], "base_frame": "base_link", "tip_frame": "tool0",
              "ik": "auto", "max_velocity": 3.14159265, "max_acceleration": 3.14159265},
    "tool": {
        "parts": [
            {"name": "camera_housing", "type": "box", "size": [0.12, 0.26, 0.11], "xyz": [0.0, 0.0, 0.06]},
            {"name": "gripper_arm", "type": "box", "size": [0.03, 0.03, 0.16], "xyz": [0.0, 0.10, 0.195]},
            {"name": "gripper_foot", "type": "box", "size": [0.03, 0.07, 0.03], "xyz": [0.0, 0.08, 0.29]},
            {"name": "suction_cup", "type": "cylinder", "radius": 0.012, "length": 0.02, "xyz": [0.0, 0.06, 0.315]},
        ],
        "tcp": {"xyz": [0.0, 0.06, 0.325], "rpy": [0.0, 0.0, 0.0]},
    },
    "obstacles": [
        {"name": "pedestal", "type": "cylinder", "radius": 0.11, "length": 0.80, "xyz": [0.0, 0.0, -0.4001]},
        {"name": "kinect_post", "type": "box", "size": [0.08, 0.08, 1.80], "xyz": [-0.45, 0.55, 0.10]},
        {"name": "kinect_arm", "type": "box", "size": [0.50, 0.06, 0.06], "xyz": [-0.20, 0.55, 0.97]},
        {"name": "table", "type": "box", "size": [0.80, 1.20, 0.04], "xyz": [0.65, 0.0, -0.065]},
    ],
    "bin": {"enabled": True, "center": [0.55, 0.0, -0.035], "yaw": 0.0, "inner": [0.26, 0.36], "wall_height": 0.10,
            "wall_thickness": 0.01, "floor_thickness": 0.01},
    "scan_configurations": {"north": [-0.2, -1.4, 1.077, -1.248, -1.5708, -0.2]},
    "acm": {"samples": 10000, "seed": 0},
}
# Measured with the code before the typed schema (DEFAULT_SPEC): collision answers of the default cell at 2000
# configurations uniform in the joint limits (numpy seed 2024) and its sampled ACM.
FROZEN_HITS = (1443, "112061b60a0bb5f7")
FROZEN_ACM = (32, "8774387f1d0ee155")  # the disable_collisions entries (the constant-distance pairs came later)


def _frozen_in_schema_terms() -> dict:
    d = copy.deepcopy(FROZEN_DEFAULT_SPEC)
    r = d["robot"]
    r["urdf"] = "package://example-robot-data/robots/ur_description/urdf/ur5_joint_limited_robot.urdf"
    r["limits"] = {"velocity": r.pop("max_velocity"), "acceleration": r.pop("max_acceleration")}
    d["obstacles"][2]["touches"] = ["kinect_post"]  # the joined Kinect mount, declared (binpick_core.cell.overlaps)
    return d


def test_yaml_thesis_cell_is_the_frozen_default_spec(cell, checker):
    import hashlib
    assert CellSpec.from_dict(_frozen_in_schema_terms()) == CellSpec.default() == cell.spec
    rng = np.random.default_rng(2024)
    Q = rng.uniform(cell.lower, cell.upper, (2000, cell.nq))
    hits = np.array([checker.in_collision(q) for q in Q])
    assert (int(hits.sum()), hashlib.sha256(hits.tobytes()).hexdigest()[:16]) == FROZEN_HITS
    disabled = sorted(line.strip() for line in cell.acm.to_srdf("x").splitlines() if "disable_collisions" in line)
    assert (len(cell.acm.disabled), hashlib.sha256("\n".join(disabled).encode()).hexdigest()[:16]) == FROZEN_ACM
    # the old single limits, now per joint: every joint at π rad/s and π rad/s²
    np.testing.assert_array_equal(cell.velocity_limits, np.full(6, 3.14159265))
    np.testing.assert_array_equal(cell.acceleration_limits, np.full(6, 3.14159265))
    assert cell.planned == tuple(range(6)) and cell.projection == (0, 1)


def test_schema_defaults_inherit_nothing():
    """A cell that does not start from the thesis cell gets no thesis part: no tool, obstacles or bin."""
    minimal = {"name": "bare", "robot": {"urdf": THESIS["robot"]["urdf"]},
               "scan_configurations": {"home": [0, -1.57, 0, -1.57, 0, 0]}}
    s = CellSpec.from_dict(minimal)
    assert s.tool.parts == () and s.obstacles == () and not s.bin.enabled and s.scene is None
    assert s.robot.limits.velocity is None and s.robot.limits.acceleration == 1.0  # URDF velocities, MoveIt's 1.0
    with pytest.raises(BinpickError, match=r"^cell\.robot: required") as e:
        CellSpec.from_dict({"name": "x", "scan_configurations": {"a": [0] * 6}})
    assert e.value.field == "cell.robot"


# ---- geometry: meshes and MoveIt scenes ---------------------------------------------------------------------------
def _unit_box_stl(path):
    from binpick_core.cell.geometry_io import box_mesh, write_stl
    write_stl(str(path), *box_mesh([1.0, 1.0, 1.0]))
    return str(path)


def _probe_configurations(cell, n_uniform=600, n_near=600, seed=5):
    """Uniform in the limits plus dives from the scan configuration (many touch the table and the tool)."""
    rng = np.random.default_rng(seed)
    near = np.clip(cell.scan() + rng.normal(0, 0.6, (n_near, cell.nq)), cell.lower, cell.upper)
    return np.vstack([rng.uniform(cell.lower, cell.upper, (n_uniform, cell.nq)), near])


def test_mesh_box_obstacle_and_tool_part_equal_the_primitive_boxes(cell, checker, tmp_path):
    """The table (obstacle) and the camera housing (tool part) as a scaled unit-box STL mesh give the same
    collision answers as the primitive boxes on 1200 configurations."""
    from binpick_core.collision.checker import CollisionChecker
    unit = _unit_box_stl(tmp_path / "unit_box.stl")
    d = copy.deepcopy(THESIS)
    for part in d["tool"]["parts"] + d["obstacles"]:
        if part["name"] in ("table", "camera_housing"):
            part.update(type="mesh", file=unit, scale=part.pop("size"))
    meshed = build_cell(d, cache_dir=tmp_path)
    assert meshed.acm == cell.acm
    mesh_checker = CollisionChecker(meshed)
    Q = _probe_configurations(cell)
    a = np.array([checker.in_collision(q) for q in Q])
    b = np.array([mesh_checker.in_collision(q) for q in Q])
    np.testing.assert_array_equal(a, b)
    touched = [q for q in Q[:300] if any({"table", "camera_housing"} & set(p) for p in checker.colliding_pairs(q))]
    assert len(touched) > 20  # the comparison covers contacts with both parts, not only free space
    assert {"robot.urdf", "tool.parts[0].file", "obstacles[3].file"} <= set(meshed.spec.files())


def test_missing_and_unreadable_mesh_files_are_one_line(tmp_path):
    for name, content in (("nowhere.stl", None), ("garbage.stl", "not a mesh at all")):
        path = tmp_path / name
        if content is not None:
            path.write_text(content)
        d = _spec(obstacles=[{"name": "thing", "type": "mesh", "file": str(path)}])
        with pytest.raises(BinpickError) as e:
            build_cell(d, cache_dir=tmp_path)
        msg = str(e.value)
        assert msg.startswith("cell.obstacles[0].file") and name in msg and "\n" not in msg, msg


SCENE = """binpick test scene
* table
0 0 0
0 0 0 1
1
box
0.8 1.2 0.04
0.65 0 -0.065
0 0 0 1
0 0 0 0
0
* fixture
{fx} {fy} {fz}
0 0 0.3826834 0.9238795
1
mesh
8 12
{vertices}
{triangles}
0 0 0
0 0 0 1
0.5 0.5 0.5 1
0
.
"""


def _scene_text(centre, size=0.1):
    from binpick_core.cell.geometry_io import box_mesh
    V, T = box_mesh([size] * 3)
    return SCENE.format(fx=centre[0], fy=centre[1], fz=centre[2],
                        vertices="\n".join(" ".join(f"{x:.9g}" for x in v) for v in V),
                        triangles="\n".join(" ".join(str(i) for i in t) for t in T))


def test_moveit_scene_with_a_box_and_a_mesh(cell, checker, tmp_path):
    """A .scene (new format) with the table as a box and a mesh cube: the table from the scene collides like the
    YAML's table, and the cube collides with the tool where the TCP of a chosen configuration is."""
    from binpick_core.collision.checker import CollisionChecker
    from binpick_core.cell.geometry_io import parse_scene
    rng = np.random.default_rng(11)
    q_probe = next(q for q in (np.clip(cell.scan() + rng.normal(0, 0.3, 6), cell.lower, cell.upper) for _ in range(500))
                   if not checker.in_collision(q) and np.linalg.norm(cell.tcp_pose(q)[:3, 3] - cell.tcp_pose(cell.scan())[:3, 3]) > 0.25)
    tcp = cell.tcp_pose(q_probe)[:3, 3]
    path = tmp_path / "cell.scene"
    path.write_text(_scene_text(tcp))
    shapes = parse_scene(path.read_text(), "test")
    assert [s["name"] for s in shapes] == ["table", "fixture"] and shapes[1]["type"] == "mesh"
    d = copy.deepcopy(THESIS)
    d["obstacles"] = [o for o in d["obstacles"] if o["name"] != "table"]
    d["scene"] = {"file": str(path)}
    c = build_cell(d, cache_dir=tmp_path)
    ch = CollisionChecker(c)
    assert any("fixture" in p for p in ch.colliding_pairs(q_probe))  # the mesh is where the scene put it
    assert not ch.colliding_pairs(c.scan())
    # away from the cube, the scene's table answers as the YAML's table
    Q = [q for q in _probe_configurations(cell, 400, 400, seed=8)
         if np.linalg.norm(cell.tcp_pose(q)[:3, 3] - tcp) > 0.6]
    assert len(Q) > 300
    np.testing.assert_array_equal([checker.in_collision(q) for q in Q], [ch.in_collision(q) for q in Q])
    assert "scene.file" in c.spec.files()


def test_scene_old_format_plane_and_errors(tmp_path):
    from binpick_core.cell.geometry_io import parse_scene
    old = "old\n* ball\n1\nsphere\n0.2\n1 2 3\n0 0 0 1\n0 0 0 0\n* floor\n1\nplane\n0 0 1 0.5\n0 0 0\n0 0 0 1\n0 0 0 0\n.\n"
    s = parse_scene(old, "t")
    assert s[0]["type"] == "sphere" and s[0]["dims"] == (0.2,)
    np.testing.assert_allclose(s[0]["pose"][:3, 3], [1, 2, 3])
    np.testing.assert_allclose(s[1]["pose"][:3, 3], [0, 0, -0.5])  # z + 0.5 ≤ 0: the floor's top at z = -0.5
    for bad, what in (("x\n* a\n1\ncone\n1 1\n0 0 0\n0 0 0 1\n0 0 0 0\n.\n", "cone"),
                      ("x\n* a\n1\nbox\n1 1\n", "ends early"), ("just text\n", "not a MoveIt .scene")):
        with pytest.raises(BinpickError, match=what):
            parse_scene(bad, "cell.scene.file")
    with pytest.raises(BinpickError, match=r"^cell\.scene\.file: .*no_such\.scene"):
        build_cell(_spec(scene={"file": str(tmp_path / "no_such.scene")}), cache_dir=tmp_path)


def test_shape_fixed_to_a_robot_link_moves_with_it(tmp_path):
    """An obstacle with ``link`` is part of the robot: it follows the link and is never 'environment'."""
    d = _spec(obstacles=THESIS["obstacles"] + [{"name": "cable_box", "type": "box", "size": [0.05, 0.05, 0.05],
                                                "link": "forearm_link", "xyz": [0.0, 0.0, 0.2]}])
    c = build_cell(d, cache_dir=tmp_path)
    i = c.geom_links.index("cable_box")
    assert i not in c.environment and i not in c.static_geoms and "cable_box" in c.attached
    import pinocchio as pin
    data, gd = c.model.createData(), pin.GeometryData(c.mesh_model)
    q = c.scan()
    pin.updateGeometryPlacements(c.model, data, c.mesh_model, gd, q)
    fid = c.model.getFrameId("forearm_link")
    pin.framesForwardKinematics(c.model, data, q)
    expect = data.oMf[fid].act(np.array([0.0, 0.0, 0.2]))
    np.testing.assert_allclose(gd.oMg[i].translation, expect, atol=1e-12)


def test_docs_reference_is_generated_from_the_schema():
    from binpick_core.cell.schema import CellSpec as Schema
    from binpick_core.typed import reference
    text = open(os.path.join(os.path.dirname(__file__), "..", "..", "docs", "bring-your-own-cell.md")).read()
    section = text.split("<!-- BEGIN GENERATED -->\n")[1].split("\n<!-- END GENERATED -->")[0]
    assert section == reference(Schema, "cell"), "regenerate: python -m binpick_core.cell.schema"


@pytest.mark.parametrize("name", ["sintef_ur5", "no_bin", "ur10", "panda", "kinova"])
def test_shipped_cells_spell_out_every_field(name):
    """`--cfg job` shows the whole cell and every field takes a plain override (no `+`): each shipped cell, as
    composed, holds every field of the schema, recursively."""
    from sweep_helpers import compose
    raw = compose([f"cell={name}"])["cell"]

    def same_keys(a, b, path="cell"):
        if isinstance(b, dict) and path not in ("cell.scan_configurations", "cell.robot.locked",
                                                "cell.robot.limits.joints"):
            assert set(a) == set(b) or path.startswith("cell.tool.parts") or path.startswith("cell.obstacles"), path
            for k in b:
                if k in a:
                    same_keys(a[k], b[k], f"{path}.{k}")
    same_keys(raw, CellSpec.from_dict(raw).to_dict())


def test_group_by_joint_list_or_chain_locks_the_rest(tmp_path):
    names = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint"]
    scan5 = THESIS["scan_configurations"]["north"][:5]
    c = build_cell(_spec(robot={"joints": names, "locked": {"wrist_3_joint": -0.2}},
                         scan_configurations={"north": scan5}), cache_dir=tmp_path)
    assert c.planned == (0, 1, 2, 3, 4) and c.lower[5] == c.upper[5] == -0.2
    np.testing.assert_array_equal(c.scan(), THESIS["scan_configurations"]["north"])
    np.testing.assert_array_equal(c.lock([0, 1, 2, 3, 4]), [0, 1, 2, 3, 4, -0.2])
    chain = CellSpec.from_dict(_spec(robot={"chain": ["base_link", "wrist_2_link"], "locked": {"wrist_3_joint": -0.2}},
                                     scan_configurations={"north": scan5}))
    assert build_cell(chain, cache_dir=tmp_path).planned == (0, 1, 2, 3, 4)
    with pytest.raises(BinpickError, match=r"^cell\.robot\.locked: joint 'wrist_3_joint' is outside"):
        build_cell(_spec(robot={"joints": names}, scan_configurations={"north": scan5}), cache_dir=tmp_path)
    with pytest.raises(BinpickError, match=r"^cell\.scan_configurations\.north: expected 5 joint values"):
        build_cell(_spec(robot={"joints": names, "locked": {"wrist_3_joint": -0.2}}), cache_dir=tmp_path)
    with pytest.raises(BinpickError, match=r"^cell\.robot\.projection"):
        build_cell(_spec(robot={"joints": names, "locked": {"wrist_3_joint": -0.2}, "projection": ["wrist_3_joint"]},
                         scan_configurations={"north": scan5}), cache_dir=tmp_path)
