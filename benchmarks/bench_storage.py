"""Who writes the shards: the driver (workers return Arrow tables through Ray) or the workers (through the same
``pyarrow.fs`` URI)? Same shards, same local Ray (2 CPUs), local disk and a local S3 server (moto), side by side.

The tasks do no planning: each makes a shard-sized table (12 attempts, with and without kept waypoints) so only
the cost of moving and writing it is measured; compare it with a chunk's planning time (seconds).

    python benchmarks/bench_storage.py          # output: benchmarks/results/bench_storage.txt
"""

from __future__ import annotations

import os
import socket
import sys
import tempfile
import time

import numpy as np
import pyarrow as pa

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from binpick_core.files import Storage  # noqa: E402
from tasks.shard_layout import SHARD_SCHEMA  # noqa: E402
from tasks.spec import Chunk  # noqa: E402

N_CHUNKS = 120
ROWS = 12


def make_table(k: int, waypoints: bool) -> pa.Table:
    rng = np.random.default_rng(k)
    cols = {}
    for f in SHARD_SCHEMA:
        if f.name == "path":
            cols[f.name] = pa.array([rng.random((60, 6)).tolist() if waypoints else None for _ in range(ROWS)], f.type)
        elif f.name == "goal":
            cols[f.name] = pa.array([rng.random(6).tolist() for _ in range(ROWS)], f.type)
        elif pa.types.is_string(f.type):
            cols[f.name] = pa.array(["success"] * ROWS, f.type)
        elif pa.types.is_boolean(f.type):
            cols[f.name] = pa.array([False] * ROWS, f.type)
        elif pa.types.is_integer(f.type):
            cols[f.name] = pa.array(np.arange(k * ROWS, (k + 1) * ROWS), f.type)
        else:
            cols[f.name] = pa.array(rng.random(ROWS), f.type)
    return pa.table(cols, schema=SHARD_SCHEMA)


def chunk(k: int) -> Chunk:
    return Chunk("RRTConnect", "length", "bin", 0, k, k * ROWS, (k + 1) * ROWS)


def run(ray, root: str, waypoints: bool, driver_writes: bool) -> float:
    from tasks.shards import store_shard

    @ray.remote(num_cpus=1)
    def task(k, root, waypoints, write):
        t = make_table(k, waypoints)
        if write:
            store_shard(Storage(root), chunk(k), t)
            return k
        return t

    storage = Storage(root)
    t0 = time.perf_counter()
    pending = [task.remote(k, root, waypoints, not driver_writes) for k in range(N_CHUNKS)]
    order = {r: k for k, r in enumerate(pending)}
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        for r in ready:
            out = ray.get(r)
            if driver_writes:
                store_shard(storage, chunk(order[r]), out)
    return (time.perf_counter() - t0) / N_CHUNKS * 1000


def main() -> None:
    import ray
    from moto.server import ThreadedMotoServer
    import logging
    logging.getLogger("werkzeug").setLevel(logging.ERROR)
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    for k, v in {"AWS_ACCESS_KEY_ID": "x", "AWS_SECRET_ACCESS_KEY": "x", "AWS_DEFAULT_REGION": "us-east-1"}.items():
        os.environ[k] = v
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=port, verbose=False)
    server.start()
    ray.init(address="local", num_cpus=2, include_dashboard=False, configure_logging=False,
             runtime_env={"env_vars": {k: os.environ[k] for k in ("AWS_ACCESS_KEY_ID", "AWS_SECRET_ACCESS_KEY",
                                                                  "AWS_DEFAULT_REGION")}})
    run(ray, tempfile.mkdtemp(), False, True)  # warm the workers
    lines = [f"ms per shard ({N_CHUNKS} shards of {ROWS} attempts, 2 workers; lower is better)",
             f"{'storage':<8} {'waypoints':<10} {'driver writes':>14} {'workers write':>14} {'ratio':>7}"]
    for name in ("local", "s3"):
        for wp in (False, True):
            res = []
            for driver in (True, False):
                root = (tempfile.mkdtemp(prefix="bench_storage_") if name == "local" else
                        f"s3://bench/{'d' if driver else 'w'}{int(wp)}{time.time_ns()}?endpoint_override="
                        f"127.0.0.1:{port}&scheme=http&allow_bucket_creation=true")
                res.append(run(ray, root, wp, driver))
            lines.append(f"{name:<8} {str(wp):<10} {res[0]:>14.1f} {res[1]:>14.1f} {res[0] / res[1]:>7.2f}")
    ray.shutdown()
    server.stop()
    text = "\n".join(lines)
    print(text)
    out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "bench_storage.txt")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as f:
        f.write("$ python benchmarks/bench_storage.py\n" + text + "\n")


if __name__ == "__main__":
    main()
