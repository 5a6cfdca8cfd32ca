"""Shared helpers of the tests: tiny sweeps, hand-built shards, map comparison."""

from __future__ import annotations

import contextlib
import os
import time

import pyarrow as pa

from tasks.config import compose  # noqa: F401  (re-exported for the tests)
from tasks.shard_layout import SHARD_SCHEMA
from tasks.shards import write_shard


def tiny_spec(tmp_path, extra=()):
    from tasks.config import load_spec
    return load_spec(["sweep=tiny", f"output_root={tmp_path}", "report=false", *extra])


def shard_files(root: str) -> list[str]:
    out = []
    for d, _, files in os.walk(os.path.join(root, "shards")):
        out += [os.path.join(d, f) for f in files if f.endswith(".arrow")]
    return sorted(out)


# A tiny sweep, smaller still: 1 x 3 bin points x 9 orientations, 2 repetitions, 18 chunks of 3 attempts.
SMALL = ["sweep.region_overrides.bin.counts=[1,3]", "sweep.region_overrides.bin.orientations.spins_deg=[0]",
         "sweep.chunk_size=3"]
TIMING = ("planning_time", "rep_planning_time")  # measured, differ run to run; everything else (cost in
# weights.phi4=checks) must not
# the measured columns of a shard (and where it was planned): all others are a function of the config and seed
SHARD_TIMING = ("planning_time", "simplify_time", "attempt_time", "node")


def _busy(seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


@contextlib.contextmanager
def cpu_hogs(n: int | None = None, seconds: float = 600.0, cpu: int | None = None):
    """``n`` processes (default: one per core) each spinning a bounded busy loop, stopped on exit: another job on
    the same machine. ``cpu``: all pinned to that core."""
    import multiprocessing as mp
    procs = [mp.get_context("spawn").Process(target=_busy, args=(seconds,), daemon=True)
             for _ in range(n or os.cpu_count() or 2)]
    for p in procs:
        p.start()
        if cpu is not None:
            os.sched_setaffinity(p.pid, {cpu})
    try:
        yield procs
    finally:
        for p in procs:
            p.terminate()
            p.join()


def assert_same_shard(a, b, skip=SHARD_TIMING):
    """Two shards (or attempt tables) equal row by row in every column but the measured ones."""
    assert a.column_names == b.column_names and a.num_rows == b.num_rows
    for c in a.column_names:
        if c not in skip:
            x, y = a[c].to_pylist(), b[c].to_pylist()
            bad = [i for i, (u, v) in enumerate(zip(x, y)) if u != v and not (u != u and v != v)]  # NaN == NaN
            assert not bad, f"column {c} differs in rows {bad}"


def assert_same_map(a, b, skip=TIMING):
    """Two maps equal in every column but the measured ones (NaN equals NaN)."""
    import numpy as np
    assert a.column_names == b.column_names and a.num_rows == b.num_rows
    for c in a.column_names:
        if c in skip:
            continue
        if pa.types.is_list(a.schema.field(c).type):  # the repetitions' lists
            assert a[c].to_pylist() == b[c].to_pylist(), c
            continue
        x, y = a[c].to_numpy(zero_copy_only=False), b[c].to_numpy(zero_copy_only=False)
        same = np.array_equal(x, y, equal_nan=True) if x.dtype.kind == "f" else np.array_equal(x, y)
        assert same, c


# ---- hand-built shards (no planning) ------------------------------------------------------------------------
def row(gid, outcome, length=1.0, ptime=0.1, etime=1.0, xyz=None, oid=0, box=0, ix=0, iy=0, iz=0):
    ok = outcome == "success"
    xyz = (0.01 * gid, 0.0, 0.0) if xyz is None else xyz
    nan = float("nan")
    return {"grasp_id": gid, "point_id": gid, "orientation_id": oid, "ix": ix, "iy": iy, "iz": iz, "box": box,
            "x": xyz[0], "y": xyz[1], "z": xyz[2], "qx": 0.0, "qy": 0.0, "qz": 0.0, "qw": 1.0,
            "outcome": outcome, "n_branches": 0 if outcome == "no_ik" else 8, "n_valid_branches": 8 if ok else 0,
            "planning_time": ptime if ok else 5.0, "simplify_time": 0.0, "path_length": length if ok else nan,
            "waypoints": 10 if ok else 0, "execution_time": etime if ok else nan, "min_clearance": 0.01,
            "seed": 1, "goal": None, "path": None, "repaired": False, "attempt_time": 0.01, "message": "", "node": "n",
            "n_checks": 100 * gid + 7 if ok else 0, "wall_capped": False}


def write_shards(root, reps: dict, planner="P", objective="O", region="R"):
    """reps: {rep: [rows]} -> one shard per rep under hive partitions."""
    for rep, rows in reps.items():
        t = pa.table({f.name: pa.array([r[f.name] for r in rows], type=f.type) for f in SHARD_SCHEMA},
                     schema=SHARD_SCHEMA)
        write_shard(t, os.path.join(root, "shards", f"planner={planner}/objective={objective}/region={region}/"
                                     f"rep={rep}/part-00000.arrow"))
