"""Files of a cell: package:// resolution, file hashes, meshes (coal's loader), MoveIt ``.scene`` import.

Meshes are read with coal's ``MeshLoader`` (assimp: STL, OBJ, DAE, PLY, ...), the loader pinocchio already uses
for the URDF's link meshes: the same parser, the same BVH type, so a mesh obstacle or tool part is wrapped by
its convex hull and checked exactly like a link, with no new dependency (trimesh would add one, and a second
triangulation of the same file).
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..typed import fail

PROJECT_ROOT = str(Path(__file__).resolve().parents[2])


def robot_data_share() -> str | None:
    """The ``share`` folder of the example-robot-data wheel (package root for ``package://`` URIs), or None.
    Found through the installed distribution, wherever on the path it is (not only in this interpreter's own
    site-packages)."""
    try:
        p = Path(importlib.metadata.distribution("example-robot-data").locate_file("cmeel.prefix/share"))
    except importlib.metadata.PackageNotFoundError:
        return None
    return str(p) if (p / "example-robot-data").is_dir() else None


def package_roots(package_dirs=()) -> list[str]:
    roots = [str(p) for p in package_dirs]
    share = robot_data_share()
    if share:
        roots.append(share)
    return roots


def resolve(path: str, package_dirs, where: str) -> str:
    """An existing file for ``path`` (a path, or ``package://<pkg>/<rest>`` looked up in the package roots)."""
    if path.startswith("package://"):
        rest = path[len("package://"):]
        roots = package_roots(package_dirs)
        for root in roots:
            candidate = os.path.join(root, rest)
            if os.path.isfile(candidate):
                return candidate
        fail(where, f"file {path!r} is not in any package folder {roots}; add its folder to robot.package_dirs "
                    f"(or `pip install example-robot-data`)")
    if not os.path.isfile(path):
        # relative paths (the cell YAML's folder was tried by tasks.config): from the working directory, else
        # from the project root (conf/cell/meshes/...)
        alt = os.path.join(PROJECT_ROOT, path)
        if not os.path.isabs(path) and os.path.isfile(alt):
            return alt
        looked = [os.path.abspath(path)] + ([alt] if not os.path.isabs(path) else [])
        fail(where, f"file {path!r} does not exist (looked at {', '.join(map(repr, looked))})")
    return path


def file_sha256(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def urdf_package_dirs(urdf: str, package_dirs) -> tuple:
    """``package_dirs`` plus the folders above the URDF's: ``package://<pkg>/...`` in a URDF inside ``<pkg>/``
    (a description package's ``urdf/`` folder) resolves in its own package without configuration."""
    up = Path(urdf).resolve().parents
    return tuple(package_dirs) + tuple(str(p) for p in list(up)[1:4])


def urdf_mesh_refs(urdf: str, package_dirs) -> dict[str, str]:
    """The mesh files a URDF's links use (collision and visual): each ``<mesh filename>`` as the URDF writes it
    -> the file it resolves to. Unresolvable ones are skipped (pinocchio reports those when it loads the robot)."""
    try:
        root = ET.parse(urdf).getroot()
    except (ET.ParseError, OSError):
        return {}
    out = {}
    for m in root.iter("mesh"):
        raw = name = m.get("filename") or ""
        if name.startswith("file://"):
            name = name[len("file://"):]
        elif not name.startswith("package://") and not os.path.isabs(name):
            name = os.path.join(os.path.dirname(urdf), name)
        try:
            out[raw] = resolve(name, urdf_package_dirs(urdf, package_dirs), "urdf mesh")
        except ValueError:
            continue
    return out


def urdf_mesh_files(urdf: str, package_dirs) -> list[str]:
    """The mesh files a URDF's links use, resolved (see :func:`urdf_mesh_refs`)."""
    return sorted(set(urdf_mesh_refs(urdf, package_dirs).values()))


def urdf_with_meshes(text: str, paths: dict) -> str:
    """The URDF ``text`` with every ``<mesh filename>`` that is a key of ``paths`` replaced by its value (e.g. a
    node's local copy of the file), everything else as it was."""
    root = ET.fromstring(text)
    for m in root.iter("mesh"):
        if m.get("filename") in paths:
            m.set("filename", str(paths[m.get("filename")]))
    return ET.tostring(root, encoding="unicode")


def load_mesh(path: str, scale, where: str):
    """A coal BVH of the mesh file (scaled); a missing or unreadable file is one error naming it."""
    import coal
    try:
        g = coal.MeshLoader().load(path, np.asarray(scale, float))
    except Exception as e:
        lines = [l for l in str(e).splitlines() if l.strip() and not l.startswith(("From file", "in function", "at line",
                                                                                  "Hint"))]
        fail(where, f"cannot read mesh {path!r}: {lines[-1] if lines else e}")
    if g.num_tris == 0:
        fail(where, f"mesh {path!r} has no triangles")
    return g


def mesh_from_arrays(vertices, triangles):
    """A coal BVH from vertex (n × 3) and triangle (m × 3 indices) arrays."""
    import coal
    V, T = np.asarray(vertices, float).reshape(-1, 3), np.asarray(triangles, int).reshape(-1, 3)
    g = coal.BVHModelOBBRSS()
    g.beginModel(len(T), len(V))
    g.addVertices(V)
    g.addTriangles(T)
    g.endModel()
    return g


def box_mesh(size) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and outward triangles of a box centred at the origin (for tests and scene exports)."""
    h = np.asarray(size, float) / 2
    V = np.array([[sx * h[0], sy * h[1], sz * h[2]] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    T = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    return V, T


def write_stl(path: str, vertices, triangles) -> None:
    """ASCII STL (what any CAD tool and assimp read)."""
    V, T = np.asarray(vertices, float), np.asarray(triangles, int)
    lines = ["solid binpick"]
    for a, b, c in T:
        n = np.cross(V[b] - V[a], V[c] - V[a])
        n = n / (np.linalg.norm(n) or 1.0)
        lines += [f"facet normal {n[0]:.9g} {n[1]:.9g} {n[2]:.9g}", "outer loop",
                  *(f"vertex {V[k][0]:.9g} {V[k][1]:.9g} {V[k][2]:.9g}" for k in (a, b, c)), "endloop", "endfacet"]
    lines.append("endsolid binpick")
    Path(path).write_text("\n".join(lines) + "\n")


def _quat_pose(x, y, z, qx, qy, qz, qw) -> np.ndarray:
    q = np.array([qw, qx, qy, qz], float)
    n = np.linalg.norm(q)
    w, a, b, c = q / (n if n > 0 else 1.0)
    T = np.eye(4)
    T[:3, :3] = [[1 - 2 * (b * b + c * c), 2 * (a * b - c * w), 2 * (a * c + b * w)],
                 [2 * (a * b + c * w), 1 - 2 * (a * a + c * c), 2 * (b * c - a * w)],
                 [2 * (a * c - b * w), 2 * (b * c + a * w), 1 - 2 * (a * a + b * b)]]
    T[:3, 3] = [x, y, z]
    return T


def _plane_pose(a, b, c, d) -> np.ndarray:
    """Pose whose local z ≤ 0 is MoveIt's plane half-space a·x + b·y + c·z + d ≤ 0 (normal (a, b, c))."""
    n = np.array([a, b, c], float)
    norm = np.linalg.norm(n)
    n = n / norm
    T = np.eye(4)
    helper = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, n)
    x /= np.linalg.norm(x)
    T[:3, :3] = np.column_stack([x, np.cross(n, x), n])
    T[:3, 3] = -d / norm * n
    return T


def parse_scene(text: str, where: str) -> list[dict]:
    """MoveIt's text scene (``PlanningScene::saveGeometryToStream``, old and new format): a name line, then per
    object ``* name``, [object pose: x y z / qx qy qz qw (new format)], the shape count, per shape its type and
    dimensions (mesh: vertex and triangle counts, vertices, triangles), pose and colour, [subframes (new
    format)]; ``.`` ends it. Returns ``{name, type, dims | vertices/triangles, pose}`` per shape (poses composed)."""
    lines = text.splitlines()
    star = next((i for i, l in enumerate(lines) if l.startswith("*")), None)
    if star is None:
        if any(l.strip() == "." for l in lines[1:]):
            return []
        fail(where, "not a MoveIt .scene file (no '* object' line and no '.' end marker)")
    new_format = star + 1 < len(lines) and " " in lines[star + 1].strip()
    tokens, shapes = [], []
    for l in lines[star:]:  # object names may hold spaces: keep '*' lines whole
        if l.startswith("*"):
            tokens.append(("name", l[1:].strip()))
        else:
            tokens.extend(("tok", t) for t in l.split())
    pos = 0

    def nxt(kind="a number"):
        nonlocal pos
        if pos >= len(tokens):
            fail(where, f"ends early: expected {kind}")
        t = tokens[pos]
        pos += 1
        return t

    def num(kind="a number"):
        t = nxt(kind)
        try:
            return float(t[1])
        except ValueError:
            fail(where, f"expected {kind}, got {t[1]!r}")

    def pose():
        return _quat_pose(*(num("a pose (x y z qx qy qz qw)") for _ in range(7)))

    dims = {"box": 3, "cylinder": 2, "sphere": 1, "cone": 2, "plane": 4}
    while True:
        kind, value = nxt("'* object' or the end marker '.'")
        if kind == "tok" and value == ".":
            return shapes
        if kind != "name":
            fail(where, f"unknown marker {value!r} (expected '* object' or '.')")
        obj = value or f"object{len(shapes)}"
        T_obj = pose() if new_format else np.eye(4)
        count = int(num("the shape count"))
        for k in range(count):
            stype = nxt("a shape type")[1]
            d = {"name": obj if count == 1 else f"{obj}_{k}", "object": obj}
            if stype == "mesh":
                nv, nt = int(num("the vertex count")), int(num("the triangle count"))
                d["vertices"] = np.array([num("a vertex") for _ in range(3 * nv)]).reshape(nv, 3)
                d["triangles"] = np.array([num("a triangle index") for _ in range(3 * nt)], int).reshape(nt, 3)
                if nt and (d["triangles"].max() >= nv or d["triangles"].min() < 0):
                    fail(where, f"object {obj!r}: triangle index outside its {nv} vertices")
            elif stype in dims:
                if stype == "cone":
                    fail(where, f"object {obj!r}: cones are not supported; export it as a mesh")
                d["dims"] = tuple(num(f"{stype} dimensions") for _ in range(dims[stype]))
            else:
                fail(where, f"object {obj!r}: unknown shape type {stype!r}")
            d["type"] = stype
            T_shape = pose()
            for _ in range(4):
                num("a colour (r g b a)")
            if stype == "plane":
                T_shape = T_shape @ _plane_pose(*d.pop("dims"))
            d["pose"] = T_obj @ T_shape
            shapes.append(d)
        if new_format:
            for _ in range(int(num("the subframe count"))):
                nxt("a subframe name")
                pose()


def scene_geometry(d: dict):
    """The coal geometry of one parsed scene shape."""
    import coal
    t = d["type"]
    if t == "mesh":
        return mesh_from_arrays(d["vertices"], d["triangles"])
    if t == "box":
        return coal.Box(*d["dims"])
    if t == "cylinder":
        return coal.Cylinder(*d["dims"])
    if t == "sphere":
        return coal.Sphere(d["dims"][0])
    return coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0)  # plane


def shape_geometry(shape, package_dirs, where: str):
    """The coal geometry of a :class:`~binpick_core.cell.schema.ShapeSpec`."""
    import coal
    if shape.type == "box":
        return coal.Box(*shape.size)
    if shape.type == "cylinder":
        return coal.Cylinder(shape.radius, shape.length)
    if shape.type == "sphere":
        return coal.Sphere(shape.radius)
    if shape.type == "plane":
        return coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0)
    return load_mesh(resolve(shape.file, package_dirs, f"{where}.file"), shape.scale, f"{where}.file")
