"""The 3-D viewer (meshcat) on a small real workspace sweep: the static page in a real headless browser
(Debian's chromium; .ci/run installs it) shows the cell and the markers in the colours of the map, and
``python -m results.view`` serves the scene live on 127.0.0.1 (page fetched, scene read back over meshcat's
zmq socket)."""

import base64
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import urllib.request

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

import interop_sweeps

pytestmark = pytest.mark.slow  # sweeps, Ray or subprocesses: outside the `-m "not slow"` loop

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def ws_sweep(local_ray, tmp_path_factory):
    return interop_sweeps.run(tmp_path_factory, interop_sweeps.WORKSPACE)


def screenshot(page, out, size=(1000, 800)):
    if CHROMIUM is None:
        pytest.skip("no chromium (.ci/run installs Debian's chromium)")
    r = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
                        "--enable-unsafe-swiftshader", f"--window-size={size[0]},{size[1]}",
                        "--virtual-time-budget=15000", f"--screenshot={out}", f"file://{page}"],
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0 and os.path.isfile(out), r.stderr[-2000:]
    from PIL import Image
    return np.asarray(Image.open(out).convert("RGB")).astype(int)


def pixel_classes(img):
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return {"background": (r > 250) & (g > 250) & (b > 250),
            "green": (g > 150) & (r < 60) & (b < 60),  # reachable markers (0, 0.75, 0), unlit
            "red": (r > 170) & (g < 40) & (b < 40),  # unreachable markers (0.85, 0, 0)
            "robot": (np.abs(r - g) <= 6) & (b - r >= 2) & (b - r <= 30) & (r > 60) & (r < 245)}  # (.62,.62,.66)


def half_reachable_root(ws_sweep, tmp_path, reachable):
    """The sweep's config and its RRTConnect map on the top level, with ``reachable`` set by the given rule."""
    root = tmp_path / "view_sweep"
    root.mkdir()
    shutil.copy(os.path.join(ws_sweep["root"], "config.json"), root / "config.json")
    m = ws_sweep["map"]
    m = m.filter(pc.and_(pc.equal(m["planner"], "RRTConnect"), pc.equal(m["iz"], pc.max(m["iz"]))))
    y = m["y"].to_numpy()
    m = m.set_column(m.schema.get_field_index("reachable"), "reachable", pa.array(reachable(y)))
    pq.write_table(m, root / "map.parquet")
    return str(root), int(reachable(y).sum()), m.num_rows


