"""3-D figure of any cell: robot at a configuration, tool parts, obstacles, scene, bin, the swept region's test
points and the TCP frame; every part labelled by its name in the cell YAML.

    python -m results.cell_figure [--out cell.png] [--config-dir DIR] [Hydra overrides, e.g. cell=panda]
    python -m results.cell_figure --sweep outputs/<sweep id>     # the cell and regions that sweep used

Check a new cell with it *before* sweeping it.

Everything is drawn from the cell's own collision model (what the checker sees): the URDF links are the coal
BVH meshes (their triangles), tool parts, obstacles and bin walls the box/cylinder primitives, each placed with
``pin.updateGeometryPlacements`` (``GeometryData.oMg``). All faces go into one depth-sorted
``Poly3DCollection`` (large faces cut into tiles), because matplotlib orders *separate* collections by one depth
each, which draws e.g. the table over the robot from some viewpoints.
"""

from __future__ import annotations

import os
import sys

import numpy as np

from binpick_core import BinpickError

# name -> (RGB hex, alpha); robot links use ROBOT
ROBOT = ("#c3cad3", 1.0)
COLORS = {
    "ee_link": ("#c3cad3", 1.0),
    "camera_housing": ("#3b4048", 1.0),
    "gripper_arm": ("#e8862f", 1.0),
    "gripper_foot": ("#e8862f", 1.0),
    "suction_cup": ("#1e1e1e", 1.0),
    "pedestal": ("#6d727a", 1.0),
    "kinect_post": ("#a9b0b8", 1.0),
    "kinect_arm": ("#a9b0b8", 1.0),
    "table": ("#cfae80", 1.0),
    "bin_floor": ("#8fb8e3", 1.0),
    "bin_wall": ("#2f78c4", 0.30),
}
GRID_COLOR = "#d62728"
PATH_COLOR = "#9b30d0"
LIGHT = np.array([0.35, -0.55, 0.76]) / np.linalg.norm([0.35, -0.55, 0.76])
TILE = 0.04  # m, largest primitive face tile (for the per-face depth sort)


def _rgb(hexcolor):
    h = hexcolor.lstrip("#")
    return np.array([int(h[i:i + 2], 16) / 255.0 for i in (0, 2, 4)])


def _grid_quad(p0, u, v, nu, nv):
    """Quad p0 + [0,1]u × [0,1]v cut into nu × nv tiles."""
    out = []
    for i in range(nu):
        for j in range(nv):
            a = p0 + u * (i / nu) + v * (j / nv)
            du, dv = u / nu, v / nv
            out.append(np.array([a, a + du, a + du + dv, a + dv]))
    return out


def _box_faces(half):
    hx, hy, hz = half
    faces = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            c = np.zeros(3)
            c[axis] = sign * half[axis]
            o1, o2 = [k for k in range(3) if k != axis]
            u, v = np.zeros(3), np.zeros(3)
            u[o1], v[o2] = 2 * half[o1], 2 * half[o2]
            p0 = c - u / 2 - v / 2
            nu = max(1, int(np.ceil(2 * half[o1] / TILE)))
            nv = max(1, int(np.ceil(2 * half[o2] / TILE)))
            faces += _grid_quad(p0, u, v, nu, nv)
    return faces


def _cylinder_faces(radius, half_length, n=40):
    """Along local z, centred at the origin (coal's convention)."""
    t = np.linspace(0, 2 * np.pi, n + 1)
    ring = np.stack([radius * np.cos(t), radius * np.sin(t)], axis=1)
    nz = max(1, int(np.ceil(2 * half_length / TILE)))
    zs = np.linspace(-half_length, half_length, nz + 1)
    faces = []
    for k in range(n):
        (x0, y0), (x1, y1) = ring[k], ring[k + 1]
        for z0, z1 in zip(zs[:-1], zs[1:]):
            faces.append(np.array([[x0, y0, z0], [x1, y1, z0], [x1, y1, z1], [x0, y0, z1]]))
    for z in (-half_length, half_length):
        faces.append(np.column_stack([ring[:-1], np.full(n, z)]))
    return faces


def _mesh_faces(g):
    V = np.asarray(g.vertices(), float)
    T = np.array([[t[0], t[1], t[2]] for t in (g.tri_indices(i) for i in range(g.num_tris))], int)
    return list(V[T])


