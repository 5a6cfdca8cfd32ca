"""Plan one chunk of test grasps into one Arrow table (a shard), and the shard's identity on storage.

A worker process builds its cell (from the driver's shipped files, ``tasks.shipment``), planner and grasp sets
once (cached by the sweep id) and keeps them for every chunk it is given. It returns the table; the driver writes it through :class:`binpick_core.files.Storage`
(local, s3://, ...), so workers need no shared file system and no storage credentials.

A shard stands for exactly one chunk: its metadata names the sweep id and the chunk (planner, objective, region,
rep, index, start, stop, rows), and it lives at the one path that chunk maps to. :func:`read_shard` accepts it
only if all of that matches; anything else is treated as missing.
"""

from __future__ import annotations

import json
import socket
import time

import numpy as np
import pyarrow as pa

from binpick_core.collision.kernel_cache import KERNELS
from binpick_core.files import TMP_PREFIX, Storage
from binpick_core.reachability.map import matrix_to_quat
from tasks.provenance import attempt_seed, package_versions
from tasks.shard_layout import CHUNK_INDEX, SHARD_DIR, SHARD_SCHEMA
from tasks.spec import Chunk, SweepSpec

_WORKER: dict = {}


def _worker_state(spec: SweepSpec, shipment=None):
    """Per-process cache: (cell, PathPlanner, grasp sets) for this sweep. With the driver's
    :class:`tasks.shipment.Shipment` the cell is built from this node's copies of the driver's files and caches
    (the ACM included), else from the spec's own paths (a serial run in the driver's process)."""
    key = spec.sweep_id
    if key not in _WORKER:
        from binpick_core.cell.build import build_cell
        from binpick_core.planning.planner import PathPlanner
        _WORKER.clear()
        cell = shipment.build_cell() if shipment is not None else build_cell(spec.cell_spec())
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


def plan_chunk(spec: SweepSpec, chunk: Chunk, shipment=None) -> pa.Table:
    cell, planner, sets = _worker_state(spec, shipment)
    if chunk.region not in sets:
        sets[chunk.region] = spec.grasp_set(chunk.region)
    gs = sets[chunk.region]
    ids = np.arange(chunk.start, chunk.stop)
    pid, oid = gs.split(ids)
    start = cell.scan(spec.settings.scan)
    rows = {f.name: [] for f in SHARD_SCHEMA}
    seed0 = spec.settings.seed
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
        rows["n_checks"].append(int(a.n_checks))
        rows["wall_capped"].append(bool(a.wall_capped))
    quat = matrix_to_quat(gs.rotations[oid])
    xyz = gs.points.xyz[pid]
    idx = gs.points.index[pid]
    cols = {"grasp_id": ids, "point_id": pid, "orientation_id": oid, "ix": idx[:, 0], "iy": idx[:, 1],
            "iz": idx[:, 2], "box": gs.points.box[pid], "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
            "qx": quat[:, 0], "qy": quat[:, 1], "qz": quat[:, 2], "qw": quat[:, 3]}
    rows.update(cols)
    table = pa.table({f.name: pa.array(rows[f.name], type=f.type) for f in SHARD_SCHEMA}, schema=SHARD_SCHEMA)
    planner.save_caches()  # after every chunk: a Ray worker ends without running exit hooks
    return table.replace_schema_metadata(shard_metadata(spec, cell.hash, chunk))


def shard_metadata(spec: SweepSpec, cell_hash: str, chunk: Chunk) -> dict:
    return {"sweep_id": spec.sweep_id, "cell_hash": cell_hash, "rows": str(len(chunk)),
            "chunk": json.dumps(chunk.__dict__, sort_keys=True), "chunk_key": spec.chunk_key(chunk),
            "versions": json.dumps(package_versions())}




def index_chunk(spec: SweepSpec, chunk: Chunk) -> None:
    """Record this sweep's shard of ``chunk`` in the output root's chunk index."""
    Storage(spec.output_root).write_text(f"{CHUNK_INDEX}/{spec.chunk_key(chunk)}",
                                         f"{spec.sweep_id}/{shard_relpath(chunk)}")


def store_computed(storage: Storage, spec: SweepSpec, chunk: Chunk, table: pa.Table) -> None:
    """Driver side: write a worker's shard of ``chunk`` stamped with the driver's chunk key, and index it. A
    worker's own key may differ (other library versions on its node): the index entry and the stamp it is checked
    against must be one key, the driver's."""
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    store_shard(storage, chunk, table.replace_schema_metadata({**meta, "chunk_key": spec.chunk_key(chunk)}))
    index_chunk(spec, chunk)


