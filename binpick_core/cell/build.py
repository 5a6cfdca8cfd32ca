"""The robot cell: robot (URDF/SRDF), planning group, limits, tool, obstacles, scene, bin -> one built Cell.

The description is a typed :class:`~binpick_core.cell.schema.CellSpec` (every field documented there; the thesis
cell is ``conf/cell/sintef_ur5.yaml``). :func:`build_cell` turns it into an immutable :class:`Cell` holding the
pinocchio model and two collision models over the same objects: the exact meshes and their convex hulls
(hull ⊇ mesh, used as a fast exact pre-filter by ``collision``).

Planning group: the cell keeps the robot's full configuration q (every URDF joint); joints outside the group
have ``lower == upper ==`` their locked value, so a planner over the full space never moves them, a path's
length and time count only the group's joints, and every consumer of q stays as it is.

Frames: every pose in a spec (obstacles, bin, grasps, regions) is given in the robot's *base frame*
(``robot.base_frame``, by default ``base_link``, z up; for the UR5 not the controller's ``base`` =
Rz(π)·``base_link``, which would put the bin on the ±π pan limits — README, Design), as the thesis gives its
poses. The tool parts and the TCP are given in ``robot.tip_frame`` (``tool0``).
"""

from __future__ import annotations

import dataclasses
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import BinpickError
from ..log import note, warn
from .overlaps import check_fixed_overlaps
from .schema import BinSpec, CellSpec, ShapeSpec
from .geometry_io import (package_roots, parse_scene, resolve, robot_data_share, scene_geometry, shape_geometry,
                          urdf_mesh_refs, urdf_package_dirs)
from ..typed import fail

__all__ = ["BinSpec", "Cell", "CellSpec", "ShapeSpec", "build_cell", "robot_data_share"]


@dataclass(frozen=True, eq=False)
class Cell:
    """Immutable built cell. Mutable scratch (``pin.Data``/``GeometryData``) lives in the users
    (checkers, IK solvers), one per thread/planner, as pinocchio intends. Every q is the full configuration."""
    spec: CellSpec
    hash: str
    model: Any  # pin.Model
    mesh_model: Any  # pin.GeometryModel with exact meshes
    hull_model: Any  # same objects, meshes replaced by their convex hulls
    geom_links: tuple  # link (or shape) name per geometry object
    static_geoms: frozenset  # indices of geometry fixed in the world (obstacles and the robot's fixed base)
    base_pose: Any  # pin.SE3, base frame in the model's world
    tip_frame_id: int
    tcp: Any  # pin.SE3, TCP in the tip frame
    lower: np.ndarray  # planning bounds: position limits; locked joints lower == upper == their value
    upper: np.ndarray
    acm: Any  # acm.AllowedCollisionMatrix
    scan_configurations: dict = field(default_factory=dict)  # name -> full q
    environment: frozenset = frozenset()  # geometry indices of the scene: obstacles, scene objects, bin
    attached: frozenset = frozenset()  # names of the shapes fixed to robot links (tool parts, ...)
    planned: tuple = ()  # q indices of the planning group's joints
    locked_q: np.ndarray | None = None  # full q holding the locked joints' values
    velocity_limits: np.ndarray | None = None  # per q index [rad/s], scaled; locked joints keep theirs
    acceleration_limits: np.ndarray | None = None  # per q index [rad/s²], scaled
    projection: tuple = (0, 1)  # q indices KPIECE/SBL project on
    continuous: tuple = ()  # q indices of the planned continuous joints over the whole turn (an SO2 in planning)

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def joint_names(self) -> list[str]:
        """Name of the joint of each coordinate of q (mimic joints have none: they follow their leader's)."""
        return list(_coordinates(self.model))

    @property
    def planned_joints(self) -> list[str]:
        """Names of the planning group's joints, in q order."""
        return [self.joint_names[i] for i in self.planned]

    def lock(self, q_group) -> np.ndarray:
        """The full configuration with the group's joints at ``q_group`` and the others at their locked values."""
        q = self.locked_q.copy()
        q[list(self.planned)] = np.asarray(q_group, float)
        return q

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