def geometry_faces(geom):
    """Faces (list of k×3 arrays, local frame) of a coal geometry: BVH mesh, Box, Cylinder or Sphere."""
    import coal
    if isinstance(geom, coal.BVHModelBase):
        return _mesh_faces(geom)
    if isinstance(geom, coal.Box):
        return _box_faces(np.asarray(geom.halfSide, float))
    if isinstance(geom, coal.Cylinder):
        return _cylinder_faces(float(geom.radius), float(geom.halfLength))
    if isinstance(geom, coal.Sphere):
        r = float(geom.radius)
        faces = []
        th, ph = np.linspace(0, np.pi, 9), np.linspace(0, 2 * np.pi, 17)
        for i in range(8):
            for j in range(16):
                p = [(th[a], ph[b]) for a, b in ((i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1))]
                faces.append(np.array([[r * np.sin(a) * np.cos(b), r * np.sin(a) * np.sin(b), r * np.cos(a)]
                                       for a, b in p]))
        return faces
    return []


PALETTE = ("#4e79a7", "#59a14f", "#b07aa1", "#9c755f", "#edc948", "#76b7b2", "#ff9da7", "#bab0ac")


def _color_of(name, robot_link, palette=None):
    """Thesis parts keep their colours; any other part gets the next palette colour (stable per name)."""
    if robot_link:
        return ROBOT
    if name.startswith("bin_wall"):
        return COLORS["bin_wall"]
    if name in COLORS:
        return COLORS[name]
    if palette is None:
        return ("#8c8c8c", 1.0)
    return palette.setdefault(name, (PALETTE[len(palette) % len(PALETTE)], 1.0))


def _shade(rgb, normals, ambient=0.42):
    lam = np.abs(normals @ LIGHT)  # two-sided: back faces are painted over by front faces anyway
    return np.clip(rgb[None, :] * (ambient + (1 - ambient) * lam)[:, None] + 0.06 * lam[:, None] ** 8, 0, 1)


def _inside(p, M, geom, eps=1e-6):
    """Are world points p (n × 3) inside or on the surface of a box/cylinder placed at M? (n booleans)"""
    import coal
    x = (np.asarray(p, float).reshape(-1, 3) - M[:3, 3]) @ M[:3, :3]
    if isinstance(geom, coal.Box):
        return np.all(np.abs(x) <= np.asarray(geom.halfSide) + eps, axis=1)
    if isinstance(geom, coal.Cylinder):
        return (np.hypot(x[:, 0], x[:, 1]) <= geom.radius + eps) & (np.abs(x[:, 2]) <= geom.halfLength + eps)
    return np.zeros(len(x), bool)


def _normals(faces):
    if not len(faces):  # every face hidden inside another body
        return np.zeros((0, 3))
    P = np.array([f[:3] for f in faces], float)  # each face's first three corners, all faces at once
    n = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-15)


def scene_faces(cell, q, alpha_scale=1.0, include_static=True, cache=None, palette=None):
    """[(name, faces in the world frame, RGBA per face)] for every geometry object at configuration q."""
    import pinocchio as pin
    data = cell.model.createData()
    gdata = pin.GeometryData(cell.mesh_model)
    pin.updateGeometryPlacements(cell.model, data, cell.mesh_model, gdata, np.asarray(q, float))
    tool = set(cell.attached)
    cache = {} if cache is None else cache
    solids = [(i, gdata.oMg[i].homogeneous, cell.mesh_model.geometryObjects[i].geometry)
              for i in sorted(cell.static_geoms) if include_static]
    out = []
    for i, go in enumerate(cell.mesh_model.geometryObjects):
        static = i in cell.static_geoms
        if static and not include_static:
            continue
        if i not in cache:
            cache[i] = geometry_faces(go.geometry)
        local = cache[i]
        if not local:
            continue
        M = gdata.oMg[i].homogeneous
        faces = [f @ M[:3, :3].T + M[:3, 3] for f in local]
        if static and faces:  # faces where two fixed solids touch (bin floor on the table, ...) are hidden: drop them
            centres = np.array([f.mean(axis=0) for f in faces])
            hidden = np.zeros(len(faces), bool)
            for j, Mj, gj in solids:
                if j != i:
                    hidden |= _inside(centres, Mj, gj)
            faces = [f for f, h in zip(faces, hidden) if not h]
        link = cell.geom_links[i]
        robot_link = not static and link not in tool and link != "ee_link"
        hexc, alpha = _color_of(link, robot_link, palette)
        rgb = _shade(_rgb(hexc), _normals(faces))
        rgba = np.column_stack([rgb, np.full(len(faces), alpha * alpha_scale)])
        out.append((link, faces, rgba))
    return out


