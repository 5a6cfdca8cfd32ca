"""The robot cell: robot (URDF/SRDF), tool geometry, static obstacles, bin, scan configurations -> one Cell.

A :class:`CellSpec` is a plain, hashable description (dict/YAML-able). :func:`build_cell` turns it into an
immutable :class:`Cell` holding the pinocchio model and two collision models over the same objects: the
exact meshes and their convex hulls (hull ⊇ mesh, used as a fast exact pre-filter by ``collision``).

Frames: every pose in a spec (obstacles, bin, grasps, regions) is given in the robot's *base frame*
(``robot.base_frame``, by default ``base_link``, z up; not the UR controller's ``base`` = Rz(π)·``base_link``,
which would put the bin on the ±π pan limits — README, Design), as the thesis gives its poses. The tool parts
and the TCP are given in ``robot.tip_frame`` (``tool0``).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import os
import sysconfig
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import BinpickError, check_keys, checked_number


def robot_data_share() -> str:
    """The ``share`` folder of the example-robot-data wheel (package root for ``package://`` URIs)."""
    for base in (sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]):
        p = Path(base) / "cmeel.prefix" / "share"
        if (p / "example-robot-data").is_dir():
            return str(p)
    raise BinpickError("robot.urdf: example-robot-data is not installed; `pip install example-robot-data` "
                       "or give robot.urdf a path")


DEFAULT_URDF = "example-robot-data/robots/ur_description/urdf/ur5_joint_limited_robot.urdf"