def _coordinates(model) -> dict:
    """Joint name -> q index, in q order, for the joints that own a coordinate (not the mimic joints that follow
    them; every other joint has one: continuous joints are read as revolute, see :func:`planning_urdf`)."""
    return {model.names[j]: model.joints[j].idx_q for j in range(1, model.njoints) if model.joints[j].nq > 0}


def _mimics(model) -> dict:
    """Mimic joint name -> (leader name, multiplier, offset), as pinocchio parsed the URDF's ``<mimic>``."""
    leader = {i: name for name, i in _coordinates(model).items()}  # a mimic joint reads its leader's q
    out = {}
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nq == 0 and jm.shortname() == "JointModelMimic":
            mm = jm.extract()
            out[model.names[j]] = (leader[jm.idx_q], float(mm.scaling), float(mm.offset))
    return out


# A continuous joint is planned on its angle in [-π, π]: the URDF is read with it as a revolute joint of that
# range, so every q holds one coordinate per joint (pinocchio's continuous joint has the pair cos, sin: nq ≠ nv)
# and the planners, the checkers and the metrics see a plain box of joint values (docs/bring-your-own-cell.md).
CONTINUOUS_RANGE = (-np.pi, np.pi)


def planning_urdf(path: str, package_dirs) -> str | None:
    """The URDF text pinocchio loads for ``path``: None (the file itself) unless it has continuous joints, else
    the text with those as revolute joints over :data:`CONTINUOUS_RANGE` and its meshes as resolved paths
    (a text has no folder for relative mesh URIs)."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError):
        return None  # pinocchio's loader reports it
    continuous = _continuous(root)
    if not continuous:
        return None
    for j in continuous:
        j.set("type", "revolute")
        lim = j.find("limit")
        if lim is None:
            lim = ET.SubElement(j, "limit", effort="0", velocity="0")
        lim.set("lower", repr(float(CONTINUOUS_RANGE[0])))
        lim.set("upper", repr(float(CONTINUOUS_RANGE[1])))
    refs = urdf_mesh_refs(path, package_dirs)
    for m in root.iter("mesh"):
        if m.get("filename") in refs:
            m.set("filename", refs[m.get("filename")])
    return ET.tostring(root, encoding="unicode")


def _continuous(root) -> list:
    return [j for j in root.findall("joint") if j.get("type") == "continuous"]


def _continuous_joints(spec: CellSpec, model, planned, lower, upper) -> tuple:
    """q indices of the planned continuous joints whose limits are still the whole turn (not overridden by
    ``robot.limits.joints``): the joints the planner may plan on a circle (``planning.continuous``)."""
    try:
        names = {j.get("name") for j in _continuous(ET.parse(spec.resolved_urdf()).getroot())}
    except (ET.ParseError, OSError):
        return ()
    full = (lambda i: lower[i] == CONTINUOUS_RANGE[0] and upper[i] == CONTINUOUS_RANGE[1])
    return tuple(i for name, i in _coordinates(model).items() if name in names and i in planned and full(i))


def robot_models(spec: CellSpec, geometry: bool = True):
    """(pinocchio model, collision geometry model or None) of the cell's URDF: continuous joints as their angle
    (:func:`planning_urdf`), mimic joints following their leader."""
    import pinocchio as pin
    urdf = spec.resolved_urdf()
    roots = package_roots(urdf_package_dirs(urdf, spec.robot.package_dirs))
    text = planning_urdf(urdf, spec.robot.package_dirs)
    try:
        if text is None and geometry:
            model, mesh_model, _ = pin.buildModelsFromUrdf(urdf, package_dirs=roots, mimic=True,
                                                           geometry_types=[pin.COLLISION, pin.VISUAL])
        else:
            model = pin.buildModelFromUrdf(urdf, mimic=True) if text is None else pin.buildModelFromXML(text, True)
            mesh_model = (pin.buildGeomFromUrdfString(model, text, pin.COLLISION, package_dirs=roots)
                          if geometry else None)
    except Exception as e:  # pinocchio raises ValueError/RuntimeError with the parser's message
        fail("cell.robot.urdf", f"cannot load {urdf!r}: {str(e).strip().splitlines()[0] if str(e) else e}")
    if model.nq != model.nv or model.nq == 0:
        kinds = sorted({model.joints[j].shortname() for j in range(1, model.njoints)})
        fail("cell.robot.urdf", f"only revolute, continuous, prismatic and mimic joints are supported; this URDF "
                                f"has {kinds}")
    return model, mesh_model


def frame_id(model, name: str, where: str) -> int:
    """The frame called ``name``; when a link and a joint share the name (a fixed joint named after its child
    link is common), the link's (body) frame, said in one line on stderr."""
    import pinocchio as pin
    ids = [i for i, fr in enumerate(model.frames) if fr.name == name]
    if not ids:
        fail(where, f"link/frame {name!r} is not in the URDF; frames are {[fr.name for fr in model.frames][1:]}")
    if len(ids) == 1:
        return ids[0]
    body = [i for i in ids if model.frames[i].type == pin.BODY]
    pick = body[0] if body else ids[0]
    kinds = ", ".join(str(model.frames[i].type).rsplit(".", 1)[-1].lower() for i in ids)
    note(f"note: {where}: {name!r} names {len(ids)} frames ({kinds}); using the "
         f"{str(model.frames[pick].type).rsplit('.', 1)[-1].lower()} frame")
    return pick


