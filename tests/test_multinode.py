"""A head and one extra node on this machine (ray.cluster_utils.Cluster): chunks run on both nodes."""

import pytest

from sweep_helpers import tiny_spec


@pytest.fixture()
def two_node_cluster():
    import ray
    from ray.cluster_utils import Cluster
    ray.shutdown()
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    ray.init(address=cluster.address)
    yield cluster
    ray.shutdown()
    cluster.shutdown()


def test_chunks_run_on_both_nodes(two_node_cluster, tmp_path):
    import ray

    from results.reduce import load_attempts
    from sweep.run import run_sweep
    spec = tiny_spec(tmp_path, ["sweep.chunk_size=6"])
    out = run_sweep(spec, progress=False)
    alive = {n["NodeID"] for n in ray.nodes() if n["Alive"]}
    assert len(alive) == 2
    assert set(out["nodes"]) == alive  # every node computed chunks
    nodes_in_shards = set(load_attempts(spec.root).column("node").to_pylist())
    assert nodes_in_shards == alive
