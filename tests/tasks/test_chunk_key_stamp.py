"""The driver's chunk key is the one a computed shard carries: a worker on another node (other library versions)
stamps its own, which would never match the driver's index entry, so its shard could never be reused."""

from __future__ import annotations

import json

import pyarrow as pa

from sweep_helpers import row, tiny_spec
from tasks.shard_layout import SHARD_SCHEMA
from tasks.shards import reuse_chunks, shard_metadata, store_computed
from binpick_core.files import Storage


def test_a_workers_shard_is_stamped_and_reused_under_the_drivers_key(tmp_path):
    spec = tiny_spec(tmp_path)
    chunk = spec.chunks()[0]
    table = pa.table({f.name: pa.array([row(g, "success")[f.name] for g in range(chunk.start, chunk.stop)],
                                       type=f.type) for f in SHARD_SCHEMA}, schema=SHARD_SCHEMA)
    worker = {**shard_metadata(spec, "cellhash", chunk), "chunk_key": "0123456789abcdef",  # its own versions
              "versions": json.dumps({"ompl": "other"})}
    store_computed(Storage(spec.root), spec, chunk, table.replace_schema_metadata(worker))
    more = tiny_spec(tmp_path, ["sweep.planners=[RRTConnect,LBKPIECE1]"])  # another sweep, same output root
    reused, rest = reuse_chunks(more, Storage(more.root), [chunk])
    assert reused == [chunk] and rest == []
    meta = pa.ipc.open_file(f"{more.root}/shards/{chunk.relpath}").read_all().schema.metadata
    assert meta[b"chunk_key"].decode() == spec.chunk_key(chunk) == more.chunk_key(chunk)
    assert json.loads(meta[b"versions"]) == {"ompl": "other"}  # what computed it is still recorded