def _load_robot(spec: CellSpec):
    model, mesh_model = robot_models(spec)
    for f in ("base_frame", "tip_frame"):
        frame_id(model, getattr(spec.robot, f), f"cell.robot.{f}")
    return model, mesh_model


# ---- SRDF: groups and group states ------------------------------------------------------------------------------
def _srdf_root(spec: CellSpec):
    path = spec.srdf
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as e:
        fail("cell.robot.srdf", f"{path!r} is not valid XML ({e})")


def _chain_joints(model, base: str, tip: str, where: str) -> list[str]:
    """Joints on the kinematic path from link ``base`` to link ``tip`` (base to tip order)."""
    j = model.frames[frame_id(model, tip, where)].parentJoint
    stop = model.frames[frame_id(model, base, where)].parentJoint
    out = []
    while j != stop:
        if j == 0:
            fail(where, f"link {tip!r} does not descend from {base!r}")
        out.append(model.names[j])
        j = model.parents[j]
    return out[::-1]


def _srdf_group(root, model, name: str, where: str, depth: int = 0) -> list[str]:
    g = next((e for e in root.iter("group") if e.get("name") == name), None)
    if g is None or depth > 20:
        groups = [e.get("name") for e in root.iter("group") if list(e)]
        fail(where, f"group {name!r} is not in the SRDF; its groups are {groups}")
    out = []
    for e in g:
        if e.tag == "joint":
            out.append(e.get("name"))
        elif e.tag == "chain":
            out += _chain_joints(model, e.get("base_link"), e.get("tip_link"), where)
        elif e.tag == "group":
            out += _srdf_group(root, model, e.get("name"), where, depth + 1)
    return out


def _srdf_state(root, name: str, where: str) -> dict:
    st = next((e for e in root.iter("group_state") if e.get("name") == name), None)
    if st is None:
        fail(where, f"group_state {name!r} is not in the SRDF; its states are "
                    f"{[e.get('name') for e in root.iter('group_state')]}")
    return {j.get("name"): float(j.get("value").split()[0]) for j in st.iter("joint")}


