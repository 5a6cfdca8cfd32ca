"""Static 3-D viewer on a thesis_workspace-sized map (21,384 test grasps per planner, IK + LBKPIECE1 ->
4 marker layers): page build time and size, and in headless chromium (software WebGL, swiftshader: a lower
bound for a browser with a GPU) the time from navigation start until the scene is loaded and the frame rate while the camera orbits.
Positions/orientations are the real workspace region's; reachability is a fixed-seed random 60 %.

    python benchmarks/bench_view.py [--max-markers N]   (prints one table; output in benchmarks/results/)
"""

from __future__ import annotations

import argparse
import http.server
import threading
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from binpick_core.cell.build import CellSpec  # noqa: E402
from binpick_core.reachability.grasps import make_grasp_set  # noqa: E402
from binpick_core.reachability.map import matrix_to_quat  # noqa: E402
from tasks.config import compose  # noqa: E402

PROBE = """<script>(function(){var t0=performance.now();function wait(){if(document.body.dataset.sceneLoaded!=='yes')
{setTimeout(wait,20);return;}var tl=performance.now(),n=0,s=performance.now();var cam=viewer.camera;
function f(){n++;var a=(performance.now()-s)/1000;cam.position.set(1.8*Math.cos(a),1.2,1.8*Math.sin(a));
if(performance.now()-s<5000){requestAnimationFrame(f);}else{var p=document.createElement('pre');p.id='bench';
fetch('http://127.0.0.1:PORT/result',{method:'POST',mode:'no-cors',body:JSON.stringify({load_ms:tl,
fps:n/((performance.now()-s)/1000)})});}}
requestAnimationFrame(f);}wait();})();</script>"""


def synthetic_root(tmp: str) -> tuple[str, int]:
    cfg = compose(["sweep=thesis_workspace"])
    gs = make_grasp_set(cfg["regions"]["workspace"], CellSpec.from_dict(cfg["cell"]))
    n = len(gs)
    ids = np.arange(n)
    pid, oid = gs.split(ids)
    xyz, quat = gs.points.xyz[pid], matrix_to_quat(gs.rotations[oid])
    rng = np.random.default_rng(0)
    cols = []
    for planner in ("IK", "LBKPIECE1"):
        reach = rng.random(n) < 0.6
        cols.append({"planner": [planner] * n, "objective": ["length"] * n, "region": ["workspace"] * n,
                     "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "qx": quat[:, 0], "qy": quat[:, 1],
                     "qz": quat[:, 2], "qw": quat[:, 3], "reachable": reach,
                     "cost": np.where(reach, rng.random(n) * 3, np.inf)})
    t = pa.concat_tables([pa.table(c) for c in cols])
    root = os.path.join(tmp, "ws")
    os.makedirs(root)
    pq.write_table(t, os.path.join(root, "map.parquet"))
    with open(os.path.join(root, "config.json"), "w") as f:
        json.dump(cfg, f, default=str)
    return root, n


def serve_results():
    """A 127.0.0.1 server the page posts its numbers to (a file:// page cannot write anywhere else)."""
    got = {}

    class H(http.server.BaseHTTPRequestHandler):
        def do_POST(self):
            got["result"] = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
            self.send_response(204)
            self.end_headers()

        def log_message(self, *a):
            pass

    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), H)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    return srv, got


def measure(chromium, page, got, timeout=180.0) -> dict:
    got.clear()
    p = subprocess.Popen([chromium, "--headless", "--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader",
                          "--window-size=1000,800", f"file://{page}"], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    t0 = time.time()
    while "result" not in got and time.time() - t0 < timeout:
        time.sleep(0.2)
    p.kill()
    p.wait()
    return got.get("result", {"load_ms": float("nan"), "fps": float("nan")})


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--max-markers", type=int, nargs="*", default=[30000, 5000])
    a = ap.parse_args()
    from results.view import write_static
    chromium = shutil.which("chromium")
    srv, got = serve_results()
    with tempfile.TemporaryDirectory() as tmp:
        root, n = synthetic_root(tmp)
        print(f"map: {n} test grasps x 2 planners (thesis_workspace region), 4 marker layers, 1 shown at a time")
        print(f"{'max markers':>12} {'shown/layer':>12} {'build [s]':>10} {'page [MB]':>10} {'load [s]':>9} {'fps':>6}")
        for mm in a.max_markers:
            page = os.path.join(tmp, f"view_{mm}.html")
            info = write_static(root, page, mm)
            text = open(page).read().replace("</body>", PROBE.replace("PORT", str(srv.server_port)) + "</body>")
            open(page, "w").write(text)
            res = measure(chromium, page, got) if chromium else {"load_ms": float("nan"), "fps": float("nan")}
            shown = info["layers"][0]["shown"]
            print(f"{mm:>12} {shown:>12} {info['build_s']:>10.2f} {info['bytes'] / 1e6:>10.2f} "
                  f"{res['load_ms'] / 1000:>9.2f} {res['fps']:>6.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