def test_static_page_shows_cell_and_markers_in_a_real_browser(ws_sweep, tmp_path):
    for rule, expect in ((lambda y: y > 0, "half"), (lambda y: np.ones(len(y), bool), "all")):
        sub = tmp_path / expect
        sub.mkdir()
        root, n_reach, n = half_reachable_root(ws_sweep, sub, rule)
        page = sub / "view.html"
        r = subprocess.run([sys.executable, "-m", "results.view", root, "--static", str(page)], cwd=ROOT,
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-3000:]
        text = page.read_text()
        assert not re.search(r"""(src|href)=["']https?:""", text)  # self-contained: opens offline
        info = json.loads(re.search(r"<script id='bp-info' type='application/json'>(.*?)</script>", text).group(1))
        shown = next(l for l in info["layers"] if l["name"] == info["shown"])
        assert shown["group"][0] == "RRTConnect" and shown["coloring"] == "reachability"
        assert shown["reachable"] == n_reach and shown["total"] == n == 12
        img = screenshot(str(page), str(sub / "shot.png"))
        c = pixel_classes(img[100:])  # below the page's panel (its legend has both marker colours)
        h, w = c["background"].shape
        assert c["background"].mean() > 0.3  # the background is the page's white
        centre = ~c["background"][h // 4: 3 * h // 4, w // 4: 3 * w // 4]
        assert centre.mean() > 0.2  # the cell fills the middle of the view
        assert c["robot"].sum() > 2000  # the grey robot is drawn
        g, red = c["green"].sum(), c["red"].sum()
        if expect == "all":
            assert g > 100 and red == 0
        else:  # 6 of 12 markers reachable: both colours, in comparable amounts (perspective changes sizes)
            assert g > 50 and red > 50 and 0.33 < g / red < 3.0, (g, red)


def test_live_viewer_serves_the_scene(ws_sweep):
    import umsgpack
    import zmq
    p = subprocess.Popen([sys.executable, "-m", "results.view", ws_sweep["root"]], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        line = ""
        t0 = time.time()
        while "serving" not in line and time.time() - t0 < 180:
            line = p.stdout.readline()
            assert line or p.poll() is None, p.stderr.read()[-3000:]
        url = re.search(r"(http://127\.0\.0\.1:\d+/static/)", line).group(1)
        zmq_url = re.search(r"zmq (tcp://[\d.:]+)", line).group(1)
        page = urllib.request.urlopen(url, timeout=30).read().decode()
        assert "MeshCat.Viewer" in page
        assert len(urllib.request.urlopen(url + "main.min.js", timeout=30).read()) > 100_000
        sock = zmq.Context.instance().socket(zmq.REQ)
        sock.setsockopt(zmq.RCVTIMEO, 30000)
        sock.connect(zmq_url)
        sock.send(b"get_scene")
        scene = sock.recv().decode()
        sock.close()
        paths = {umsgpack.unpackb(base64.b64decode(b))["path"]
                 for b in re.findall(r"octet-binary;base64,([A-Za-z0-9+/=]+)\"", scene)}
        for group in ("IK_length_ws", "RRTConnect_length_ws"):
            for coloring in ("reachability", "cost"):
                assert f"/meshcat/markers/{group}/{coloring}" in paths
        assert "/meshcat/cell/visuals/table" in paths and "/meshcat/cell/visuals/suction_cup" in paths
    finally:
        os.killpg(p.pid, signal.SIGINT)  # the view and the meshcat server it started (its own session)
        try:
            p.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(30)


def test_report_links_the_static_viewer(ws_sweep, tmp_path):
    from results.report import build_report
    path = build_report(ws_sweep["root"], out=str(tmp_path / "report.html"), ik_seed_study="off", cell_picture=False)
    page = open(path, encoding="utf-8").read()
    assert 'href="report_assets/viewer.html"' in page and "3-D view" in page
    viewer = (tmp_path / "report_assets" / "viewer.html").read_text()
    assert "MeshCat.Viewer" in viewer and "RRTConnect_length_ws/reachability" in viewer
    idx = json.loads((tmp_path / "report_assets" / "report.json").read_text())
    assert "3-D viewer" not in " ".join(t for t, _ in idx["failed"])


def scene_commands(page_text):
    import umsgpack
    return [umsgpack.unpackb(base64.b64decode(b))
            for b in re.findall(r"octet-binary;base64,([A-Za-z0-9+/=]+)\"", page_text)]


def test_stored_path_is_animated_and_detector_grasps_drawn(ws_sweep, tmp_path):
    """The sweep stored its paths: the page animates the first successful RRTConnect grasp's path, and its last
    frame puts the suction cup where pinocchio's FK of the path's end puts it; a grasp file adds its markers."""
    import pinocchio as pin
    import pyarrow.dataset as pads

    from binpick_core.cell.build import CellSpec, build_cell
    from tasks.shard_layout import PARTITIONING
    grasps = tmp_path / "grasps.csv"
    grasps.write_text("dx,dy,dz,vx,vy,vz,rank\n0.5,0.1,0.0,0,0,1,1\n0.6,-0.2,0.0,0,0.3,1,2\n0.7,0.3,0.0,0.2,0,1,3\n")
    page = tmp_path / "view.html"
    r = subprocess.run([sys.executable, "-m", "results.view", ws_sweep["root"], "--static", str(page), "--grasps",
                        str(grasps)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    text = page.read_text()
    info = json.loads(re.search(r"<script id='bp-info' type='application/json'>(.*?)</script>", text).group(1))
    assert info["grasps"]["n"] == 3
    ds = pads.dataset(os.path.join(ws_sweep["root"], "shards"), format="arrow",
                      partitioning=pads.partitioning(PARTITIONING, flavor="hive"))
    t = ds.to_table(columns=["planner", "grasp_id", "outcome", "path"]).to_pylist()
    ok = sorted((r["grasp_id"], r["path"]) for r in t if r["planner"] == "RRTConnect" and r["outcome"] == "success")
    assert ok and all(p is not None for _, p in ok)
    gid, path = ok[0]
    anim = info["animation"]
    assert anim["grasp_id"] == gid and anim["waypoints"] == len(path) and anim["frames"] > 1
    cmds = scene_commands(text)
    assert any(c["path"] == "/meshcat/grasps/detector" and c["type"] == "set_object" for c in cmds)
    (sa,) = [c for c in cmds if c["type"] == "set_animation"]
    tracks = {a["path"]: a["clip"]["tracks"] for a in sa["animations"]}
    assert "/meshcat/cell/visuals/table" not in tracks  # obstacles stay
    pos = next(tr for tr in tracks["/meshcat/cell/visuals/suction_cup"] if tr["name"] == ".position")
    last = pos["keys"][-1]["value"]
    cfg = json.load(open(os.path.join(ws_sweep["root"], "config.json")))
    cell = build_cell(CellSpec.from_dict(cfg["cell"]))
    gd = pin.GeometryData(cell.mesh_model)
    pin.updateGeometryPlacements(cell.model, cell.model.createData(), cell.mesh_model, gd, np.asarray(path[-1]))
    want = gd.oMg[cell.mesh_model.getGeometryId("suction_cup")].translation
    np.testing.assert_allclose(last, want, atol=1e-6)
    # a chosen grasp's path; an unreachable one is one error line
    if len(ok) > 1:
        r = subprocess.run([sys.executable, "-m", "results.view", ws_sweep["root"], "--static", str(page),
                            "--path-grasp", str(ok[1][0])], cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-3000:]
        info = json.loads(re.search(r"<script id='bp-info' type='application/json'>(.*?)</script>",
                                    page.read_text()).group(1))
        assert info["animation"]["grasp_id"] == ok[1][0] and info["animation"]["waypoints"] == len(ok[1][1])
    bad = next(r["grasp_id"] for r in t if r["planner"] == "RRTConnect" and r["outcome"] != "success")
    r = subprocess.run([sys.executable, "-m", "results.view", ws_sweep["root"], "--static", str(tmp_path / "b.html"),
                        "--path-grasp", str(bad)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--path-grasp" in r.stderr, r.stderr


def test_bad_map_is_one_line(tmp_path):
    pq.write_table(pa.table({"x": [0.5]}), tmp_path / "map.parquet")
    for root in (tmp_path, tmp_path / "nothing"):
        r = subprocess.run([sys.executable, "-m", "results.view", str(root), "--static", str(tmp_path / "v.html")],
                           cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and "map" in r.stderr, r.stderr
    assert not (tmp_path / "v.html").exists()