def _planning_group(spec: CellSpec, model):
    """(planned q indices, locked full q, SRDF root or None)."""
    r = spec.robot
    qidx = _coordinates(model)
    names = list(qidx)
    root = _srdf_root(spec) if spec.srdf is not None else None
    if r.group is not None:
        group = _srdf_group(root, model, r.group, "cell.robot.group")
    elif r.joints is not None:
        group = list(r.joints)
    elif r.chain is not None:
        group = _chain_joints(model, r.chain[0], r.chain[1], "cell.robot.chain")
    else:
        group = names
    mimic = _mimics(model)
    group = [j for j in group if j not in mimic]  # a mimic joint follows its leader (as in MoveIt)
    for j in group:
        if j not in qidx:
            fail("cell.robot.joints" if r.joints is not None else "cell.robot.group",
                 f"joint {j!r} is not a moving joint of the URDF; joints are {names}")
    group = [j for j in names if j in set(group)]  # q order, once each
    if not group:
        fail("cell.robot.group", "the planning group has no joints")
    state = _srdf_state(root, r.locked_state, "cell.robot.locked_state") if r.locked_state is not None else {}
    for j in r.locked:
        if j in mimic:
            continue  # checked against its leader below
        if j not in qidx:
            fail(f"cell.robot.locked.{j}", f"not a joint of the URDF; joints are {names}")
        if j in group:
            fail(f"cell.robot.locked.{j}", "is in the planning group; only joints outside it are locked")
    q = np.zeros(model.nq)
    for j in names:
        if j in group:
            q[qidx[j]] = 0.5 * (model.lowerPositionLimit[qidx[j]] + model.upperPositionLimit[qidx[j]])
            continue
        if j in r.locked:
            q[qidx[j]] = r.locked[j]
        elif j in state:
            q[qidx[j]] = state[j]
        else:
            fail("cell.robot.locked", f"joint {j!r} is outside the planning group {group}; give its value in "
                                      f"robot.locked or an SRDF group state in robot.locked_state")
        lo, hi = model.lowerPositionLimit[qidx[j]], model.upperPositionLimit[qidx[j]]
        if not lo - 1e-12 <= q[qidx[j]] <= hi + 1e-12:
            fail(f"cell.robot.locked.{j}", f"{q[qidx[j]]} is outside its limits [{lo}, {hi}]")
    for j, (leader, k, offset) in mimic.items():
        if j in r.locked and abs(r.locked[j] - (k * q[qidx[leader]] + offset)) > 1e-9:
            fail(f"cell.robot.locked.{j}", f"mimics {leader} (×{k} + {offset}): its value is "
                                           f"{k * q[qidx[leader]] + offset}, not {r.locked[j]}")
    return tuple(qidx[j] for j in group), q, root


def _limits(spec: CellSpec, model, planned, locked_q):
    """(lower, upper, velocity, acceleration) per q index, with the per-joint overrides and scaling factors."""
    L = spec.robot.limits
    qidx = _coordinates(model)
    names = list(qidx)
    for j in L.joints:
        if j not in qidx:
            fail(f"cell.robot.limits.joints.{j}", f"not a joint of the URDF; joints are {names}")
    from .moveit import read_joint_limits
    path = spec.joint_limits_file  # MoveIt's joint_limits.yaml: between the cell's overrides and the URDF
    moveit = read_joint_limits(path) if path is not None else {"joints": {}, "velocity_scaling": 1.0,
                                                               "acceleration_scaling": 1.0}
    v_scale = L.velocity_scaling if L.velocity_scaling is not None else moveit["velocity_scaling"]
    a_scale = L.acceleration_scaling if L.acceleration_scaling is not None else moveit["acceleration_scaling"]
    lower, upper = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
    vel, acc = np.zeros(model.nq), np.zeros(model.nq)
    for j, i in qidx.items():
        o = L.joints.get(j)
        m = moveit["joints"].get(j, {})
        if o is not None and o.lower is not None:
            lower[i] = o.lower
        if o is not None and o.upper is not None:
            upper[i] = o.upper
        if not lower[i] < upper[i]:
            fail(f"cell.robot.limits.joints.{j}", f"lower {lower[i]} must be below upper {upper[i]}")
        v = next((x for x in (o and o.velocity, L.velocity, m.get("velocity")) if x is not None), None)
        if v is None:
            v = float(model.velocityLimit[i])
            if not v > 0:
                fail(f"cell.robot.limits.joints.{j}.velocity", "the URDF gives this joint no velocity limit; give one")
        vel[i] = v * v_scale
        a = next(x for x in (o and o.acceleration, m.get("acceleration"), L.acceleration) if x is not None)
        acc[i] = a * a_scale
    free = set(planned)
    for i in range(model.nq):
        if i not in free:
            lower[i] = upper[i] = locked_q[i]
    return lower, upper, vel, acc


