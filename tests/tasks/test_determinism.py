"""Under the work budget a shard is a function of the config and the seed: the same chunk planned with a busy loop
on every core beside it is identical in every column but the measured times."""

import pytest

from sweep_helpers import SMALL, assert_same_shard, cpu_hogs, tiny_spec

pytestmark = pytest.mark.slow  # plans three planners' chunks twice


def test_a_chunk_planned_beside_cpu_hogs_is_identical(tmp_path):
    from tasks.shards import plan_chunk
    spec = tiny_spec(tmp_path, [*SMALL, "sweep.planners=[RRTConnect,LBKPIECE1,SBL]", "sweep.repetitions=1"])
    assert spec.plan_settings().budget == "checks"  # the default
    chunks = [c for c in spec.chunks() if c.index in (1, 4)]  # two chunks of each planner, with reachable grasps
    quiet = [plan_chunk(spec, c) for c in chunks]
    with cpu_hogs():
        busy = [plan_chunk(spec, c) for c in chunks]
    assert sum(t["outcome"].to_pylist().count("success") for t in quiet) >= 6
    for a, b in zip(quiet, busy):
        assert_same_shard(a, b)
