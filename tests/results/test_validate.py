"""results.validate: held-out poses lie in the mapped region and tilt cone; bad input is one line + exit 2."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from binpick_core.reachability.grasps import make_grasp_set
from binpick_core.reachability.map import ReachabilityMap, matrix_to_quat
from results.validate import held_out_poses, main

pytestmark = pytest.mark.slow  # sweeps, Ray or subprocesses: outside the `-m "not slow"` loop


def _bin_map_table(tilt_deg=30.0):
    reg = {"type": "bin", "counts": [3, 3], "height": 0.035, "orientations": {"tilt_deg": tilt_deg}}
    gs = make_grasp_set(reg)
    pid, oid = gs.split(np.arange(len(gs)))
    xyz, idx = gs.points.xyz[pid], gs.points.index[pid]
    q = matrix_to_quat(gs.rotations[oid])
    n = len(gs)
    t = pa.table({"region": ["bin"] * n, "grasp_id": np.arange(n), "ix": idx[:, 0], "iy": idx[:, 1],
                  "iz": idx[:, 2], "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "qx": q[:, 0], "qy": q[:, 1],
                  "qz": q[:, 2], "qw": q[:, 3], "reachable": np.ones(n, bool), "phi3": np.zeros(n),
                  "phi4": np.zeros(n), "phi5": np.zeros(n)})
    return t.replace_schema_metadata({"config": json.dumps({"cell": {}, "regions": {"bin": reg}})})


def test_held_out_poses_fill_the_region_and_the_tilt_cone():
    m = ReachabilityMap.from_table(_bin_map_table(20.0))
    T = held_out_poses(m, 500, seed=3)
    assert T.shape == (500, 4, 4) and m.inside(T[:, :3, 3]).all()
    assert np.allclose(T[:, 2, 3], T[0, 2, 3])  # the grid's height
    tilt = np.degrees(np.arccos(np.clip(-T[:, 2, 2], -1, 1)))  # approach (tool z) from straight down
    assert tilt.max() <= 20.0 + 1e-9 and tilt.max() > 15.0
    # uniform in the cell: the four quarters of the region each hold about a quarter of the poses
    lo, hi = m.points.min(0), m.points.max(0)
    mid = 0.5 * (lo + hi)
    quarter = (T[:, 0, 3] > mid[0]).astype(int) * 2 + (T[:, 1, 3] > mid[1])
    assert np.all(np.abs(np.bincount(quarter, minlength=4) - 125) < 40)
    assert np.array_equal(T, held_out_poses(m, 500, seed=3))  # seeded


def test_bad_input_is_one_line(tmp_path, capsys):
    t = _bin_map_table().replace_schema_metadata({})
    pq.write_table(t, tmp_path / "map.parquet")
    assert main(["--map", str(tmp_path / "map.parquet"), "--n", "10"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "config" in err[0]
    pq.write_table(_bin_map_table(), tmp_path / "map.parquet")
    assert main(["--map", str(tmp_path / "map.parquet"), "--n", "0"]) == 2
    assert "--n" in capsys.readouterr().err