def _scan_configurations(spec: CellSpec, cell, root) -> dict:
    """Named full configurations; a list gives the group's joints, a string names an SRDF group state."""
    out = {}
    group = cell.planned_joints
    for name, v in spec.scan_configurations.items():
        where = f"cell.scan_configurations.{name}"
        if isinstance(v, str):
            if root is None:
                fail(where, f"{v!r} names an SRDF group state, but the cell has no robot.srdf")
            state = _srdf_state(root, v, where)
            missing = [j for j in group if j not in state]
            if missing:
                fail(where, f"group state {v!r} does not set {missing}")
            v = [state[j] for j in group]
        if len(v) != len(group):
            fail(where, f"expected {len(group)} joint values (the group's joints {group}), got {len(v)}")
        out[name] = cell.lock(v)
    return out


# ---- geometry ---------------------------------------------------------------------------------------------------
def _environment_shapes(spec: CellSpec):
    """(name, coal geometry, pose in the base frame, body) of the world obstacles, the scene and the bin; the
    body is the object a shape belongs to (the bin for its walls, a scene object for its shapes)."""
    pk = spec.robot.package_dirs
    out = [(s.name, shape_geometry(s, pk, f"cell.obstacles[{i}]"), s.pose, s.name)
           for i, s in enumerate(spec.obstacles) if s.link is None]
    if spec.scene is not None:
        path = resolve(spec.scene.file, pk, "cell.scene.file")
        try:
            text = open(path).read()
        except (OSError, UnicodeDecodeError) as e:
            fail("cell.scene.file", f"cannot read {path!r}: {e}")
        T = spec.scene.pose.matrix
        out += [(d["name"], scene_geometry(d), T @ d["pose"], d["object"])
                for d in parse_scene(text, f"cell.scene.file {path!r}")]
    if spec.bin.enabled:
        out += [(s.name, shape_geometry(s, pk, "cell.bin"), s.pose, "bin") for s in spec.bin.shapes()]
    return out


def _attached_shapes(spec: CellSpec):
    """(name, geometry, frame, pose in that frame, where) of the tool parts and the obstacles fixed to links."""
    pk, tip = spec.robot.package_dirs, spec.robot.tip_frame
    out = [(s.name, shape_geometry(s, pk, f"cell.tool.parts[{i}]"), s.link or tip, s.pose, f"cell.tool.parts[{i}]")
           for i, s in enumerate(spec.tool.parts)]
    out += [(s.name, shape_geometry(s, pk, f"cell.obstacles[{i}]"), s.link, s.pose, f"cell.obstacles[{i}]")
            for i, s in enumerate(spec.obstacles) if s.link is not None]
    return out


