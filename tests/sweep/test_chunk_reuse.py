"""Reuse the work, not the grid: a sweep reuses every chunk an earlier sweep in the same output root planned with
the same chunk key (cell, planning settings, seed, code, versions, the chunk's planner/objective/region/rep and
grasps); adding a planner plans only the new planner's chunks, and the map of the union equals the map of one
sweep over both planners."""

from __future__ import annotations

import pyarrow.parquet as pq
import pytest

from sweep_helpers import SMALL, assert_same_map, tiny_spec

pytestmark = pytest.mark.slow  # sweeps, Ray or subprocesses: outside the `-m "not slow"` loop

ONE = [*SMALL, "sweep.repetitions=1"]


def _run(root, planners, capsys):
    from sweep.run import run_sweep
    spec = tiny_spec(root, [*ONE, f"sweep.planners=[{','.join(planners)}]"])
    out = run_sweep(spec, progress=False)
    return spec, out, capsys.readouterr().err


def test_adding_a_planner_plans_only_the_new_one(local_ray, tmp_path, capsys):
    a, out_a, _ = _run(tmp_path / "root", ["RRTConnect"], capsys)
    b, out_b, err = _run(tmp_path / "root", ["RRTConnect", "LBKPIECE1"], capsys)
    assert a.sweep_id != b.sweep_id  # another grid, another sweep folder ...
    n = len(a.chunks())
    assert f"{n} chunks reused ({n} from earlier sweeps in this output root), {n} to compute" in err
    assert {c.planner for c in out_b["computed"]} == {"LBKPIECE1"} and len(out_b["computed"]) == n
    # ... and the same map as one sweep over both planners in a fresh output root
    c, out_c, err_c = _run(tmp_path / "fresh", ["RRTConnect", "LBKPIECE1"], capsys)
    assert "0 chunks reused" in err_c and c.sweep_id == b.sweep_id
    assert_same_map(pq.read_table(out_b["map"]), pq.read_table(out_c["map"]))


def test_other_planning_settings_are_other_work(tmp_path):
    spec = tiny_spec(tmp_path, ONE)
    chunk = spec.chunks()[0]
    other = tiny_spec(tmp_path, [*ONE, "planning.resolution=0.02"])
    assert spec.chunk_key(chunk) != other.chunk_key(other.chunks()[0])
    more = tiny_spec(tmp_path, [*ONE, "sweep.planners=[RRTConnect,LBKPIECE1]", "sweep.repetitions=2"])
    assert spec.chunk_key(chunk) == more.chunk_key(more.chunks()[0])  # the grid is not the work
