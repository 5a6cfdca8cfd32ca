"""results.report, rank, view and export on an s3:// sweep (a real S3 API server, moto, on localhost): rank and
view read the map, config, shards and the cell's files in place through pyarrow.fs; report and export through a
local copy of the sweep folder (results.reduce.local_sweep: they write their default outputs beside the data),
the cell from the files the folder keeps."""

from __future__ import annotations

import csv
import os
import subprocess
import sys

import numpy as np
import pytest
from test_faults import s3_server  # noqa: F401  (the fixture)

from sweep_helpers import SMALL, tiny_spec

pytestmark = pytest.mark.slow  # sweeps, Ray or subprocesses: outside the `-m "not slow"` loop


def test_results_commands_on_an_s3_sweep(local_ray, s3_server, monkeypatch, tmp_path):  # noqa: F811
    from binpick_core.files import Storage
    from sweep.run import run_sweep
    port, env = s3_server
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    monkeypatch.setenv("BINPICK_CACHE", str(tmp_path / "cache"))
    uri = f"s3://sweeps/res?endpoint_override=127.0.0.1:{port}&scheme=http&allow_bucket_creation=true"
    spec = tiny_spec(f"'{uri}'", [*SMALL, "sweep.repetitions=1"])
    run_sweep(spec, progress=False)
    assert Storage(spec.root).read_bytes("cell/shipment.json") is not None  # the cell travels with the sweep

    def cli(module, *args):
        return subprocess.run([sys.executable, "-m", module, *args], cwd=tmp_path, capture_output=True, text=True,
                              timeout=600, env={**os.environ})

    c = np.asarray(spec.cell.bin.center)
    with open(tmp_path / "g.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["quadrant", "rank", "dx", "dy", "dz", "vx", "vy", "vz"])
        w.writerow(["NE", 1, *(c + [0.06, 0.08, 0.035]), 0, 0, 1])
    r = cli("results.rank", "--map", spec.root, "--grasps", str(tmp_path / "g.csv"), "--out", str(tmp_path / "o.csv"))
    assert r.returncode == 0 and "goal check on" in r.stderr, r.stderr
    r = cli("results.view", spec.root, "--static", str(tmp_path / "v.html"))
    assert r.returncode == 0 and (tmp_path / "v.html").stat().st_size > 10_000, r.stderr
    assert not (tmp_path / "cache" / "sweeps").exists()  # in place: no copy of the sweep folder
    r = cli("results.report", spec.root, "--out", str(tmp_path / "r.html"))
    assert r.returncode == 0 and (tmp_path / "r.html").stat().st_size > 10_000, r.stderr
    r = cli("results.export", "parquet", spec.root, "--out", str(tmp_path / "pq"))
    assert r.returncode == 0 and (tmp_path / "pq").is_dir(), r.stderr
    r = cli("results.rank", "--map", f"{spec.root.partition('?')[0]}/map.parquet?{spec.root.partition('?')[2]}",
            "--grasps", str(tmp_path / "g.csv"), "--out", str(tmp_path / "o2.csv"))  # the map's own URI
    assert r.returncode == 0 and (tmp_path / "o2.csv").read_text() == (tmp_path / "o.csv").read_text(), r.stderr
    assert not (tmp_path / "s3:").exists()