def reuse_chunks(spec: SweepSpec, storage: Storage, todo) -> tuple[list, list]:
    """(chunks copied from earlier sweeps' shards of the same work, chunks still to compute). A shard is taken
    only when its metadata names the same chunk key and its rows are the chunk's grasps; it is written into
    this sweep with this sweep's metadata."""
    root = Storage(spec.output_root)
    reused, rest = [], []
    for c in todo:
        key = spec.chunk_key(c)
        where = root.read_bytes(f"{CHUNK_INDEX}/{key}")
        t = None
        if where is not None:
            try:
                t = read_table(root, where.decode())
            except (OSError, pa.ArrowException):
                t = None
        meta = {k.decode(): v.decode() for k, v in ((t.schema.metadata or {}) if t is not None else {}).items()}
        if (t is None or meta.get("chunk_key") != key or not t.schema.remove_metadata().equals(SHARD_SCHEMA)
                or t.column("grasp_id").to_pylist() != list(range(c.start, c.stop))):
            rest.append(c)
            continue
        store_shard(storage, c, t.replace_schema_metadata({**shard_metadata(spec, meta["cell_hash"], c),
                                                           "versions": meta.get("versions", "{}")}))
        reused.append(c)
    return reused, rest


def shard_relpath(chunk: Chunk) -> str:
    return f"{SHARD_DIR}/{chunk.relpath}"


def _write_ipc(table: pa.Table):
    def write(f):
        with pa.ipc.new_file(f, table.schema) as w:
            w.write_table(table)
    return write


def write_shard(table: pa.Table, path: str) -> None:
    """Write a table as one Arrow IPC file at a local path or URI (atomically, see ``binpick_core.files``)."""
    folder, _, name = path.rpartition("/")
    Storage(folder or ".").write(name, _write_ipc(table))


def store_shard(storage: Storage, chunk: Chunk, table: pa.Table) -> str:
    """Write a chunk's shard under the sweep's storage; returns its label."""
    return storage.write(shard_relpath(chunk), _write_ipc(table))


def read_table(storage: Storage, rel: str) -> pa.Table:
    """An Arrow IPC file (raises OSError / pyarrow errors on a missing or damaged file)."""
    with storage.open_input(rel) as f:
        return pa.ipc.open_file(f).read_all()


def read_shard(storage: Storage, spec: SweepSpec, chunk: Chunk) -> tuple[pa.Table | None, str]:
    """``(table, "")`` if the chunk's shard is whole and is this chunk's, else ``(None, why)``."""
    try:
        t = read_table(storage, shard_relpath(chunk))
    except FileNotFoundError:
        return None, "missing"
    except (OSError, pa.ArrowException) as e:
        return None, f"unreadable ({str(e).splitlines()[0][:80] if str(e) else type(e).__name__})"
    meta = {k.decode(): v.decode() for k, v in (t.schema.metadata or {}).items()}
    if not t.schema.remove_metadata().equals(SHARD_SCHEMA):
        return None, "wrong schema"
    if meta.get("sweep_id") != spec.sweep_id:
        return None, f"of another sweep ({meta.get('sweep_id')})"
    try:
        named = json.loads(meta.get("chunk", ""))
    except ValueError:
        named = None
    if named != chunk.__dict__:
        return None, f"metadata names another chunk ({named})"
    if not (t.num_rows == len(chunk) == int(meta.get("rows", -1))
            and t.column("grasp_id").to_pylist() == list(range(chunk.start, chunk.stop))):
        return None, "wrong rows"
    return t, ""


def scan_shards(storage: Storage, spec: SweepSpec, chunks=None):
    """Read the sweep's expected shards: ``(tables by chunk, {chunk: why} of the missing or invalid ones, other
    files under shards/ that are no shard of this sweep, temporary files of writers)``. Never a glob: only the
    paths the chunk list maps to are read."""
    chunks = spec.chunks() if chunks is None else chunks
    expected = {shard_relpath(c): c for c in chunks}
    files = storage.list_files(SHARD_DIR)
    tmp = [f for f in files if f.rsplit("/", 1)[-1].startswith(TMP_PREFIX)]
    extra = [f for f in files if f not in expected and f not in tmp]
    present = set(files)
    good, bad = {}, {}
    for rel, c in expected.items():
        if rel not in present:
            bad[c] = "missing"
            continue
        t, why = read_shard(storage, spec, c)
        if t is None:
            bad[c] = why
        else:
            good[c] = t
    return good, bad, extra, tmp


def run_chunk(spec: SweepSpec, shipment, chunk: Chunk) -> pa.Table:
    """Plan a chunk on a worker: it receives the typed spec and ``shipment`` (the driver's cell files and caches,
    ``tasks.shipment``); the driver writes the returned shard."""
    table = plan_chunk(spec, chunk, shipment)
    KERNELS.seal()  # what this worker compiled is proven from now on (a killed worker's files are not)
    return table


def summary(chunk: Chunk, table: pa.Table) -> dict:
    """The driver's per-chunk numbers (progress bar, run.json)."""
    outcomes = table.column("outcome").to_pylist()
    return {"chunk": chunk, "rows": table.num_rows, "success": outcomes.count("success"),
            "node": table.column("node")[0].as_py() if table.num_rows else ""}