def build_cell(spec: CellSpec | dict | None = None, cache_dir: str | os.PathLike | None = None,
               content_hash: str | None = None) -> Cell:
    """Build and validate a cell (default: the thesis cell). Scan configurations must be inside the joint
    limits and collision-free. ``content_hash``: the cell's hash as the driver computed it, for a spec whose file
    paths point at verified copies of the driver's files (``tasks.shipment``); the paths are part of the hash, the
    copies' bytes are the same, so the cell keeps its name for the caches (ACM, certificates) and the shards."""
    import pinocchio as pin

    from ..collision import acm as acm_module
    from ..collision import checker as collision

    if spec is None:
        spec = CellSpec.default()
    elif not isinstance(spec, CellSpec):
        spec = CellSpec.from_dict(spec)
    model, mesh_model = _load_robot(spec)
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    base_pose = data.oMf[frame_id(model, spec.robot.base_frame, "cell.robot.base_frame")]
    tip_id = frame_id(model, spec.robot.tip_frame, "cell.robot.tip_frame")

    links = [model.frames[go.parentFrame].name for go in mesh_model.geometryObjects]
    static = {i for i, go in enumerate(mesh_model.geometryObjects) if go.parentJoint == 0}
    attached = _attached_shapes(spec)
    for name, geom, frame, pose, where in attached:  # rigidly fixed to their frame's joint
        fid = frame_id(model, frame, f"{where}.link")
        fr = model.frames[fid]
        mesh_model.addGeometryObject(pin.GeometryObject(name, fr.parentJoint, fid, fr.placement * pin.SE3(pose), geom))
        if fr.parentJoint == 0:
            static.add(len(links))
        links.append(name)
    env = set()
    shapes = _environment_shapes(spec)
    check_fixed_overlaps([(body, geom, base_pose * pin.SE3(pose)) for _, geom, pose, body in shapes], spec)
    for name, geom, pose, _ in shapes:
        mesh_model.addGeometryObject(pin.GeometryObject(name, 0, 0, base_pose * pin.SE3(pose), geom))
        static.add(len(links))
        env.add(len(links))
        links.append(name)
    own = links[len(links) - len(shapes) - len(attached):]
    dup = next((n for n in own if own.count(n) > 1), None)
    if dup is not None:
        fail("cell", f"shape name {dup!r} is used twice (tool parts, obstacles, scene objects); rename one")
    robot_links = {fr.name for fr in model.frames}
    for n in own:
        if n in robot_links:
            fail("cell", f"shape name {n!r} clashes with a URDF link; rename it")
    hull_model = acm_module.hull_model(mesh_model)

    planned, locked_q, srdf_root = _planning_group(spec, model)
    lower, upper, vel, acc = _limits(spec, model, planned, locked_q)
    proj_names = spec.robot.projection
    qidx = _coordinates(model)
    if proj_names is None:
        projection = tuple(planned[:2])
    else:
        bad = [j for j in proj_names if j not in qidx or qidx[j] not in planned]
        if bad or not proj_names:
            fail("cell.robot.projection", f"{bad or proj_names} are not joints of the planning group")
        projection = tuple(qidx[j] for j in proj_names)
    draft = Cell(spec=spec, hash=content_hash or spec.content_hash(), model=model, mesh_model=mesh_model,
                 hull_model=hull_model, geom_links=tuple(links), static_geoms=frozenset(static), base_pose=base_pose,
                 tip_frame_id=tip_id,
                 tcp=pin.SE3(spec.tool.tcp.matrix), lower=lower, upper=upper, acm=None, environment=frozenset(env),
                 attached=frozenset(a[0] for a in attached), planned=planned, locked_q=locked_q,
                 velocity_limits=vel, acceleration_limits=acc, projection=projection,
                 continuous=_continuous_joints(spec, model, planned, lower, upper))
    acm = acm_module.load_or_compute_acm(draft, cache_dir)
    cell = dataclasses.replace(draft, acm=acm)
    acm_module.activate_pairs(cell)
    checker = collision.CollisionChecker(cell)
    scans = _scan_configurations(spec, cell, srdf_root)
    for name, qa in scans.items():
        bad = (qa < lower - 1e-12) | (qa > upper + 1e-12)
        if np.any(bad):
            j = int(np.argmax(bad))
            raise BinpickError(f"cell.scan_configurations.{name}: joint {cell.joint_names[j]} = "
                               f"{qa[j]:.4f} is outside its limits [{lower[j]:.4f}, {upper[j]:.4f}]")
        hit = checker.colliding_pairs(qa)
        if hit:
            a, b = hit[0]
            raise BinpickError(f"cell.scan_configurations.{name}: configuration is in collision ({a} with {b}); "
                               f"choose other joint values")
    return dataclasses.replace(cell, scan_configurations=scans)