# Our estimates of the SINTEF cell (seed Fig 7.1, 7.3, 7.4, 7.9); every number is overridable.
DEFAULT_SPEC: dict[str, Any] = {
    "name": "sintef_ur5",
    "robot": {
        "urdf": None,  # None -> the UR5 (joint-limited, ±π) shipped in example-robot-data
        "srdf": None,
        "package_dirs": [],
        "base_frame": "base_link",
        "tip_frame": "tool0",
        "ik": "auto",  # auto: analytic for UR models, numeric otherwise
        "max_velocity": 3.14159265,  # rad/s, UR5 180°/s per joint
        "max_acceleration": 3.14159265,  # rad/s², UR5 "default" joint acceleration (UR teach pendant: 80°/s² .. 2500)
    },
    "tool": {
        # tool0 frame: z out of the flange. Camera housing hangs below the flange, the L-shaped suction
        # gripper comes out of the housing's far edge and turns back towards the flange axis.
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
    "bin": {
        "enabled": True,
        "center": [0.55, 0.0, -0.035],  # centre of the inner bottom, base frame
        "yaw": 0.0,  # rotation of the bin about base z; bin x = short side, bin y = long side
        "inner": [0.26, 0.36],  # inner bottom, short x long [m] (seed Fig 7.25)
        "wall_height": 0.10,
        "wall_thickness": 0.01,
        "floor_thickness": 0.01,
    },
    # Camera ~0.55 m above the bin, looking down (seed §7.1.1: Zivid optimal range 50-60 cm).
    "scan_configurations": {
        "north": [-0.2, -1.4, 1.077, -1.248, -1.5708, -0.2],
    },
    "acm": {"samples": 10000, "seed": 0},
}


def _vec(v, n, field_name):
    try:
        a = np.asarray(v, dtype=float).reshape(-1)
    except Exception:
        raise BinpickError(f"{field_name}: expected {n} numbers, got {v!r}") from None
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise BinpickError(f"{field_name}: expected {n} finite numbers, got {v!r}")
    return a


def rpy_matrix(rpy) -> np.ndarray:
    """URDF convention: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def pose_matrix(xyz=(0, 0, 0), rpy=(0, 0, 0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(rpy)
    T[:3, 3] = xyz
    return T


_SHAPE_DIMS = {"box": ("size",), "cylinder": ("radius", "length"), "sphere": ("radius",)}


@dataclass(frozen=True)
class Shape:
    """A primitive: box (size xyz), cylinder (radius, length along local z) or sphere (radius)."""
    name: str
    type: str
    dims: tuple
    xyz: tuple = (0.0, 0.0, 0.0)
    rpy: tuple = (0.0, 0.0, 0.0)

    @staticmethod
    def from_dict(d: dict, where: str) -> "Shape":
        if not isinstance(d, dict):
            raise BinpickError(f"{where}: expected a mapping with name/type/size, got {d!r}")
        name = d.get("name")
        if not name or not isinstance(name, str):
            raise BinpickError(f"{where}.name: every shape needs a non-empty name")
        kind = d.get("type")
        if kind in _SHAPE_DIMS:
            check_keys(d, ("name", "type", "xyz", "rpy") + _SHAPE_DIMS[kind], where)
        if kind == "box":
            dims = tuple(_vec(d.get("size"), 3, f"{where}.size"))
        elif kind == "cylinder":
            dims = (float(_vec([d.get("radius")], 1, f"{where}.radius")[0]),
                    float(_vec([d.get("length")], 1, f"{where}.length")[0]))
        elif kind == "sphere":
            dims = (float(_vec([d.get("radius")], 1, f"{where}.radius")[0]),)
        else:
            raise BinpickError(f"{where}.type: unknown shape type {kind!r}; use box, cylinder or sphere")
        if min(dims) <= 0:
            raise BinpickError(f"{where}: dimensions must be positive, got {dims}")
        xyz = tuple(_vec(d.get("xyz", [0, 0, 0]), 3, f"{where}.xyz"))
        rpy = tuple(_vec(d.get("rpy", [0, 0, 0]), 3, f"{where}.rpy"))
        return Shape(name, kind, tuple(float(x) for x in dims), xyz, rpy)

    def to_dict(self) -> dict:
        d = {"name": self.name, "type": self.type, "xyz": list(self.xyz), "rpy": list(self.rpy)}
        if self.type == "box":
            d["size"] = list(self.dims)
        elif self.type == "cylinder":
            d["radius"], d["length"] = self.dims
        else:
            d["radius"] = self.dims[0]
        return d

    def coal_geometry(self):
        import coal
        if self.type == "box":
            return coal.Box(*self.dims)
        if self.type == "cylinder":
            return coal.Cylinder(*self.dims)
        return coal.Sphere(self.dims[0])

    @property
    def pose(self) -> np.ndarray:
        return pose_matrix(self.xyz, self.rpy)


@dataclass(frozen=True)
class BinSpec:
    enabled: bool = True
    center: tuple = (0.55, 0.0, -0.035)
    yaw: float = 0.0
    inner: tuple = (0.26, 0.36)
    wall_height: float = 0.10
    wall_thickness: float = 0.01
    floor_thickness: float = 0.01

    @staticmethod
    def from_dict(d: dict, where: str = "bin") -> "BinSpec":
        d = dict(d or {})
        check_keys(d, BinSpec.__dataclass_fields__, where)
        if not isinstance(d.get("enabled", True), bool):
            raise BinpickError(f"{where}.enabled: must be true or false, got {d['enabled']!r}")
        b = BinSpec(enabled=d.get("enabled", True),
                    center=tuple(float(x) for x in _vec(d.get("center", BinSpec.center), 3, f"{where}.center")),
                    yaw=checked_number(d.get("yaw", 0.0), f"{where}.yaw"),
                    inner=tuple(float(x) for x in _vec(d.get("inner", BinSpec.inner), 2, f"{where}.inner")),
                    **{f: checked_number(d.get(f, getattr(BinSpec, f)), f"{where}.{f}", above=0)
                       for f in ("wall_height", "wall_thickness", "floor_thickness")})
        if min(b.inner) <= 0:
            raise BinpickError(f"{where}.inner: both sides must be > 0, got {list(b.inner)}")
        return b

    @property
    def pose(self) -> np.ndarray:
        """Bin frame in the base frame: origin at the inner-bottom centre, x along the short side."""
        return pose_matrix(self.center, (0.0, 0.0, self.yaw))

    def corners(self) -> np.ndarray:
        """Inner-bottom corners (4×3) in the base frame, counter-clockwise from (-w/2, -l/2)."""
        w, l = self.inner
        local = np.array([[-w / 2, -l / 2, 0, 1], [w / 2, -l / 2, 0, 1], [w / 2, l / 2, 0, 1], [-w / 2, l / 2, 0, 1]])
        return (self.pose @ local.T).T[:, :3]

    def shapes(self) -> list[Shape]:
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
            out.append(Shape(name, "box", tuple(float(s) for s in size), tuple(c[:3]), (0.0, 0.0, self.yaw)))
        return out

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}


@dataclass(frozen=True)
class CellSpec:
    """Plain description of a cell. ``CellSpec.from_dict(d)`` validates and names the bad field."""
    name: str
    urdf: str | None
    srdf: str | None
    package_dirs: tuple
    base_frame: str
    tip_frame: str
    ik: str
    max_velocity: float
    max_acceleration: float
    tool_parts: tuple
    tcp: tuple  # (xyz, rpy)
    obstacles: tuple
    bin: BinSpec
    scan_configurations: tuple  # ((name, (q...)), ...)
    acm_samples: int = 10000
    acm_seed: int = 0

    @staticmethod
    def default() -> "CellSpec":
        return CellSpec.from_dict(DEFAULT_SPEC)

    @staticmethod
    def from_dict(d: dict | None) -> "CellSpec":
        """Merge ``d`` over the defaults (top-level sections replace, ``robot``/``tool``/``bin``/``acm`` merge
        keys; unknown keys are refused)."""
        base = copy.deepcopy(DEFAULT_SPEC)
        d = copy.deepcopy(dict(d or {}))
        unknown = set(d) - set(base)
        if unknown:
            raise BinpickError(f"cell.{sorted(unknown)[0]}: unknown field; known fields are {sorted(base)}")
        for k in ("robot", "bin", "acm", "tool"):
            if k in d and d[k] is not None and not isinstance(d[k], dict):
                raise BinpickError(f"cell.{k}: expected a mapping, got {d[k]!r}")
            check_keys(d.get(k) or {}, DEFAULT_SPEC[k], f"cell.{k}")
            base[k].update(d.pop(k, None) or {})
        base.update(d)
        r = base["robot"]
        if r["ik"] not in ("auto", "analytic", "numeric"):
            raise BinpickError(f"cell.robot.ik: {r['ik']!r} is not one of auto, analytic, numeric")
        for f in ("max_velocity", "max_acceleration"):
            checked_number(r[f], f"cell.robot.{f}", above=0)
        parts = tuple(Shape.from_dict(p, f"cell.tool.parts[{i}]") for i, p in enumerate(base["tool"]["parts"] or []))
        tcp = base["tool"].get("tcp") or {}
        check_keys(tcp, ("xyz", "rpy"), "cell.tool.tcp")
        tcp = (tuple(_vec(tcp.get("xyz", [0, 0, 0]), 3, "cell.tool.tcp.xyz")),
               tuple(_vec(tcp.get("rpy", [0, 0, 0]), 3, "cell.tool.tcp.rpy")))
        obstacles = tuple(Shape.from_dict(o, f"cell.obstacles[{i}]") for i, o in enumerate(base["obstacles"] or []))
        names = [s.name for s in parts + obstacles]
        if len(set(names)) != len(names):
            dup = next(n for n in names if names.count(n) > 1)
            raise BinpickError(f"cell: shape name {dup!r} is used twice; tool parts and obstacles need unique names")
        scans = base["scan_configurations"]
        if not isinstance(scans, dict) or not scans:
            raise BinpickError("cell.scan_configurations: give at least one named joint configuration")
        scan = []
        for k, q in scans.items():
            try:
                qa = np.asarray(q, dtype=float).reshape(-1)
            except Exception:
                raise BinpickError(f"cell.scan_configurations.{k}: expected a list of joint values, got {q!r}") from None
            if not np.all(np.isfinite(qa)):
                raise BinpickError(f"cell.scan_configurations.{k}: joint values must be finite")
            scan.append((str(k), tuple(float(x) for x in qa)))
        acm = base["acm"]
        samples = checked_number(acm.get("samples", 10000), "cell.acm.samples", integer=True, minimum=100)
        acm_seed = checked_number(acm.get("seed", 0), "cell.acm.seed", integer=True, minimum=0)
        for f in ("urdf", "srdf"):
            if r[f] is not None and not isinstance(r[f], str):
                raise BinpickError(f"cell.robot.{f}: expected a file path, got {r[f]!r}")
        return CellSpec(name=str(base["name"]), urdf=r["urdf"], srdf=r["srdf"],
                        package_dirs=tuple(str(p) for p in r["package_dirs"] or ()),
                        base_frame=str(r["base_frame"]), tip_frame=str(r["tip_frame"]), ik=r["ik"],
                        max_velocity=float(r["max_velocity"]), max_acceleration=float(r["max_acceleration"]),
                        tool_parts=parts, tcp=tcp, obstacles=obstacles, bin=BinSpec.from_dict(base["bin"], "cell.bin"),
                        scan_configurations=tuple(scan), acm_samples=samples, acm_seed=acm_seed)

    @staticmethod
    def from_yaml(path: str | os.PathLike) -> "CellSpec":
        import yaml  # PyYAML comes with hydra-core / omegaconf
        with open(path) as f:
            return CellSpec.from_dict(yaml.safe_load(f))

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "robot": {"urdf": self.urdf, "srdf": self.srdf, "package_dirs": list(self.package_dirs),
                      "base_frame": self.base_frame, "tip_frame": self.tip_frame, "ik": self.ik,
                      "max_velocity": self.max_velocity, "max_acceleration": self.max_acceleration},
            "tool": {"parts": [p.to_dict() for p in self.tool_parts],
                     "tcp": {"xyz": list(self.tcp[0]), "rpy": list(self.tcp[1])}},
            "obstacles": [o.to_dict() for o in self.obstacles],
            "bin": self.bin.to_dict(),
            "scan_configurations": {k: list(q) for k, q in self.scan_configurations},
            "acm": {"samples": self.acm_samples, "seed": self.acm_seed},
        }

    def resolved_urdf(self) -> str:
        return self.urdf if self.urdf is not None else os.path.join(robot_data_share(), DEFAULT_URDF)

    def package_roots(self) -> list[str]:
        roots = list(self.package_dirs)
        try:
            roots.append(robot_data_share())
        except BinpickError:
            pass
        return roots

    def content_hash(self) -> str:
        """Stable hash of the description *and* the URDF/SRDF file contents (16 hex digits)."""
        h = hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True, default=str).encode())
        for p in (self.resolved_urdf(), self.srdf):
            if p and os.path.isfile(p):
                h.update(Path(p).read_bytes())
        return h.hexdigest()[:16]


@dataclass(frozen=True, eq=False)
class Cell:
    """Immutable built cell. Mutable scratch (``pin.Data``/``GeometryData``) lives in the users
    (checkers, IK solvers), one per thread/planner, as pinocchio intends."""
    spec: CellSpec
    hash: str
    model: Any  # pin.Model
    mesh_model: Any  # pin.GeometryModel with exact meshes
    hull_model: Any  # same objects, meshes replaced by their convex hulls
    geom_links: tuple  # link name per geometry object
    static_geoms: frozenset  # indices of geometry fixed in the world
    base_pose: Any  # pin.SE3, base frame in the model's world
    tip_frame_id: int
    tcp: Any  # pin.SE3, TCP in the tip frame
    lower: np.ndarray
    upper: np.ndarray
    acm: Any  # collision.AllowedCollisionMatrix
    scan_configurations: dict = field(default_factory=dict)

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def joint_names(self) -> list[str]:
        return [self.model.names[i] for i in range(1, self.model.njoints)]

    def scan(self, name: str | None = None) -> np.ndarray:
        if name is None:
            name = next(iter(self.scan_configurations))
        if name not in self.scan_configurations:
            raise BinpickError(f"scan configuration {name!r} is unknown; this cell has {list(self.scan_configurations)}")
        return self.scan_configurations[name].copy()

    def tcp_pose(self, q, data=None) -> np.ndarray:
        """TCP pose (4×4) in the base frame, by pinocchio FK."""
        import pinocchio as pin
        data = data or self.model.createData()
        pin.framesForwardKinematics(self.model, data, np.asarray(q, float))
        return (self.base_pose.inverse() * data.oMf[self.tip_frame_id] * self.tcp).homogeneous


def _load_robot(spec: CellSpec):
    import pinocchio as pin
    urdf = spec.resolved_urdf()
    if not os.path.isfile(urdf):
        raise BinpickError(f"cell.robot.urdf: file {urdf!r} does not exist; give the path of a URDF file")
    try:
        model, mesh_model, _ = pin.buildModelsFromUrdf(urdf, package_dirs=spec.package_roots(),
                                                       geometry_types=[pin.COLLISION, pin.VISUAL])
    except Exception as e:  # pinocchio raises ValueError/RuntimeError with the parser's message
        raise BinpickError(f"cell.robot.urdf: cannot load {urdf!r}: {str(e).strip().splitlines()[0] if str(e) else e}") from None
    for f in ("base_frame", "tip_frame"):
        name = getattr(spec, f)
        if not model.existFrame(name):
            raise BinpickError(f"cell.robot.{f}: link/frame {name!r} is not in the URDF; "
                               f"frames are {[fr.name for fr in model.frames][1:]}")
    if model.nq != model.nv or model.nq == 0:
        raise BinpickError("cell.robot.urdf: only chains of revolute/prismatic joints are supported")
    return model, mesh_model


def build_cell(spec: CellSpec | dict | None = None, cache_dir: str | os.PathLike | None = None) -> Cell:
    """Build and validate a cell. Scan configurations must be inside the joint limits and collision-free."""
    import pinocchio as pin

    from . import collision

    if not isinstance(spec, CellSpec):
        spec = CellSpec.from_dict(spec)
    model, mesh_model = _load_robot(spec)
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    base_pose = data.oMf[model.getFrameId(spec.base_frame)]
    tip_id = model.getFrameId(spec.tip_frame)
    tip_frame = model.frames[tip_id]

    links = [model.frames[go.parentFrame].name for go in mesh_model.geometryObjects]
    static = {i for i, go in enumerate(mesh_model.geometryObjects) if go.parentJoint == 0}
    for part in spec.tool_parts:  # rigidly attached to the tip frame's joint
        placement = tip_frame.placement * pin.SE3(part.pose)
        mesh_model.addGeometryObject(pin.GeometryObject(part.name, tip_frame.parentJoint, tip_id, placement,
                                                        part.coal_geometry()))
        links.append(part.name)
    shapes = list(spec.obstacles) + (spec.bin.shapes() if spec.bin.enabled else [])
    for ob in shapes:
        placement = base_pose * pin.SE3(ob.pose)
        mesh_model.addGeometryObject(pin.GeometryObject(ob.name, 0, 0, placement, ob.coal_geometry()))
        static.add(len(links))
        links.append(ob.name)
    if len(set(links[len(links) - len(shapes) - len(spec.tool_parts):])) != len(shapes) + len(spec.tool_parts):
        raise BinpickError("cell: tool parts and obstacles must have unique names")
    robot_links = {fr.name for fr in model.frames}
    for s in list(spec.tool_parts) + shapes:
        if s.name in robot_links:
            raise BinpickError(f"cell: shape name {s.name!r} clashes with a URDF link; rename it")
    hull_model = collision.hull_model(mesh_model)

    chash = spec.content_hash()
    lower, upper = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
    draft = Cell(spec=spec, hash=chash, model=model, mesh_model=mesh_model, hull_model=hull_model,
                 geom_links=tuple(links), static_geoms=frozenset(static), base_pose=base_pose,
                 tip_frame_id=tip_id, tcp=pin.SE3(pose_matrix(*spec.tcp)), lower=lower, upper=upper, acm=None)
    acm = collision.load_or_compute_acm(draft, cache_dir)
    cell = dataclasses.replace(draft, acm=acm)
    collision.activate_pairs(cell)
    checker = collision.CollisionChecker(cell)
    scans = {}
    for name, q in spec.scan_configurations:
        qa = np.array(q, dtype=float)
        if qa.shape != (model.nq,):
            raise BinpickError(f"cell.scan_configurations.{name}: expected {model.nq} joint values, got {len(qa)}")
        if np.any(qa < lower - 1e-12) or np.any(qa > upper + 1e-12):
            j = int(np.argmax((qa < lower) | (qa > upper)))
            raise BinpickError(f"cell.scan_configurations.{name}: joint {cell.joint_names[j]} = {qa[j]:.4f} is outside "
                               f"its limits [{lower[j]:.4f}, {upper[j]:.4f}]")
        hit = checker.colliding_pairs(qa)
        if hit:
            a, b = hit[0]
            raise BinpickError(f"cell.scan_configurations.{name}: configuration is in collision ({a} with {b}); "
                               f"choose other joint values")
        scans[name] = qa
    return dataclasses.replace(cell, scan_configurations=scans)
