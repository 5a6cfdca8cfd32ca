"""``python -m results.place`` on a small real workspace sweep over the table: the written cell's bin rests on
the table without sinking into it (checked by hand from the box dimensions), the printed bin sweep runs, and
bad input (an IK-only map, a bin region, a bin that fits nowhere) is one line with exit code 2. ``check_bin`` finds a bin
pushed into the table."""

import json
import os
import shlex
import shutil
import subprocess
import sys

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from binpick_core import BinpickError

import interop_sweeps
from binpick_core.cell.build import CellSpec

pytestmark = pytest.mark.slow  # sweeps, Ray or subprocesses: outside the `-m "not slow"` loop

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
FAST = ["--step", "0.02", "--yaw-step", "10"]


@pytest.fixture(scope="module")
def ws_sweep(local_ray, tmp_path_factory):
    return interop_sweeps.run(tmp_path_factory, interop_sweeps.WORKSPACE)


def place_cli(*args):
    return subprocess.run([sys.executable, "-m", "results.place", *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)


def test_placed_bin_rests_on_the_table_and_its_sweep_runs(ws_sweep, tmp_path):
    out = tmp_path / "placement"
    r = place_cli(ws_sweep["root"], "--out", out, *FAST)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "rests on table" in r.stdout
    spec = CellSpec.from_yaml(out / "cell" / "placed.yaml")
    b = spec.bin
    assert b.enabled
    table = next(o for o in spec.obstacles if o.name == "table")
    top = table.xyz[2] + table.dims[2] / 2
    # by hand: every bin part is a box turned about z only, so its lowest point is centre z - height/2; the
    # footprint (outer corners of the floor) lies on the table's top face
    for s in b.shapes():
        assert s.xyz[2] - s.dims[2] / 2 >= top - 1e-9, s.name
    floor = next(s for s in b.shapes() if s.name == "bin_floor")
    assert floor.xyz[2] - floor.dims[2] / 2 == pytest.approx(top, abs=1e-9)  # resting, not floating
    c, si = np.cos(b.yaw), np.sin(b.yaw)
    for u in (-1, 1):
        for v in (-1, 1):
            x = floor.xyz[0] + c * u * floor.dims[0] / 2 - si * v * floor.dims[1] / 2
            y = floor.xyz[1] + si * u * floor.dims[0] / 2 + c * v * floor.dims[1] / 2
            assert abs(x - table.xyz[0]) <= table.dims[0] / 2 and abs(y - table.xyz[1]) <= table.dims[1] / 2
    res = json.loads((out / "placement.json").read_text())
    assert res["placement"]["score"] > 0 and res["checks"]["collisions"] == []
    np.testing.assert_allclose(b.center, res["placement"]["center"], atol=1e-9)
    # the printed command sweeps the bin map there (shrunk to 2 grasps)
    line = r.stdout.strip().splitlines()[-1]
    cmd = shlex.split(line)
    assert cmd[:3] == ["python", "-m", "sweep"] and "cell=placed" in cmd
    extra = [f"output_root={tmp_path / 'sweeps'}", "report=false", "sweep.repetitions=1", "sweep.time_limit=0.3",
             "regions.placed.counts=[1,2]", "regions.placed.orientations.tilts=1",
             "regions.placed.orientations.spins_deg=[0]", "ray.num_cpus=2"]
    s = subprocess.run([sys.executable, *cmd[1:], *extra], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert s.returncode == 0, s.stderr[-3000:]
    root = (tmp_path / "sweeps" / "latest").resolve()  # the sweep just run
    cfg = json.loads((root / "config.json").read_text())
    np.testing.assert_allclose(cfg["cell"]["bin"]["center"], b.center, atol=1e-9)
    m = pq.read_table(root / "map.parquet")
    assert set(m["region"].to_pylist()) == {"placed"} and m.num_rows == 2


def test_bad_input_is_one_line(ws_sweep, tmp_path):
    r = place_cli(ws_sweep["root"], "--inner", "2,2", *FAST, "--out", tmp_path / "x")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "no feasible placement" in r.stderr, r.stderr
    ik = tmp_path / "ik_only"
    ik.mkdir()
    shutil.copy(os.path.join(ws_sweep["root"], "config.json"), ik / "config.json")
    m = ws_sweep["map"]
    pq.write_table(m.filter(pc.equal(m["planner"], "IK")), ik / "map.parquet")
    r = place_cli(ik, *FAST)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "IK" in r.stderr, r.stderr
    binreg = tmp_path / "bin_region"
    binreg.mkdir()
    cfg = json.load(open(os.path.join(ws_sweep["root"], "config.json")))
    cfg["regions"]["ws"] = {"type": "bin", "counts": [1, 2]}
    (binreg / "config.json").write_text(json.dumps(cfg))
    shutil.copy(os.path.join(ws_sweep["root"], "map.parquet"), binreg / "map.parquet")
    r = place_cli(binreg, *FAST)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "bin region" in r.stderr, r.stderr
    r = place_cli(ws_sweep["root"], "--inner", "0.3", *FAST)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--inner" in r.stderr, r.stderr
    assert not (ik / "placement").exists()


def test_check_bin_finds_a_bin_sunk_into_the_table(cell, tmp_path):
    from binpick_core.cell.build import build_cell
    from binpick_core.reachability.placement import check_bin
    ok = check_bin(cell, cell.scan())  # the default cell's bin rests on its table
    assert ok["collisions"] == [] and ok["support"]["obstacle"] == "table" and abs(ok["support"]["gap"]) < 1e-9
    assert ok["obstacles"]["table"]["distance"] == pytest.approx(0.0, abs=1e-6)
    d = cell.spec.to_dict()
    d["bin"]["center"] = [0.55, 0.0, -0.040]  # 5 mm into the table top: the cell refuses it ...
    with pytest.raises(BinpickError, match=r"^cell: bin and table overlap \(by 5.0 mm"):
        build_cell(d, cache_dir=tmp_path)
    d["bin"]["rests_on"] = "table"  # ... unless the contact is declared; check_bin still reports it
    sunk = check_bin(build_cell(d, cache_dir=tmp_path), cell.scan())
    hits = {(p, o) for p, o, _ in sunk["collisions"]}
    assert ("bin_floor", "table") in hits
    assert min(dd for p, o, dd in sunk["collisions"] if o == "table") == pytest.approx(-0.005, abs=1e-6)