def _grid_marker_faces(points, radius=0.0055, n=10):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    disc = np.stack([radius * np.cos(t), radius * np.sin(t), np.zeros(n)], axis=1)
    return [p + disc for p in points]


def _padded(faces):
    """Faces of mixed vertex counts as one masked (n, k, 3) array. matplotlib >= 3.10 pads a ragged list with
    ``np.empty`` and autoscales over the padding, so uninitialised memory can set the axis limits (NaN/inf, seen on CI);
    padding with each face's first vertex keeps the limits right and the mask keeps it out of the depth sort."""
    n = np.fromiter(map(len, faces), dtype=int, count=len(faces))
    data = np.empty((len(faces), n.max(), 3))
    for m in np.unique(n):
        rows = np.flatnonzero(n == m)
        block = np.stack([faces[i] for i in rows])
        data[rows, :m] = block
        data[rows, m:] = block[:, :1]
    pad = np.arange(data.shape[1]) >= n[:, None]
    return np.ma.MaskedArray(data, mask=np.broadcast_to(pad[..., None], data.shape))


def _tcp_trace(cell, path, step=0.005):
    from binpick_core.collision.sweep_bounds import dense_states, joint_sweep_radii
    data = cell.model.createData()
    B = cell.base_pose.homogeneous
    pts = [(B @ cell.tcp_pose(q, data))[:3, 3] for q in dense_states(np.asarray(path, float), joint_sweep_radii(cell),
                                                                     step)]
    return np.array(pts)


def _region_points(cell, regions):
    """[(name, points (n × 3) in the base frame, grid text)] of the regions' test points."""
    from binpick_core.reachability.grasps import make_grasp_set
    out = []
    for name, r in regions.items():
        gs = make_grasp_set(r, cell.spec)
        idx = gs.points.index
        dims = "×".join(str(int(idx[:, k].max() - idx[:, k].min() + 1)) for k in range(idx.shape[1])
                        if idx[:, k].max() > idx[:, k].min())
        out.append((name, gs.points.xyz, f"{dims or 1} points × {len(gs.rotations)} orientations"))
    return out


