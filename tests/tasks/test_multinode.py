"""A head and one extra node on this machine (ray.cluster_utils.Cluster), its processes started in a working
directory other than the driver's, and nothing shared by assumption: the driver writes every shard (a relative
output_root is made absolute on the driver), the cell is the user's own robot whose files are hidden while the
workers plan (they build it from the driver's shipment), chunks run on both nodes, and the map equals a serial
one-process computation of the same sweep — also when one node is slowed by busy loops pinned to its core
(under the work budget a slower node plans the same attempts)."""

import os

import pyarrow.parquet as pq
import pytest

from cell_files import copy_ur5
from sweep_helpers import SMALL, assert_same_map, cpu_hogs, tiny_spec

pytestmark = pytest.mark.slow  # sweeps, Ray or subprocesses: outside the `-m "not slow"` loop


@pytest.fixture()
def two_node_cluster(tmp_path):
    import ray
    from ray.cluster_utils import Cluster
    ray.shutdown()
    here = os.getcwd()
    (tmp_path / "nodes").mkdir()
    os.chdir(tmp_path / "nodes")  # the nodes' processes (raylets, workers) start here
    cache = os.environ.get("BINPICK_CACHE")
    os.environ["BINPICK_CACHE"] = str(tmp_path / "node_cache")  # and have an empty ACM cache
    try:
        cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
        cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
    finally:
        os.chdir(here)
        if cache is None:
            os.environ.pop("BINPICK_CACHE")
        else:
            os.environ["BINPICK_CACHE"] = cache
    ray.init(address=cluster.address)
    yield cluster
    ray.shutdown()
    cluster.shutdown()


def _serial_map_path(root: str, extra) -> str:
    from binpick_core.files import Storage
    from results.reduce import reduce_sweep
    from tasks.shards import plan_chunk, store_shard
    serial = tiny_spec(root, extra)
    storage = Storage(serial.root)
    storage.write_text("config.json", __import__("json").dumps(serial.record().to_json()))
    for c in serial.chunks():
        store_shard(storage, c, plan_chunk(serial, c))
    return reduce_sweep(serial, figures=False)["map"]


def serial_map(tmp_path, extra):
    """The same sweep planned chunk by chunk in one fresh process (no Ray), reduced by the same reducer. (Once its
    min_clearance differed from the nodes': the shared ACM cache held a matrix of other code with other
    constant-distance pairs; the cache is now keyed by the ACM code's version, test_acm.py.)"""
    import multiprocessing as mp
    with mp.get_context("spawn").Pool(1) as pool:
        return pq.read_table(pool.apply(_serial_map_path, (str(tmp_path / "serial"), extra)))


def test_chunks_run_on_both_nodes_and_the_map_equals_the_serial_one(two_node_cluster, tmp_path, monkeypatch):
    import ray

    from results.reduce import load_attempts
    from sweep.run import run_sweep

    @ray.remote(num_cpus=1)
    def cwd():
        return os.getcwd()

    from sweep import run

    (tmp_path / "driver").mkdir()
    monkeypatch.chdir(tmp_path / "driver")
    monkeypatch.setenv("BINPICK_CACHE", str(tmp_path / "driver_cache"))  # (this run's own cell: not the user's cache)
    own = tmp_path / "own_robot"
    extra = [*SMALL, f"cell.robot.urdf={copy_ur5(own)}"]  # absolute and file:// mesh paths into own/
    spec = tiny_spec("out", extra)  # relative: made absolute here, on the driver
    assert spec.root == str(tmp_path / "driver" / "out" / spec.sweep_id)
    assert all(c != os.getcwd() for c in ray.get([cwd.remote() for _ in range(4)]))
    execute = run.execute

    def hidden(*args, **kwargs):  # the driver has built and shipped the cell: its files vanish while nodes plan
        own.rename(tmp_path / "gone")
        try:
            return execute(*args, **kwargs)
        finally:
            (tmp_path / "gone").rename(own)
    monkeypatch.setattr(run, "execute", hidden)
    out = run_sweep(spec, progress=False)
    alive = {n["NodeID"] for n in ray.nodes() if n["Alive"]}
    assert len(alive) == 2
    assert set(out["nodes"]) == alive  # every node computed chunks
    assert set(load_attempts(spec.root).column("node").to_pylist()) == alive
    assert not any(f.endswith(".arrow") for _, _, fs in os.walk(tmp_path / "nodes") for f in fs)
    assert_same_map(pq.read_table(out["map"]), serial_map(tmp_path, extra))
    assert len(list((tmp_path / "node_cache").glob("acm_*.srdf"))) == 1  # the shipped matrix (test_faults)
    cell_hash = spec.cell_spec().content_hash()
    assert (tmp_path / "node_cache" / "cells" / cell_hash / "my_ur5.urdf").is_file()  # built from its copies


def _pin_node(node, cpu: int) -> None:
    """The node's raylet and every process it started so far (and so every worker it starts later) on ``cpu``."""
    import psutil
    raylet = psutil.Process(node.all_processes["raylet"][0].process.pid)
    for p in [raylet, *raylet.children(recursive=True)]:
        p.cpu_affinity([cpu])


def test_a_slowed_node_gives_the_serial_map(two_node_cluster, tmp_path, monkeypatch):
    """The extra node's processes share one core with three busy loops; the head's run on the other."""
    import os as _os

    from results.reduce import load_attempts
    from sweep.run import run_sweep
    if len(_os.sched_getaffinity(0)) < 2:
        pytest.skip("needs two cores")
    head, extra_node = two_node_cluster.list_all_nodes()
    _pin_node(extra_node, 1)
    _pin_node(head, 0)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("BINPICK_CACHE", str(tmp_path / "driver_cache"))
    spec = tiny_spec(str(tmp_path / "out"), SMALL)
    with cpu_hogs(3, cpu=1):
        out = run_sweep(spec, progress=False)
    assert len(set(load_attempts(spec.root).column("node").to_pylist())) == 2  # both nodes planned
    assert_same_map(pq.read_table(out["map"]), serial_map(tmp_path, SMALL))
