"""Plan one chunk of test grasps and write it as one Arrow IPC shard, atomically.

A worker process builds its cell, planner and grasp sets once (cached by the sweep id) and keeps them for
every chunk it is given. Shards are written to a temporary name in the target folder and renamed, so a
shard either exists whole or not at all.
"""

from __future__ import annotations

import json
import os
import socket
import time

import numpy as np
import pyarrow as pa

from binpick_core.columns import with_field_metadata
from binpick_core.files import write_atomic
from binpick_core.map import matrix_to_quat
from tasks.spec import Chunk, SweepSpec, attempt_seed, package_versions

SHARD_SCHEMA = pa.schema([
    ("grasp_id", pa.int64()), ("point_id", pa.int64()), ("orientation_id", pa.int32()),
    ("ix", pa.int32()), ("iy", pa.int32()), ("iz", pa.int32()), ("box", pa.int32()),
    ("x", pa.float64()), ("y", pa.float64()), ("z", pa.float64()),
    ("qx", pa.float64()), ("qy", pa.float64()), ("qz", pa.float64()), ("qw", pa.float64()),
    ("outcome", pa.string()), ("n_branches", pa.int32()), ("n_valid_branches", pa.int32()),
    ("planning_time", pa.float64()), ("simplify_time", pa.float64()), ("path_length", pa.float64()),
    ("waypoints", pa.int32()), ("execution_time", pa.float64()), ("min_clearance", pa.float64()),
    ("seed", pa.int64()), ("goal", pa.list_(pa.float64())), ("path", pa.list_(pa.list_(pa.float64()))),
    ("repaired", pa.bool_()), ("attempt_time", pa.float64()), ("message", pa.string()), ("node", pa.string()),
])
SHARD_SCHEMA = with_field_metadata(SHARD_SCHEMA)  # unit / frame / meaning per column (binpick_core/columns.py)

# The hive partitions of a shard's path (``Chunk.relpath``), read back as columns.
PARTITIONING = pa.schema([("planner", pa.string()), ("objective", pa.string()), ("region", pa.string()),
                          ("rep", pa.int32())])

_WORKER: dict = {}


def _worker_state(spec: SweepSpec):
    """Per-process cache: (cell, PathPlanner, grasp sets) for this sweep."""
    key = spec.sweep_id
    if key not in _WORKER:
        from binpick_core.cell import build_cell
        from binpick_core.planning import PathPlanner
        _WORKER.clear()
        cell = build_cell(spec.cell_spec())
        planner = PathPlanner(cell, spec.plan_settings())
        _WORKER[key] = (cell, planner, {})
    cell, planner, sets = _WORKER[key]
    return cell, planner, sets


def node_name() -> str:
    try:
        import ray
        if ray.is_initialized():
            return ray.get_runtime_context().get_node_id()
    except Exception:
        pass
    return socket.gethostname()


def plan_chunk(spec: SweepSpec, chunk: Chunk) -> pa.Table:
    cell, planner, sets = _worker_state(spec)
    if chunk.region not in sets:
        sets[chunk.region] = spec.grasp_set(chunk.region)
    gs = sets[chunk.region]
    ids = np.arange(chunk.start, chunk.stop)
    pid, oid = gs.split(ids)
    start = cell.scan(spec.raw.get("scan"))
    rows = {f.name: [] for f in SHARD_SCHEMA}
    seed0 = int(spec.raw["seed"])
    node = node_name()
    for g in ids:
        s = attempt_seed(seed0, chunk.planner, chunk.objective, chunk.region, chunk.rep, int(g))
        t0 = time.perf_counter()
        a = planner.plan(gs.pose(g), chunk.planner, chunk.objective, seed=s, start=start)
        rows["attempt_time"].append(time.perf_counter() - t0)
        rows["outcome"].append(a.outcome)
        rows["n_branches"].append(a.n_branches)
        rows["n_valid_branches"].append(a.n_valid_branches)
        for f in ("planning_time", "simplify_time", "path_length", "execution_time", "min_clearance"):
            rows[f].append(float(getattr(a, f)))
        rows["waypoints"].append(a.waypoints)
        rows["seed"].append(s)
        rows["goal"].append(None if a.goal is None else a.goal.tolist())
        rows["path"].append(None if a.path is None else a.path.tolist())
        rows["repaired"].append(a.repaired)
        rows["message"].append(a.message)
        rows["node"].append(node)
    quat = matrix_to_quat(gs.rotations[oid])
    xyz = gs.points.xyz[pid]
    idx = gs.points.index[pid]
    cols = {"grasp_id": ids, "point_id": pid, "orientation_id": oid, "ix": idx[:, 0], "iy": idx[:, 1],
            "iz": idx[:, 2], "box": gs.points.box[pid], "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
            "qx": quat[:, 0], "qy": quat[:, 1], "qz": quat[:, 2], "qw": quat[:, 3]}
    rows.update(cols)
    table = pa.table({f.name: pa.array(rows[f.name], type=f.type) for f in SHARD_SCHEMA}, schema=SHARD_SCHEMA)
    return table.replace_schema_metadata(shard_metadata(spec, cell.hash, chunk))


def shard_metadata(spec: SweepSpec, cell_hash: str, chunk: Chunk) -> dict:
    return {"sweep_id": spec.sweep_id, "cell_hash": cell_hash, "rows": str(len(chunk)),
            "chunk": json.dumps(chunk.__dict__), "versions": json.dumps(package_versions())}


def write_shard(table: pa.Table, path: str) -> None:
    def write(f):
        with pa.ipc.new_file(f, table.schema) as w:
            w.write_table(table)
    write_atomic(path, write)


def shard_complete(path: str, spec: SweepSpec, chunk: Chunk) -> bool:
    """A shard is reused only if it reads back whole with the expected schema, sweep id and row count."""
    try:
        with pa.memory_map(path) as src:
            t = pa.ipc.open_file(src).read_all()
    except (OSError, pa.ArrowInvalid, pa.ArrowException):
        return False
    meta = t.schema.metadata or {}
    return (t.schema.remove_metadata().equals(SHARD_SCHEMA) and t.num_rows == len(chunk)
            and meta.get(b"sweep_id", b"").decode() == spec.sweep_id)


def run_chunk(raw: dict, chunk: Chunk) -> dict:
    """Plan a chunk and write its shard; returns a small summary for the driver's progress bar."""
    spec = SweepSpec(raw)
    path = os.path.join(spec.root, "shards", chunk.relpath)
    table = plan_chunk(spec, chunk)
    write_shard(table, path)
    outcomes = table.column("outcome").to_pylist()
    return {"chunk": chunk, "rows": table.num_rows, "success": outcomes.count("success"),
            "node": table.column("node")[0].as_py() if table.num_rows else ""}
