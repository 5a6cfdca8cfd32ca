"""The shard layout: the path a chunk maps to is parsed back to the same chunk, stray names are not, and the
layout's paths and version load no pyarrow (a dry run's sake)."""

import subprocess
import sys
from pathlib import Path

import pytest

from tasks.shard_layout import SHARD_DIR, parse_shard_path, partition_path

ROOT = Path(__file__).resolve().parents[2]


def test_a_chunks_path_parses_back_to_the_chunk():
    rel = f"{SHARD_DIR}/{partition_path('RRTConnect', 'clearance', 'bin', 3, 17)}"
    assert rel == "shards/planner=RRTConnect/objective=clearance/region=bin/rep=3/part-00017.arrow"
    assert parse_shard_path(rel) == ("RRTConnect", "clearance", "bin", 3, 17)


@pytest.mark.parametrize("rel", [
    "shards/part-00001.arrow", "map.parquet", "other/planner=a/objective=b/region=c/rep=1/part-00001.arrow",
    "shards/planner=a/objective=b/region=c/rep=x/part-00001.arrow",
    "shards/planner=a/objective=b/region=c/rep=1/part-1.arrow",
    "shards/planner=a/objective=b/region=c/rep=1/part-00001.arrow.tmp",
    "shards/objective=b/planner=a/region=c/rep=1/part-00001.arrow",
    "shards/planner=/objective=b/region=c/rep=1/part-00001.arrow"])
def test_stray_names_are_no_shard(rel):
    assert parse_shard_path(rel) is None


def test_the_layouts_paths_load_no_pyarrow():
    code = ("import sys, tasks.shard_layout as L; L.partition_path('a', 'b', 'c', 0, 1); L.SCHEMA_VERSION; "
            "assert 'pyarrow' not in sys.modules; L.SHARD_SCHEMA; assert 'pyarrow' in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, env={"PYTHONPATH": str(ROOT)})
