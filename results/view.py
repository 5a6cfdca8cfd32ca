"""3-D view of a sweep in the browser, on meshcat (pinocchio's ``MeshcatVisualizer``; docs/interop.md says why).

    python -m results.view <sweep root> [--static FILE] [--max-markers N] [--grasps FILE] [--path-grasp ID]

Shows the cell as the collision checker sees it (the robot's collision meshes at the scan configuration, the
tool parts, the obstacles and the bin: ``Cell.mesh_model``), and the map's test grasps as small oriented
markers: an arrow along the approach (tool z, tip at the grasp point) flattened along tool x (the spin). One
marker layer per (planner, objective, region) and colouring — ``reachability`` (green reachable, red not) and
``cost`` (reachable grasps viridis by cost, low = dark purple; unreachable red) — switchable in the page's
panel (and in meshcat's scene tree). When the sweep stored its paths (``store_waypoints=true``), the shown
layer's first successful test grasp's path (or ``--path-grasp ID``'s) is animated on the robot (meshcat's Animations panel replays it);
``--grasps FILE`` adds a detector's grasps (``results.rank`` input or output) as larger markers by rank. Without ``--static`` it starts meshcat's server on 127.0.0.1 and serves
the scene live (prints the URL; Ctrl-C stops it); ``--static FILE`` writes ONE self-contained HTML page
(three.js viewer, meshes and markers inlined) that opens offline. The report links that page.
"""

from __future__ import annotations

import argparse
import base64
import html
import json
import os
import sys
import time

import numpy as np
import pyarrow.parquet as pq

from binpick_core import BinpickError, checked_number
from tasks.shipment import recorded_cell
from binpick_core.files import Storage, write_text_atomic
from binpick_core.reachability.map import matrix_to_quat, quat_to_matrix
from results.cli import run_checked
from results.export import sweep_record

BACKGROUND = (1.0, 1.0, 1.0)
REACHABLE = (0.0, 0.75, 0.0)
UNREACHABLE = (0.85, 0.0, 0.0)
COLORS = {"robot": (0.62, 0.62, 0.66), "tool": (0.95, 0.55, 0.1), "obstacle": (0.55, 0.42, 0.3),
          "bin": (0.2, 0.4, 0.9)}
DEFAULT_MAX_MARKERS = 30000  # per layer; the thesis workspace map has 21,384 test grasps


class Recorder:
    """A meshcat window that records the scene commands (msgpack, as meshcat's server stores them) instead of
    sending them, so a static page needs no server."""

    def __init__(self):
        self.commands: list[bytes] = []

    def send(self, command):
        import umsgpack
        self.commands.append(umsgpack.packb(command.lower()))


def _viridis(t):
    from matplotlib import colormaps
    return np.asarray(colormaps["viridis"](np.clip(t, 0, 1)))[:, :3]


def marker_mesh(xyz, quat, colors, size: float):
    """Vertices, faces and vertex colours of one arrow marker per grasp: two triangles with the tip at the grasp
    point, along −tool z (where the gripper comes from), one spanned with tool x (wide), one with tool y."""
    R = quat_to_matrix(np.asarray(quat, float))
    p = np.asarray(xyz, float)
    x, y, z = R[:, :, 0], R[:, :, 1], R[:, :, 2]
    back = p - size * z
    v = np.stack([p, back + 0.35 * size * x, back - 0.35 * size * x, back + 0.15 * size * y, back - 0.15 * size * y], 1)
    n = len(p)
    base = 5 * np.arange(n)[:, None]
    faces = np.concatenate([base + [0, 1, 2], base + [0, 3, 4]], 0)
    col = np.repeat(np.asarray(colors, float)[:, None, :], 5, 1)
    return v.reshape(-1, 3), faces.reshape(-1, 3), col.reshape(-1, 3)


