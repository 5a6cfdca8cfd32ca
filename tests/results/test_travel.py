"""A sweep folder that travels: the sweep keeps its cell's files (<sweep>/cell/, tasks.shipment), so
results.report, rank, view and export work on a copy of the folder, from another working directory, after the
cell's original files (a user's own URDF and meshes) are deleted."""

from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from cell_files import copy_ur5
from sweep_helpers import SMALL, tiny_spec

pytestmark = pytest.mark.slow  # sweeps, Ray or subprocesses: outside the `-m "not slow"` loop


def _cli(module, *args, cwd):
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600, env={**os.environ, "PYTHONPATH": os.environ.get("PYTHONPATH", "")})


def test_a_copied_sweep_without_its_cell_files(local_ray, tmp_path):
    from sweep.run import run_sweep
    urdf = copy_ur5(tmp_path / "robot")  # the user's own robot files, by absolute path
    spec = tiny_spec(tmp_path / "out", [*SMALL, "sweep.repetitions=1", f"cell.robot.urdf={urdf}"])
    run_sweep(spec, progress=False)
    laptop = tmp_path / "laptop" / spec.sweep_id
    shutil.copytree(spec.root, laptop)
    shutil.rmtree(tmp_path / "robot")  # the originals are gone
    shutil.rmtree(spec.root)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()

    r = _cli("results.report", str(laptop), cwd=elsewhere)
    assert r.returncode == 0, r.stderr
    assert (laptop / "report.html").is_file() and "not valid JSON" not in r.stderr
    r = _cli("results.view", str(laptop), "--static", str(elsewhere / "v.html"), cwd=elsewhere)
    assert r.returncode == 0 and (elsewhere / "v.html").stat().st_size > 10_000, r.stderr
    r = _cli("results.export", "parquet", str(laptop), "--out", str(elsewhere / "pq"), cwd=elsewhere)
    assert r.returncode == 0, r.stderr
    c = np.asarray(spec.cell.bin.center)
    with open(elsewhere / "g.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["quadrant", "rank", "dx", "dy", "dz", "vx", "vy", "vz"])
        w.writerow(["NE", 1, *(c + [0.06, 0.08, 0.035]), 0, 0, 1])
    r = _cli("results.rank", "--map", str(laptop / "map.parquet"), "--grasps", str(elsewhere / "g.csv"),
             "--out", str(elsewhere / "o.csv"), cwd=elsewhere)
    assert r.returncode == 0 and "goal check on" in r.stderr, r.stderr