def joint_table(spec: CellSpec) -> list[dict]:
    """Per joint of the URDF, in q order (a list: JSON objects lose their order): planned or locked, position
    limits (locked: lower = upper = its value), scaled velocity and acceleration limits, from the kinematic
    model alone (no meshes, no ACM): what the map records of the robot."""
    model, _ = robot_models(spec, geometry=False)
    planned, locked_q, _ = _planning_group(spec, model)
    lower, upper, vel, acc = _limits(spec, model, planned, locked_q)
    out = []
    for name, i in _coordinates(model).items():
        out.append({"name": name, "planned": i in planned, "lower": float(lower[i]),
                    "upper": float(upper[i]), "velocity": float(vel[i]), "acceleration": float(acc[i])})
    return out


# ---- reach --------------------------------------------------------------------------------------------------
def reach_envelope(cell: Cell) -> tuple[np.ndarray, float, str]:
    """(centre in the base frame, radius [m], joint name) of a sphere that holds the TCP in every configuration:
    centred on the first planned joint of the tip's kinematic chain (the joints before it are fixed), radius the
    sum of the offsets after it — each joint's origin from its parent's, the tip frame's from its joint, the TCP's
    from the tip, plus the stroke of a prismatic joint — by the triangle inequality an upper bound of the reach,
    from the URDF alone (no robot is hard-coded)."""
    import pinocchio as pin
    model = cell.model
    tip = model.frames[cell.tip_frame_id]
    chain, j = [], tip.parentJoint
    while j > 0:
        chain.append(j)
        j = model.parents[j]
    chain.reverse()
    planned = set(cell.planned)
    first = next((j for j in chain if model.joints[j].idx_q in planned), None)
    if first is None:
        fail("cell.robot", f"no planned joint moves the tip frame {model.frames[cell.tip_frame_id].name}")
    radius = 0.0
    for j in chain[chain.index(first) + 1:]:
        radius += float(np.linalg.norm(model.jointPlacements[j].translation))
    for j in chain[chain.index(first):]:
        if model.joints[j].shortname().startswith("JointModelP"):  # prismatic: its stroke
            q = model.joints[j].idx_q
            radius += float(max(abs(cell.lower[q]), abs(cell.upper[q])))
    radius += float(np.linalg.norm(tip.placement.translation)) + float(np.linalg.norm(cell.tcp.translation))
    data = model.createData()
    pin.forwardKinematics(model, data, cell.locked_q)
    centre = (cell.base_pose.inverse() * data.oMi[first]).translation
    return np.array(centre, float), radius, model.names[first]


def check_reach(cell: Cell, xyz, where: str) -> float:
    """Grasp points (n × 3, base frame) beyond :func:`reach_envelope` cannot be reached: all of them is an error,
    some of them a warning line. Returns the fraction beyond reach."""
    xyz = np.asarray(xyz, float).reshape(-1, 3)
    centre, radius, joint = reach_envelope(cell)
    far = np.linalg.norm(xyz - centre, axis=1) > radius
    if not len(xyz) or not far.any():
        return 0.0
    what = (f"farther than {radius:.2f} m from the robot's {joint} at "
            f"[{centre[0]:.3f}, {centre[1]:.3f}, {centre[2]:.3f}] (its maximum reach, from the URDF's kinematic chain)")
    if far.all():
        raise BinpickError(f"{where}: all {len(xyz)} grasp points are {what}: no grasp can be reached; move the "
                           f"region or the robot")
    warn(f"{where}: {far.mean():.0%} of the grasp points ({int(far.sum())} of {len(xyz)}) are {what}; they cannot "
         f"be reached")
    return float(far.mean())