def map_layers(m, max_markers: int = DEFAULT_MAX_MARKERS, seed: int = 0) -> list[dict]:
    """One marker layer per (planner, objective, region) x colouring; decimated (a fixed-seed random subset,
    stated in the layer) when a group has more than ``max_markers`` test grasps."""
    need = ("planner", "objective", "region", "x", "y", "z", "qx", "qy", "qz", "qw", "reachable", "cost")
    missing = [k for k in need if k not in m.column_names]
    if missing:
        raise BinpickError(f"map: missing column(s) {missing}; the viewer needs {list(need)} (a map.parquet of "
                           f"python -m sweep / results.reduce)")
    c = {k: m[k].to_numpy(zero_copy_only=False) for k in need}
    layers = []
    for g in sorted(set(zip(c["planner"], c["objective"], c["region"]))):
        idx = np.flatnonzero((c["planner"] == g[0]) & (c["objective"] == g[1]) & (c["region"] == g[2]))
        total = len(idx)
        if total > max_markers:
            idx = np.sort(np.random.default_rng(seed).choice(idx, max_markers, replace=False))
        reach = c["reachable"][idx].astype(bool)
        xyz = np.stack([c[k][idx] for k in ("x", "y", "z")], 1)
        quat = np.stack([c[k][idx] for k in ("qx", "qy", "qz", "qw")], 1)
        cost = c["cost"][idx].astype(float)
        fin = reach & np.isfinite(cost)
        lo, hi = (cost[fin].min(), cost[fin].max()) if fin.any() else (0.0, 1.0)
        t = (cost - lo) / (hi - lo) if hi > lo else np.zeros_like(cost)
        by_cost = np.where(fin[:, None], _viridis(np.nan_to_num(t)), UNREACHABLE)
        by_reach = np.where(reach[:, None], REACHABLE, UNREACHABLE)
        name = "_".join(g)
        common = {"group": list(g), "xyz": xyz, "quat": quat, "shown": len(idx), "total": total,
                  "reachable": int(reach.sum())}
        layers.append({**common, "name": f"{name}/reachability", "colors": by_reach, "coloring": "reachability"})
        layers.append({**common, "name": f"{name}/cost", "colors": by_cost, "coloring": "cost",
                       "cost_range": [float(lo), float(hi)]})
    return layers


def _grid_step(xyz) -> float:
    from scipy.spatial import cKDTree
    u = np.unique(np.round(xyz, 6), axis=0)
    if len(u) < 2:
        return 0.05
    d, _ = cKDTree(u).query(u, k=2)
    return float(np.median(d[:, 1]))


def stored_path(root: str, group, grasp_id: int | None = None) -> dict | None:
    """The stored path (``store_waypoints=true``) of a successful test grasp of a (planner, objective, region):
    ``grasp_id``, or the lowest one; first successful repetition. None when the sweep stored no paths (an
    error when ``grasp_id`` is given)."""
    import pyarrow.compute as pc

    from results.reduce import read_attempts
    if not Storage(root).exists("shards"):
        if grasp_id is not None:
            raise BinpickError(f"--path-grasp: {Storage(root).label()} has no shards, so no stored paths")
        return None
    ds, _ = read_attempts(root, allow_partial=True)  # this sweep's own shards; the paths that are there
    f = ((pc.field("planner") == group[0]) & (pc.field("objective") == group[1]) & (pc.field("region") == group[2])
         & (pc.field("outcome") == "success") & ~pc.field("path").is_null())
    if grasp_id is not None:
        f = f & (pc.field("grasp_id") == int(grasp_id))
    t = ds.filter(f).select(["grasp_id", "rep", "path", "execution_time"])
    if t.num_rows == 0:
        if grasp_id is not None:
            raise BinpickError(f"--path-grasp: test grasp {grasp_id} of {'/'.join(group)} has no stored successful "
                               f"path (sweep with store_waypoints=true; choose a reachable grasp)")
        return None
    i = int(np.lexsort((t["rep"].to_numpy(), t["grasp_id"].to_numpy()))[0])
    return {"grasp_id": int(t["grasp_id"][i].as_py()), "rep": int(t["rep"][i].as_py()),
            "path": np.asarray(t["path"][i].as_py(), float), "execution_time": float(t["execution_time"][i].as_py())}