def render_cell(cell, q=None, path=None, out=None, title=None, elev=26.0, azim=-56.0, dpi=150,
                regions=None):
    """Draw the cell at ``q`` (default: the first scan configuration; with a ``path`` and no q, its start) and
    write ``out`` (PNG; default ``cell_<cell name>.png`` in the working directory). With ``path`` (n × nq joint waypoints) the TCP trace is drawn and the robot at the path's
    end as a ghost. ``regions`` (name -> region config, as ``regions:`` in the sweep config): the test points
    drawn; default the thesis's 14 × 20 bin grid when the cell has a bin. Returns ``out``.
    (Long on purpose: it reads top to bottom as the layers of one picture — geometry, frames and trace, labels,
    view, legend — which share the axes and the face lists; the geometry itself is built by the helpers above.)"""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # Agg canvas, no pyplot: no global backend state
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    out = out if out is not None else f"cell_{cell.spec.name}.png"

    scan_name = None
    if q is None:
        if path is not None:
            q = np.asarray(path, float)[0]
        else:
            scan_name = next(iter(cell.scan_configurations))
            q = cell.scan(scan_name)
    q = np.asarray(q, float)
    B = cell.base_pose.homogeneous  # base frame in the model's world frame (drawing frame)
    if regions is None:
        regions = {"bin": {"type": "bin", "counts": [14, 20]}} if cell.spec.bin.enabled else {}

    cache, palette = {}, {}
    parts = scene_faces(cell, q, cache=cache, palette=palette)
    if path is not None:
        parts += [(n, f, c) for n, f, c in scene_faces(cell, np.asarray(path, float)[-1], alpha_scale=0.22,
                                                       include_static=False, cache=cache, palette=palette)]
    swept = _region_points(cell, regions)
    for _, pts, _ in swept:
        marks = _grid_marker_faces((B[:3, :3] @ pts.T).T + B[:3, 3])
        parts.append(("grid", marks, np.tile(np.r_[_rgb(GRID_COLOR), 1.0], (len(marks), 1))))

    faces = [f for _, fs, _ in parts for f in fs]
    colors = np.concatenate([c for _, _, c in parts])
    allv = np.concatenate(faces)
    lo, hi = allv.min(axis=0), allv.max(axis=0)
    pad = 0.04 * (hi - lo).max()
    lo, hi = lo - pad, hi + pad

    fig = Figure(figsize=(10, 9.6), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d", computed_zorder=False)
    ax.set_position([0.02, 0.035, 0.96, 0.9])
    edge = colors.copy()
    edge[:, 3] = np.where(edge[:, 3] < 1.0, 0.0, 1.0)  # hide tile seams; no edges on see-through faces
    pc = Poly3DCollection(_padded(faces), facecolors=colors, edgecolors=edge, linewidths=0.15, zsort="average")
    pc.set_zorder(1)
    ax.add_collection3d(pc)

    # TCP frame (x red, y green, z blue) and the path's TCP trace: drawn on top of the geometry
    T = B @ cell.tcp_pose(q)
    L = 0.11
    for k, col in enumerate(("#e41a1c", "#2ca02c", "#1f5fd6")):
        a, b = T[:3, 3], T[:3, 3] + L * T[:3, k]
        ax.plot(*np.stack([a, b]).T, color=col, lw=2.4, zorder=5, solid_capstyle="round")
        ax.text(*(T[:3, 3] + (L + 0.025) * T[:3, k]), "xyz"[k], color=col, fontsize=8, zorder=6,
                ha="center", va="center", fontweight="bold")
    if path is not None:
        tr = _tcp_trace(cell, path)
        ax.plot(*tr.T, color=PATH_COLOR, lw=1.8, zorder=4)

    # labels: every tool part, obstacle and scene object by its YAML name, at the top of its faces
    spec = cell.spec
    box = dict(boxstyle="round,pad=0.2", fc="white", ec="#999999", lw=0.5, alpha=0.85)
    named = {}
    for name, fs, _ in parts[:len(parts) - len(swept)]:
        if name in cell.attached or cell.geom_links.index(name) in cell.environment:
            if not name.startswith("bin_"):
                named.setdefault(name, []).extend(fs)
    for name, fs in named.items():
        v = np.concatenate(fs)
        top = v[np.argmax(v[:, 2])]
        ax.text(*(0.5 * (v.min(0) + v.max(0))[:2]), top[2] + 0.03, name, fontsize=7, zorder=10, bbox=box,
                ha="center")
    if spec.bin.enabled:
        c = B[:3, :3] @ np.array(spec.bin.center) + B[:3, 3]
        w, l = spec.bin.inner
        ax.text(*(c + [w / 2 + 0.03, -l / 2 - 0.05, spec.bin.wall_height]), f"bin {w * 100:.0f}×{l * 100:.0f} cm",
                fontsize=8, zorder=10, bbox=box, ha="left", va="top")
    ax.text(*T[:3, 3], "  TCP", fontsize=8, zorder=10, bbox=box, ha="left", va="center")
    robot = cell.model.name or "robot"
    import pinocchio as pin
    fk = cell.model.createData()
    pin.forwardKinematics(cell.model, fk, q)
    elbow = fk.oMi[min(3, cell.model.njoints - 1)].translation
    ax.text(*(elbow + [0.0, 0.0, 0.08]), robot, fontsize=9, fontweight="bold", zorder=10, bbox=box, ha="center")

    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo, zoom=1.04)  # equal scaling on all axes
    ax.view_init(elev=elev, azim=azim)
    ax.set_proj_type("ortho")
    ax.set_xlabel("x [m]", labelpad=6)
    ax.set_ylabel("y [m]", labelpad=6)
    ax.set_zlabel("z [m]", labelpad=4)
    ax.tick_params(labelsize=7, pad=1)
    for a in (ax.xaxis, ax.yaxis, ax.zaxis):
        a.set_pane_color((0.96, 0.96, 0.97, 1.0))
        a._axinfo["grid"]["color"] = (0.82, 0.82, 0.84, 1.0)
        a._axinfo["grid"]["linewidth"] = 0.5

    if title is None:
        title = f"{spec.name}: {robot}, group of {len(cell.planned)} joints"
    qtxt = ", ".join(f"{v:.3f}" for v in q)
    sub = (f"robot at scan configuration '{scan_name}'" if scan_name else "robot at q") + f" = [{qtxt}]"
    if path is not None:
        sub += f"; path of {len(path)} waypoints (end pose as ghost)"
    fig.suptitle(title, fontsize=13, y=0.975)
    fig.text(0.5, 0.935, sub + f"  —  base frame '{spec.robot.base_frame}', TCP axes x/y/z = red/green/blue",
             ha="center", fontsize=8, color="#444444")
    handles = [Patch(fc=ROBOT[0], ec="#888", label=f"{robot} links (collision meshes)")]
    for name in named:
        hexc, alpha = _color_of(name, False, palette)
        handles.append(Patch(fc=hexc, alpha=alpha, label=name))
    if spec.bin.enabled:
        handles.append(Patch(fc=COLORS["bin_wall"][0], alpha=0.6, label="bin"))
    for name, _, grid in swept:
        handles.append(Patch(fc=GRID_COLOR, label=f"region '{name}': {grid}"))
    fig.legend(handles=handles, loc="upper left", fontsize=8, frameon=True, framealpha=0.9,
               bbox_to_anchor=(0.03, 0.91), ncol=1)
    d = os.path.dirname(os.path.abspath(out))
    os.makedirs(d, exist_ok=True)
    fig.savefig(out, dpi=dpi, facecolor="white")
    return out


