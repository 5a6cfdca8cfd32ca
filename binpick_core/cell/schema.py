"""The cell section of the config, as pydantic sections (``binpick_core.typed``): every field documented here.

The thesis cell is ``conf/cell/sintef_ur5.yaml`` (complete, every number cited); these classes hold only
generic defaults (frames ``base_link``/``tool0``, MoveIt's acceleration fallback, ACM sampling, zero poses).
A cell YAML that does not start from another with Hydra's ``defaults: [sintef_ur5, _self_]`` inherits nothing
else. docs/bring-your-own-cell.md renders these models' JSON schema (:func:`binpick_core.typed.reference`).

Frames: every pose of an obstacle, the bin, the scene and the regions is in the robot's *base frame*
(``robot.base_frame``, z up), as the thesis gives its poses; tool parts and the TCP are in ``robot.tip_frame``;
a shape with ``link`` set is in that link's frame and moves with it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from ..geometry import pose_matrix
from ..typed import Bool, Float, Int, Text, fail, from_dict, section, to_dict

THESIS_CELL = Path(__file__).resolve().parents[2] / "conf" / "cell" / "sintef_ur5.yaml"
CELL_SCHEMA_NODE = "_schema"  # Hydra's node of these defaults (tasks/config.py), which a cell YAML may compose
_SHAPE_FIELDS = {"box": ("size",), "cylinder": ("radius", "length"), "sphere": ("radius",), "plane": (),
                 "mesh": ("file",)}


Vec3 = Annotated[tuple[Float, ...], Field(min_length=3, max_length=3)]
Positive = Annotated[Float, Field(gt=0)]
Names = tuple[Text, ...]


@section(path="pose")
class PoseSpec:
    """A pose: translation [m] and URDF roll-pitch-yaw [rad] (R = Rz(yaw)·Ry(pitch)·Rx(roll))."""
    xyz: Vec3 = Field((0.0, 0.0, 0.0), description="translation [m]")
    rpy: Vec3 = Field((0.0, 0.0, 0.0), description="roll, pitch, yaw [rad]")

    @property
    def matrix(self) -> np.ndarray:
        return pose_matrix(self.xyz, self.rpy)


@section(path="shape")
class ShapeSpec:
    """One collision shape (obstacle or tool part). Give only the dimensions its ``type`` uses.

    box: ``size`` (x, y, z); cylinder: ``radius``, ``length`` (along local z, centred); sphere: ``radius``;
    plane: the half-space below the local xy-plane (z ≤ 0; an infinite floor); mesh: ``file`` (STL, OBJ, DAE,
    anything coal's assimp loader reads; a path or ``package://``) times ``scale``. Meshes collide as surfaces
    (triangles), as in MoveIt/FCL: a robot link entirely inside a closed mesh does not touch it."""
    name: Text = Field(description="unique name (also the label in the cell figure)")
    type: Literal["box", "cylinder", "sphere", "plane", "mesh"] = Field(description="the shape")
    size: Annotated[tuple[Positive, ...], Field(min_length=3, max_length=3)] | None = Field(
        None, description="box: edge lengths x, y, z [m]")
    radius: Positive | None = Field(None, description="cylinder, sphere: radius [m]")
    length: Positive | None = Field(None, description="cylinder: length along its local z [m]")
    file: Text | None = Field(None, description="mesh: file path or package:// URI")
    scale: Annotated[tuple[Positive, ...], Field(min_length=3, max_length=3)] = Field(
        (1.0, 1.0, 1.0), description="mesh: scale per axis")
    xyz: Vec3 = Field((0.0, 0.0, 0.0), description="position of the shape's centre/origin [m]")
    rpy: Vec3 = Field((0.0, 0.0, 0.0), description="orientation, roll-pitch-yaw [rad]")
    link: Text | None = Field(None, description="robot link/frame it is fixed to (null: the world for obstacles, "
                                                "robot.tip_frame for tool parts)")
    touches: Names = Field((), description="obstacles: fixed bodies it may overlap (joined parts, one standing "
                                           "in another); any other overlap of fixed bodies is an error")

    @model_validator(mode="after")
    def _dimensions(self):
        used = _SHAPE_FIELDS[self.type]
        for f in ("size", "radius", "length", "file"):
            value = getattr(self, f)
            if f in used and value is None:
                fail(f, f"a {self.type} needs {f}")
            if f not in used and value is not None:
                fail(f, f"a {self.type} has no {f}; it uses {', '.join(used) or 'only its pose'}")
        if self.type != "mesh" and self.scale != (1.0, 1.0, 1.0):
            fail("scale", "only meshes are scaled")
        return self

    @property
    def pose(self) -> np.ndarray:
        return pose_matrix(self.xyz, self.rpy)

    @property
    def dims(self) -> tuple:
        return {"box": lambda: self.size, "cylinder": lambda: (self.radius, self.length),
                "sphere": lambda: (self.radius,)}.get(self.type, lambda: ())()


@section(path="tool")
class ToolSpec:
    """The tool: collision parts fixed to the tip frame (unless they name a ``link``) and the TCP."""
    parts: tuple[ShapeSpec, ...] = Field((), description="collision shapes of the tool")
    tcp: PoseSpec = Field(PoseSpec(), description="tool centre point in robot.tip_frame (grasp poses are TCP "
                                                  "poses)")


@section(path="joint")
class JointLimitSpec:
    """Overrides for one joint (null: the URDF's value; acceleration: ``robot.limits.acceleration``)."""
    lower: Float | None = Field(None, description="lower position limit [rad or m]")
    upper: Float | None = Field(None, description="upper position limit [rad or m]")
    velocity: Positive | None = Field(None, description="maximum velocity [rad/s or m/s]")
    acceleration: Positive | None = Field(None, description="maximum acceleration [rad/s² or m/s²]")


Scaling = Annotated[Float, Field(gt=0, le=1)]


@section(path="limits")
class LimitsSpec:
    """Joint limits as MoveIt's joint_limits.yaml gives them: position and velocity from the URDF, acceleration
    from here (the URDF has none), each overridable per joint, then scaled by the two scaling factors."""
    velocity: Positive | None = Field(None, description="maximum velocity of every joint [rad/s] (null: the "
                                                        "URDF's per joint)")
    acceleration: Positive = Field(1.0, description="maximum acceleration of every joint [rad/s²]; 1.0 is "
                                                    "MoveIt's value for joints whose joint_limits.yaml gives none")
    velocity_scaling: Scaling | None = Field(None, description="MoveIt's max_velocity_scaling_factor (0, 1] "
                                                               "(null: the joint_limits.yaml's default, else 1.0)")
    acceleration_scaling: Scaling | None = Field(None, description="MoveIt's max_acceleration_scaling_factor (0, "
                                                                   "1] (null: the joint_limits.yaml's default, "
                                                                   "else 1.0)")
    joints: dict[str, JointLimitSpec] = Field({}, description="per-joint overrides, by URDF "
                                                                               "joint name")


@section(path="robot")
class RobotSpec:
    """The robot: its description files, frames, planning group, IK method and limits.

    Planning group: ``group`` (an SRDF group), or ``joints`` (URDF joint names), or ``chain`` (base and tip
    link: the joints between them); none: every joint. Only those joints are planned, IK'd and counted in the
    path length; every other joint is locked at its value in ``locked`` or else in the SRDF ``locked_state``."""
    urdf: Text | None = Field(None, description="URDF (or .xacro) file: a path or package://<package>/<path> "
                                                "(found in package_dirs and example-robot-data); null: the "
                                                "moveit_config's")
    srdf: Text | None = Field(None, description="SRDF file: groups, group states, disable_collisions (used in "
                                                "the ACM); null: the moveit_config's, if any")
    moveit_config: Text | None = Field(None, description="a MoveIt config package (folder or "
                                                         "package://<package>): its .setup_assistant names the "
                                                         "URDF/xacro and the SRDF, its config/joint_limits.yaml "
                                                         "the limits")
    xacro_args: dict[str, Text] = Field({}, description="xacro arguments (name: value), over "
                                                                         "the .setup_assistant's xacro_args")
    joint_limits: Text | None = Field(None, description="a MoveIt joint_limits.yaml (null: the moveit_config's "
                                                        "config/joint_limits.yaml, if any)")
    package_dirs: Names = Field((), description="extra folders holding the packages that package:// URIs name")
    base_frame: Text = Field("base_link", description="frame every pose of the cell is given in")
    tip_frame: Text = Field("tool0", description="frame the tool is fixed to (the IK's tip)")
    ik: Literal["auto", "analytic", "numeric"] = Field(
        "auto", description="auto: analytic for UR arms whose FK matches ur-analytic-ik, numeric otherwise")
    ik_seeds: Int = Field(32, ge=1, description="numeric IK: random restarts per pose (plus the start "
                                                "configuration)")
    group: Text | None = Field(None, description="planning group: an SRDF <group> name (needs srdf)")
    joints: Names | None = Field(None, description="planning group: URDF joint names")
    chain: Annotated[Names, Field(min_length=2, max_length=2)] | None = Field(
        None, description="planning group: [base link, tip link]")
    locked: dict[str, Float] = Field({}, description="values of joints outside the group")
    locked_state: Text | None = Field(None, description="SRDF <group_state> giving the values of joints outside "
                                                        "the group")
    projection: Names | None = Field(None, description="joints KPIECE/SBL project on (null: the group's first "
                                                       "two)")
    limits: LimitsSpec = Field(LimitsSpec(), description="velocity/acceleration (and position) limits")

    @model_validator(mode="after")
    def _files_and_group(self):
        if self.urdf is None and self.moveit_config is None:
            fail("urdf", "give the robot's URDF (robot.urdf) or a MoveIt config package (robot.moveit_config)")
        given = [f for f in ("group", "joints", "chain") if getattr(self, f) is not None]
        if len(given) > 1:
            fail(given[1], f"give one of group, joints, chain (also given: {given[0]})")
        if self.group is not None and self.srdf is None and self.moveit_config is None:
            fail("group", "an SRDF group needs robot.srdf")
        if self.locked_state is not None and self.srdf is None and self.moveit_config is None:
            fail("locked_state", "an SRDF group state needs robot.srdf")
        return self


@section(path="bin")
class BinSpec:
    """The bin: floor and four walls (boxes) around an inner bottom. The defaults are the thesis bin (seed
    Fig 7.25), the bin the detector and ranking use when none is given; a cell has a bin only with a ``bin:``
    section (``enabled: false`` keeps its numbers but removes it from the scene)."""
    enabled: Bool = Field(True, description="part of the collision scene")
    center: Vec3 = Field((0.55, 0.0, -0.035), description="centre of the inner bottom, base frame [m]")
    yaw: Float = Field(0.0, description="rotation about base z [rad]; bin x = short side, bin y = long side")
    inner: Annotated[tuple[Positive, ...], Field(min_length=2, max_length=2)] = Field(
        (0.26, 0.36), description="inner bottom, short × long side [m]")
    wall_height: Positive = Field(0.10, description="wall height above the inner bottom [m]")
    wall_thickness: Positive = Field(0.01, description="[m]")
    floor_thickness: Positive = Field(0.01, description="[m]")
    rests_on: Text | None = Field(None, description="the fixed body the bin stands on (e.g. table): their "
                                                    "contact is declared, an overlap is accepted")

    @staticmethod
    def from_dict(d: dict | None, where: str = "bin") -> "BinSpec":
        return from_dict(BinSpec, d, where)

    def to_dict(self) -> dict:
        return to_dict(self)

    @property
    def pose(self) -> np.ndarray:
        """Bin frame in the base frame: origin at the inner-bottom centre, x along the short side."""
        return pose_matrix(self.center, (0.0, 0.0, self.yaw))

    def corners(self) -> np.ndarray:
        """Inner-bottom corners (4×3) in the base frame, counter-clockwise from (-w/2, -l/2)."""
        w, l = self.inner
        local = np.array([[-w / 2, -l / 2, 0, 1], [w / 2, -l / 2, 0, 1], [w / 2, l / 2, 0, 1], [-w / 2, l / 2, 0, 1]])
        return (self.pose @ local.T).T[:, :3]

    def shapes(self) -> list[ShapeSpec]:
        """Floor and four walls as boxes in the base frame."""
        w, l = self.inner
        t, h, f = self.wall_thickness, self.wall_height, self.floor_thickness
        parts = [("bin_floor", (w + 2 * t, l + 2 * t, f), (0, 0, -f / 2)),
                 ("bin_wall_xm", (t, l + 2 * t, h), (-(w + t) / 2, 0, h / 2)),
                 ("bin_wall_xp", (t, l + 2 * t, h), ((w + t) / 2, 0, h / 2)),
                 ("bin_wall_ym", (w, t, h), (0, -(l + t) / 2, h / 2)),
                 ("bin_wall_yp", (w, t, h), (0, (l + t) / 2, h / 2))]
        P = self.pose
        out = []
        for name, size, xyz in parts:
            c = P @ np.array([*xyz, 1.0])
            out.append(ShapeSpec(name, "box", size=tuple(float(s) for s in size), xyz=tuple(float(v) for v in c[:3]),
                                 rpy=(0.0, 0.0, float(self.yaw))))
        return out


@section(path="scene")
class SceneSpec:
    """A MoveIt ``.scene`` file (what "Export scene" writes: boxes, cylinders, spheres, planes, meshes), imported
    as world obstacles named ``<scene object>`` (``<object>_<k>`` for its k-th shape when it has several)."""
    file: Text = Field(description="the .scene file (path or package://)")
    pose: PoseSpec = Field(PoseSpec(), description="the scene's frame in the base frame")


@section(path="acm")
class AcmSpec:
    """Sampling of the allowed-collision matrix (as MoveIt's setup assistant does)."""
    samples: Int = Field(10000, ge=100, description="random configurations")
    seed: Int = Field(0, ge=0, description="their seed")


@section(path="cell")
class CellSpec:
    """The whole cell: ``cell:`` in the config."""
    name: Text = Field(description="the cell's name (in figures, reports, the ACM file)")
    robot: RobotSpec = Field(description="the robot")
    scan_configurations: dict[str, tuple[Float, ...] | Text] = Field(
        min_length=1, description="named start configurations: values of the group's joints, or an SRDF "
                                  "group_state name; the first is the default start")
    tool: ToolSpec = Field(ToolSpec(), description="tool parts and TCP")
    obstacles: tuple[ShapeSpec, ...] = Field((), description="static obstacles (world) or parts fixed to robot "
                                                             "links")
    scene: SceneSpec | None = Field(None, description="a MoveIt .scene file imported as more obstacles")
    bin: BinSpec = Field(BinSpec(enabled=False), description="the bin (no bin: section, no bin)")
    acm: AcmSpec = Field(AcmSpec(), description="allowed-collision matrix sampling")

    @model_validator(mode="after")
    def _shapes(self):
        names = [s.name for s in self.tool.parts + self.obstacles]
        dup = next((n for n in names if names.count(n) > 1), None)
        if dup is not None:
            fail("", f"shape name {dup!r} is used twice; tool parts and obstacles need unique names")
        for i, s in enumerate(self.obstacles):
            if s.type == "plane" and s.link is not None:
                fail(f"obstacles[{i}].link", "a plane (infinite half-space) can only be fixed in the world")
        for i, s in enumerate(self.tool.parts):
            if s.type == "plane":
                fail(f"tool.parts[{i}].type", "a tool part cannot be an infinite plane")
            if s.touches:
                fail(f"tool.parts[{i}].touches", "only fixed obstacles declare contacts")
        return self

    # ---- reading -------------------------------------------------------------------------------------------
    @staticmethod
    def from_dict(d) -> "CellSpec":
        return from_dict(CellSpec, d, "cell")

    @staticmethod
    def from_yaml(path) -> "CellSpec":
        """A self-contained cell YAML (one with a Hydra ``defaults:`` list is composed by ``tasks.config``)."""
        from ..files import read_yaml
        d = read_yaml(path, "cell")
        if isinstance(d, dict) and d.get("defaults") == [CELL_SCHEMA_NODE, "_self_"]:
            d = {k: v for k, v in d.items() if k != "defaults"}  # the schema's defaults: the model's own
        if isinstance(d, dict) and "defaults" in d:
            fail("cell.defaults", f"{path} composes other cells; load it through Hydra (tasks.config.compose)")
        return CellSpec.from_dict(d)

    @staticmethod
    def default() -> "CellSpec":
        """The thesis cell, ``conf/cell/sintef_ur5.yaml``."""
        return CellSpec.from_yaml(THESIS_CELL)

    def to_dict(self) -> dict:
        return to_dict(self)

    # ---- files ---------------------------------------------------------------------------------------------
    def _moveit(self) -> dict:
        from .moveit import setup
        return setup(self.robot) if self.robot.moveit_config is not None else {}

    def resolved_urdf(self) -> str:
        """The URDF file pinocchio reads: ``robot.urdf`` or the MoveIt config's, a ``.xacro`` expanded (with the
        config's xacro_args under ``robot.xacro_args``) to a file in the cache."""
        from .geometry_io import resolve
        from .moveit import expand_xacro, roots_with_config
        r = self.robot
        if r.urdf is not None:
            path, args = resolve(r.urdf, r.package_dirs, "cell.robot.urdf"), {}
        else:
            m = self._moveit()
            path, args = resolve(m["urdf"], (), "cell.robot.moveit_config"), m["xacro_args"]
        if path.endswith(".xacro"):
            return expand_xacro(path, {**args, **r.xacro_args}, roots_with_config(r), "cell.robot.urdf")
        return path

    @property
    def srdf(self) -> str | None:
        """The SRDF's path (resolved), or None."""
        from .geometry_io import resolve
        if self.robot.srdf is not None:
            return resolve(self.robot.srdf, self.robot.package_dirs, "cell.robot.srdf")
        return self._moveit().get("srdf")

    @property
    def joint_limits_file(self) -> str | None:
        """The MoveIt joint_limits.yaml's path (resolved), or None."""
        from .geometry_io import resolve
        if self.robot.joint_limits is not None:
            return resolve(self.robot.joint_limits, self.robot.package_dirs, "cell.robot.joint_limits")
        return self._moveit().get("joint_limits")

    def files(self) -> dict:
        """Every file the cell is made of, by role: URDF (and its meshes), SRDF, joint limits, mesh shapes,
        scene."""
        from .geometry_io import resolve, urdf_mesh_files
        pk = self.robot.package_dirs
        out = {"robot.urdf": self.resolved_urdf()}
        if self.srdf is not None:
            out["robot.srdf"] = self.srdf
        if self.joint_limits_file is not None:
            out["robot.joint_limits"] = self.joint_limits_file
        for i, m in enumerate(urdf_mesh_files(out["robot.urdf"], pk)):
            out[f"robot.urdf.meshes[{i}]"] = m
        for where, shapes in (("tool.parts", self.tool.parts), ("obstacles", self.obstacles)):
            for i, s in enumerate(shapes):
                if s.type == "mesh":
                    out[f"{where}[{i}].file"] = resolve(s.file, pk, f"cell.{where}[{i}].file")
        if self.scene is not None:
            out["scene.file"] = resolve(self.scene.file, pk, "cell.scene.file")
        return out

    def file_hashes(self) -> dict:
        from .geometry_io import file_sha256
        return {role: {"path": p, "sha256": file_sha256(p)} for role, p in self.files().items()}

    def description(self) -> dict:
        """The cell as data without where its files are (a path field says only whether it is set): with the
        files' sha256 (:meth:`content_hash`) what the cell is, wherever it is installed."""
        return _without_locations(self.to_dict())

    def content_hash(self, file_hashes: dict | None = None) -> str:
        """Stable hash of the description *and* every file's content (16 hex digits); independent of where
        the files are installed. ``file_hashes``: :meth:`file_hashes` when the caller has it already."""
        import hashlib
        import json
        h = hashlib.sha256(json.dumps(self.description(), sort_keys=True, default=str).encode())
        for role, f in sorted((file_hashes or self.file_hashes()).items()):
            h.update(f"{role}={f['sha256']}".encode())
        return h.hexdigest()[:16]

    def resolved(self) -> dict:
        """The whole cell as data with its files' paths and hashes: what config.json and the map record (the
        files found and hashed once)."""
        files = self.file_hashes()
        return {"spec": self.to_dict(), "files": files, "hash": self.content_hash(files)}

    # short names the collision code reads
    tool_parts = property(lambda self: self.tool.parts)
    acm_samples = property(lambda self: self.acm.samples)
    acm_seed = property(lambda self: self.acm.seed)




def path_fields(cell: dict):
    """(get, put) of every file path in a plain cell dict: the robot's files and package folders, mesh shapes'
    files, the scene."""
    def field(d, k):
        return (lambda: d[k]), (lambda v: d.__setitem__(k, v))

    robot = cell.get("robot") or {}
    out = [field(robot, k) for k in ("urdf", "srdf", "moveit_config", "joint_limits") if robot.get(k)]
    dirs = robot.get("package_dirs") or []
    out += [field(dirs, i) for i in range(len(dirs))]
    for shapes in ((cell.get("tool") or {}).get("parts") or [], cell.get("obstacles") or []):
        out += [field(s, "file") for s in shapes if isinstance(s, dict) and s.get("file")]
    if isinstance(cell.get("scene"), dict) and cell["scene"].get("file"):
        out.append(field(cell["scene"], "file"))
    return out


# Keys that name where a file is, not what it holds: its content enters the hash by role (``files()``), so the
# same cell copied to another folder (or shipped to a node) keeps its hash and its sweep id.
LOCATION_KEYS = ("urdf", "srdf", "package_dirs", "file", "moveit_config", "joint_limits")


def _without_locations(d):
    if isinstance(d, dict):
        return {k: (v is not None) if k in LOCATION_KEYS else _without_locations(v) for k, v in d.items()}
    if isinstance(d, list | tuple):
        return [_without_locations(v) for v in d]
    return d


if __name__ == "__main__":  # python -m binpick_core.cell.schema: the reference in docs/bring-your-own-cell.md
    from ..typed import reference
    print(reference(CellSpec, "cell"))