def animate_path(vis, viz, Q, fps: int = 30, step: float = 0.02) -> int:
    """A meshcat animation of the robot along the joint path Q (linear in joint space, ``step`` rad per frame);
    returns the number of frames."""
    import pinocchio as pin
    from meshcat.animation import Animation
    from pinocchio.visualize.meshcat_visualizer import applyScalingOnHomegeneousTransform
    seg = np.linalg.norm(np.diff(Q, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = int(np.clip(np.ceil(s[-1] / step), 2, 600))
    frames = np.stack([np.interp(np.linspace(0, s[-1], n), s, Q[:, j]) for j in range(Q.shape[1])], 1)
    anim = Animation(default_framerate=fps)
    gm, gd = viz.visual_model, viz.visual_data
    moving = [k for k, go in enumerate(gm.geometryObjects) if go.parentJoint != 0]
    for k, q in enumerate(frames):
        pin.forwardKinematics(viz.model, viz.data, q)
        pin.updateGeometryPlacements(viz.model, viz.data, gm, gd)
        with anim.at_frame(vis, k) as frame:
            for g in moving:
                go = gm.geometryObjects[g]
                T = applyScalingOnHomegeneousTransform(gd.oMg[g].homogeneous, go.meshScale)
                frame[viz.getViewerNodeName(go, pin.GeometryType.VISUAL)].set_transform(T)
    vis.set_animation(anim, play=True, repetitions=1)
    return n


def grasp_markers(vis, path: str, size: float) -> dict:
    """A detector's grasps (a grasp file, or results.rank's output) as larger markers coloured by rank: plasma,
    dark = best (``new_rank`` when the file has it, else the detector's ``rank``)."""
    import meshcat.geometry as mg

    from binpick_core.ranking.ranker import read_grasps
    g = read_grasps(path)
    poses = g.poses()
    rank = np.asarray(g.extra.get("new_rank", g.rank), float)
    t = (rank - rank.min()) / (rank.max() - rank.min()) if rank.max() > rank.min() else np.zeros(len(rank))
    from matplotlib import colormaps
    col = np.asarray(colormaps["plasma"](0.85 * t))[:, :3]
    v, f, c = marker_mesh(poses[:, :3, 3], matrix_to_quat(poses[:, :3, :3]), col, 1.3 * size)
    vis["grasps/detector"].set_object(mg.TriangularMeshGeometry(v, f, color=c), mg.MeshBasicMaterial(vertexColors=True))
    return {"file": os.path.abspath(path), "n": len(g), "ranked_by": "new_rank" if "new_rank" in g.extra else "rank"}


def draw(vis, root: str, max_markers: int = DEFAULT_MAX_MARKERS, grasps: str | None = None,
         animate: bool = True, path_grasp: int | None = None) -> dict:
    """Draw the sweep's cell and map into a meshcat Visualizer (plus a detector's grasp file, and the stored path
    of the shown layer's first successful grasp animated on the robot); returns what was drawn."""
    import meshcat.geometry as mg
    from pinocchio.visualize import MeshcatVisualizer
    storage = Storage(root)  # a local folder or an s3:// one, read in place through pyarrow.fs
    if not storage.exists("map.parquet"):
        raise BinpickError(f"root: {storage.label()} has no map.parquet; give a sweep folder "
                           f"(<output_root>/<sweep id>)")
    with storage.open_input("map.parquet") as f:
        layers = map_layers(pq.read_table(f), max_markers)  # bad map: one error before the cell is built
    record = sweep_record(root)
    cell = recorded_cell(root, record.cell)
    q = cell.scan(record.settings.scan)
    spec = cell.spec
    kinds = {**{s.name: "tool" for s in spec.tool_parts}, **{s.name: "obstacle" for s in spec.obstacles},
             **{cell.geom_links[i]: "obstacle" for i in cell.environment},  # scene objects too
             **{s.name: "bin" for s in (spec.bin.shapes() if spec.bin.enabled else [])}}
    gm = cell.mesh_model.copy()
    for go in gm.geometryObjects:
        go.meshColor = np.array([*COLORS[kinds.get(go.name, "robot")], 1.0])
        go.meshPath = ""  # draw the triangles coal checks (BVH), not the URDF's mesh file
    viz = MeshcatVisualizer(cell.model, gm, gm)
    viz.initViewer(viewer=vis)
    viz.loadViewerModel(rootNodeName="cell")
    viz.display(q)
    vis["/Background"].set_property("top_color", list(BACKGROUND))
    vis["/Background"].set_property("bottom_color", list(BACKGROUND))
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    first = next((i for i, l in enumerate(layers) if l["group"][0] != "IK"), 0)  # a path map, reachability
    size = 0.6 * _grid_step(np.concatenate([l["xyz"] for l in layers])) if layers else 0.03
    size = float(np.clip(size, 0.015, 0.06))
    for i, l in enumerate(layers):
        v, f, col = marker_mesh(l["xyz"], l["quat"], l["colors"], size)
        node = vis[f"markers/{l['name']}"]
        node.set_object(mg.TriangularMeshGeometry(v, f, color=col), mg.MeshBasicMaterial(vertexColors=True))
        node.set_property("visible", i == first)
    # camera: three.js frame (y up) of meshcat's rotated default camera; looks at the origin from the front-right
    vis["/Cameras/default/rotated/<object>"].set_property("position", [1.25, 1.0, 1.35])
    extra = {}
    if grasps:
        extra["grasps"] = grasp_markers(vis, grasps, size)
    sp = stored_path(root, layers[first]["group"], path_grasp) if animate and layers else None
    if sp is not None:
        extra["animation"] = {"group": layers[first]["group"], "grasp_id": sp["grasp_id"], "rep": sp["rep"],
                              "waypoints": len(sp["path"]), "frames": animate_path(vis, viz, sp["path"])}
    return {**extra, "cell": spec.name, "scan": q.tolist(), "marker_size": size,
            "shown": layers[first]["name"] if layers else None,
            "layers": [{k: l[k] for k in ("name", "group", "coloring", "shown", "total", "reachable")} |
                       ({"cost_range": l["cost_range"]} if "cost_range" in l else {}) for l in layers]}


PANEL_CSS = """#bp-panel{position:absolute;left:8px;top:8px;background:rgba(255,255,255,.9);font:12px system-ui,sans-serif;
padding:6px 8px;border:1px solid #ccc;max-width:340px;z-index:10}#bp-panel select{font-size:12px;max-width:320px}"""


def _decimated(layer: dict) -> str:
    return "" if layer["shown"] == layer["total"] else f", {layer['shown']} shown"


def _panel(info: dict) -> str:
    """The page's own control: one <select> over the marker layers (meshcat's scene tree can toggle them too)."""
    opts = "".join(f'<option value="{html.escape(l["name"])}"{" selected" if l["name"] == info["shown"] else ""}>{html.escape(" / ".join(l["group"]))} — '
                   f'{l["coloring"]} ({l["reachable"]}/{l["total"]} reachable'
                   f'{_decimated(l)})</option>' for l in info["layers"])
    names = json.dumps([l["name"] for l in info["layers"]])
    return (f'<div id="bp-panel"><b>binpick {html.escape(info.get("title", ""))}</b><br>markers: '
            f'<select id="bp-layer">{opts}</select><br><span style="color:rgb(0,191,0)">&#9650;</span> reachable '
            f'<span style="color:rgb(217,0,0)">&#9650;</span> unreachable; cost: viridis, dark = low</div>'
            f"<script>(function(){{var names={names};var s=document.getElementById('bp-layer');"
            f"s.onchange=function(){{names.forEach(function(n){{viewer.set_property(['meshcat','markers'].concat("
            f"n.split('/')),'visible',n===s.value);}});}};}})();</script>")


def static_html(root: str, max_markers: int = DEFAULT_MAX_MARKERS, grasps: str | None = None,
                path_grasp: int | None = None) -> tuple[str, dict]:
    """ONE self-contained page: meshcat's three.js viewer, the scene's commands inlined (as meshcat's own
    ``static_html`` builds it), plus the layer panel."""
    import meshcat
    rec = Recorder()
    info = draw(meshcat.Visualizer(window=rec), root, max_markers, grasps, path_grasp=path_grasp)
    info["title"] = Storage(root).label().rstrip("/").rsplit("/", 1)[-1]  # the sweep id
    js = open(os.path.join(os.path.dirname(meshcat.__file__), "viewer", "dist", "main.min.js")).read()
    # the commands are replayed in order: chain them so a later set_property never overtakes its object
    cmds = ("var __bp = Promise.resolve();\n" + "".join(
        f'__bp = __bp.then(() => fetch("data:application/octet-binary;base64,{base64.b64encode(c).decode()}"))'
        f".then(r => r.arrayBuffer()).then(b => viewer.handle_command_bytearray(new Uint8Array(b)));\n"
        for c in rec.commands) + "__bp.then(() => { document.body.dataset.sceneLoaded = 'yes'; });\n")
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>binpick 3-D view {html.escape(info['title'])}"
            f"</title><style>body{{margin:0}}#meshcat-pane{{width:100vw;height:100vh;overflow:hidden}}{PANEL_CSS}"
            f"</style></head><body><div id='meshcat-pane'></div><script>{js}</script><script>"
            f"var viewer = new MeshCat.Viewer(document.getElementById('meshcat-pane'));\n{cmds}</script>"
            f"{_panel(info)}<script id='bp-info' type='application/json'>{json.dumps(info)}</script></body></html>")
    return page, info


def write_static(root: str, out: str, max_markers: int = DEFAULT_MAX_MARKERS, grasps: str | None = None,
                 path_grasp: int | None = None) -> dict:
    t0 = time.perf_counter()
    page, info = static_html(root, max_markers, grasps, path_grasp)
    write_text_atomic(out, page)
    return {**info, "path": os.path.abspath(out), "bytes": len(page.encode()), "build_s": time.perf_counter() - t0}


def report_link(root: str, out: str) -> str:
    """The report's paragraph: writes the static viewer next to the report and links it (relative)."""
    info = write_static(root, out)
    n = sum(l["shown"] for l in info["layers"] if l["coloring"] == "reachability")
    return (f'<p><a href="{html.escape(os.path.basename(os.path.dirname(out)))}/{html.escape(os.path.basename(out))}">'
            f"3-D view of the cell and the map</a> (self-contained HTML, opens offline; {n} test-grasp markers in "
            f"{len(info['layers']) // 2} planner/objective/region layers, reachability or cost; "
            f"<code>python -m results.view {html.escape(os.path.abspath(root))}</code> serves it live)</p>")


def serve(root: str, max_markers: int = DEFAULT_MAX_MARKERS, grasps: str | None = None,
          path_grasp: int | None = None):
    """Start meshcat's server (127.0.0.1), draw the scene into it; returns (visualizer, info)."""
    import meshcat
    vis = meshcat.Visualizer()
    info = draw(vis, root, max_markers, grasps, path_grasp=path_grasp)
    return vis, info


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m results.view", description=__doc__.splitlines()[0])
    ap.add_argument("root", help="sweep folder (<output_root>/<sweep id>)")
    ap.add_argument("--static", default=None, metavar="FILE", help="write a self-contained HTML page instead of serving")
    ap.add_argument("--max-markers", type=int, default=DEFAULT_MAX_MARKERS,
                    help="markers per layer; larger groups are decimated (default %(default)s)")
    ap.add_argument("--grasps", default=None, metavar="FILE",
                    help="a detector's grasp file or python -m results.rank output (.csv/.parquet), drawn by rank")
    ap.add_argument("--path-grasp", type=int, default=None, metavar="ID",
                    help="animate this test grasp's stored path (default: the shown layer's first successful one)")
    a = ap.parse_args(argv)

    def run(a):
        n = checked_number(a.max_markers, "--max-markers", integer=True, minimum=1)  # (s3:// read in place)
        if a.static:
            return write_static(a.root, a.static, n, a.grasps, a.path_grasp)
        return serve(a.root, n, a.grasps, a.path_grasp)

    r, code = run_checked(run, a)
    if code:
        return code
    if a.static:
        print(r["path"])
        return 0
    vis, info = r
    print(f"serving {len(info['layers']) // 2} marker layers at {vis.url()}  (zmq {vis.window.zmq_url}; Ctrl-C stops)",
          flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
