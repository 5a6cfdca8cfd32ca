"""A MoveIt config package as the cell's robot: its ``.setup_assistant`` (the URDF or xacro, its arguments, the
SRDF), its ``config/joint_limits.yaml`` (velocity/acceleration limits, default scaling factors), and xacro.

Xacro is expanded by the ``xacro`` package from PyPI, the ROS tool itself as a plain Python package (no ROS
install): ``$(find <pkg>)`` is the folder ``<pkg>`` in the cell's package roots (the same roots as
``package://<pkg>``, plus the folder holding the config package, as a ROS workspace's ``src`` holds it beside
the description package). The expanded URDF is written once, content-addressed, to
``<cache>/urdf/<sha256>/<name>.urdf``: it is the cell's ``robot.urdf`` file, hashed and shipped like any other.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

from ..typed import fail
from .geometry_io import PROJECT_ROOT, package_roots

# MoveIt's own value of default_velocity/acceleration_scaling_factor when joint_limits.yaml gives none
MOVEIT_DEFAULT_SCALING = 0.1
SETUP_ASSISTANT = ".setup_assistant"


def _yaml(path: str, where: str) -> dict:
    import yaml  # PyYAML comes with hydra-core / omegaconf
    try:
        with open(path) as f:
            d = yaml.safe_load(f)
    except OSError as e:
        fail(where, f"cannot read {path!r}: {e.strerror}")
    except yaml.YAMLError as e:
        fail(where, f"{path!r} is not valid YAML ({str(e).splitlines()[0]})")
    return d if isinstance(d, dict) else {}


def package_folder(name: str, roots, where: str) -> str:
    """The folder of package ``name``: ``<root>/<name>`` in the first root that has it."""
    for root in roots:
        if os.path.isdir(os.path.join(root, name)):
            return os.path.join(root, name)
    fail(where, f"package {name!r} is not in any package folder {list(roots)}; add its parent folder to "
                f"robot.package_dirs")


def config_folder(robot, where: str = "cell.robot.moveit_config") -> str:
    """The MoveIt config package's folder (``robot.moveit_config``: a folder or ``package://<pkg>``)."""
    path = robot.moveit_config
    if path.startswith("package://"):
        return package_folder(path[len("package://"):].strip("/"), package_roots(robot.package_dirs), where)
    looked = [os.path.abspath(path)]
    if not os.path.isabs(path):  # as resolve(): from the working directory, else from the project root
        looked.append(os.path.join(PROJECT_ROOT, path))
    found = next((p for p in looked if os.path.isdir(p)), None)
    if found is None:
        fail(where, f"{path!r} is not a folder (looked at {', '.join(map(repr, looked))})")
    return found


def roots_with_config(robot) -> list[str]:
    """Package roots for a cell with a MoveIt config: the folder holding the config package comes first."""
    roots = package_roots(robot.package_dirs)
    if robot.moveit_config is not None:
        roots = [os.path.dirname(config_folder(robot))] + roots
    return roots


def setup(robot) -> dict:
    """The config package's files as the setup assistant names them: ``urdf`` (path), ``xacro_args`` (dict),
    ``srdf`` (path or None), ``joint_limits`` (path or None)."""
    folder = config_folder(robot)
    where = "cell.robot.moveit_config"
    sa_path = os.path.join(folder, SETUP_ASSISTANT)
    if not os.path.isfile(sa_path):
        fail(where, f"{folder!r} has no {SETUP_ASSISTANT} file (the MoveIt setup assistant's record of the URDF "
                    f"and SRDF); give robot.urdf and robot.srdf instead")
    sa = (_yaml(sa_path, where).get("moveit_setup_assistant_config") or {})
    u = sa.get("urdf") or sa.get("URDF") or {}
    if "relative_path" not in u:
        fail(where, f"{sa_path}: moveit_setup_assistant_config.urdf.relative_path is missing")
    base = package_folder(u["package"], roots_with_config(robot), where) if u.get("package") else folder
    args = dict(a.split(":=", 1) for a in str(u.get("xacro_args") or "").split() if ":=" in a)
    s = sa.get("srdf") or sa.get("SRDF") or {}
    srdf = os.path.join(folder, s["relative_path"]) if "relative_path" in s else None
    limits = os.path.join(folder, "config", "joint_limits.yaml")
    return {"urdf": os.path.join(base, u["relative_path"]), "xacro_args": args, "srdf": srdf,
            "joint_limits": limits if os.path.isfile(limits) else None}


def expand_xacro(path: str, args: dict, roots, where: str) -> str:
    """The URDF a ``.xacro`` file expands to with ``args``, written to the cache (see the module doc)."""
    text = _expanded(path, tuple(sorted(args.items())), tuple(roots), os.stat(path).st_mtime_ns)
    from ..collision.acm import cache_root
    from ..files import write_atomic
    sha = hashlib.sha256(text.encode()).hexdigest()
    out = cache_root() / "urdf" / sha / (Path(path).name.removesuffix(".xacro").removesuffix(".urdf") + ".urdf")
    if not out.is_file():
        write_atomic(out, lambda f: f.write(text), text=True)
    return str(out)


@functools.lru_cache(maxsize=32)
def _expanded(path: str, args: tuple, roots: tuple, mtime: int) -> str:
    try:
        import xacro
        from xacro import substitution_args
    except ImportError:
        fail("cell.robot.urdf", "expanding a .xacro file needs the xacro package: pip install xacro")

    def find(pkg):
        return package_folder(pkg, roots, f"cell.robot.urdf: $(find {pkg}) in {path}")

    saved = substitution_args._eval_find
    substitution_args._eval_find = find  # ROS's package index -> the cell's package roots
    try:
        doc = xacro.process_file(path, mappings=dict(args))
    except Exception as e:
        if type(e).__name__ == "BinpickError":
            raise
        fail("cell.robot.urdf", f"xacro cannot expand {path!r}: {str(e).strip().splitlines()[0] if str(e) else e}")
    finally:
        substitution_args._eval_find = saved
    return doc.toprettyxml(indent="  ")


def read_joint_limits(path: str, where: str = "cell.robot.joint_limits") -> dict:
    """MoveIt's joint_limits.yaml: ``{velocity_scaling, acceleration_scaling, joints: {name: {velocity,
    acceleration}}}``, a limit None where its ``has_*_limits`` is false or absent; scaling factors MoveIt's 0.1
    where absent."""
    d = _yaml(path, where)
    out = {"joints": {}}
    for key, name in (("default_velocity_scaling_factor", "velocity_scaling"),
                      ("default_acceleration_scaling_factor", "acceleration_scaling")):
        v = d.get(key, MOVEIT_DEFAULT_SCALING)
        if not isinstance(v, int | float) or not 0 < v <= 1:
            fail(where, f"{path}: {key} must be in (0, 1], got {v!r}")
        out[name] = float(v)
    for joint, lim in (d.get("joint_limits") or {}).items():
        lim = lim or {}
        j = {}
        for kind in ("velocity", "acceleration"):
            value = lim.get(f"max_{kind}")
            if lim.get(f"has_{kind}_limits") and value is not None:
                if not isinstance(value, int | float) or value <= 0:
                    fail(where, f"{path}: joint_limits.{joint}.max_{kind} must be a positive number, got {value!r}")
                j[kind] = float(value)
            else:
                j[kind] = None
        out["joints"][str(joint)] = j
    return out