USAGE = """usage: python -m results.cell_figure [--out PNG] [--config-dir DIR] [OVERRIDE ...]
       python -m results.cell_figure [--out PNG] --sweep SWEEP_DIR

Draw a cell and the regions a sweep tests, from the same config `python -m sweep` composes:
  OVERRIDE        Hydra overrides as for `python -m sweep`: cell=panda, cell.bin.yaw=0.3, region=workspace,
                  sweep=thesis_bin, ...; the regions drawn are the sweep's (sweep.regions, with region_overrides)
  --config-dir    an extra config folder holding your own cell/<name>.yaml (as for `python -m sweep`)
  --sweep         a sweep folder: draw the cell and regions of its config.json
  --out           the PNG to write (default cell_<cell name>.png in the working directory)
"""


def _figure(args) -> str:
    from binpick_core.cell.build import build_cell
    from tasks.config import compose
    from tasks.spec import SweepRecord, SweepSpec
    out, config_dir, sweep_dir, overrides = None, None, None, []
    it = iter(args)
    for a in it:
        if a in ("--out", "--config-dir", "--sweep"):
            value = next(it, None)
            if value is None:
                raise BinpickError(f"{a}: give a value")
            out, config_dir, sweep_dir = ((value, config_dir, sweep_dir) if a == "--out" else
                                          (out, value, sweep_dir) if a == "--config-dir" else (out, config_dir, value))
        elif a.startswith("-"):
            raise BinpickError(f"{a}: unknown option; see --help")
        else:
            overrides.append(a)
    if sweep_dir is not None:
        record = SweepRecord.read(sweep_dir) if os.path.isdir(sweep_dir) else None
        if record is None:
            raise BinpickError(f"--sweep: cannot read {sweep_dir}/config.json (no such sweep folder or file)")
        spec = record.spec
    else:
        try:
            cfg = compose(overrides, config_dir)
        except Exception as e:  # Hydra's composition errors: unknown option or key
            raise BinpickError(f"config: {str(e).splitlines()[0]}") from None
        spec = SweepSpec.from_dict(cfg)
    cell = build_cell(spec.cell_spec())
    regions = {r: spec.region(r) for r in spec.sweep.regions}
    return render_cell(cell, q=cell.scan(spec.settings.scan), out=out, regions=regions)


def main(argv=None) -> int:
    from results.cli import run_checked
    argv = sys.argv[1:] if argv is None else argv
    if "--help" in argv or "-h" in argv:
        print(USAGE)
        return 0
    out, code = run_checked(_figure, argv)
    if code == 0:
        print(out)
    return code


if __name__ == "__main__":
    sys.exit(main())
