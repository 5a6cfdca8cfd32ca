"""End to end on local Ray (2 CPUs): the tiny sweep's shards and map equal a serial recomputation with the core
library; resume recomputes exactly the damaged shards; bad configs fail before any work."""

import math
import os
import subprocess
import sys

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from sweep_helpers import compose, shard_files, tiny_spec

pytestmark = pytest.mark.slow  # sweeps, Ray or subprocesses: outside the `-m "not slow"` loop

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DETERMINISTIC = ["grasp_id", "reachable", "success_count", "repetitions", "path_length", "execution_time",
                 "waypoints", "phi3", "phi5", "x", "y", "z", "qx", "qy", "qz", "qw"]


@pytest.fixture(scope="module")
def tiny_run(local_ray, tmp_path_factory):
    from sweep.run import run_sweep
    spec = tiny_spec(tmp_path_factory.mktemp("sweep"))
    return spec, run_sweep(spec, progress=False)


def test_tiny_sweep_matches_serial_core_computation(tiny_run):
    from binpick_core.cell.build import build_cell
    from binpick_core.planning.planner import PathPlanner
    from results.reduce import load_attempts
    from tasks.provenance import attempt_seed

    spec, out = tiny_run
    attempts = load_attempts(spec.root, exclude=()).to_pylist()
    assert len(attempts) == sum(len(c) for c in spec.chunks()) == 2 * len(spec.grasp_set("bin"))
    cell = build_cell(spec.cell_spec())
    planner = PathPlanner(cell, spec.plan_settings())
    gs = spec.grasp_set("bin")
    per_grasp = {}
    for a in attempts:
        s = attempt_seed(spec.settings.seed, a["planner"], a["objective"], a["region"], a["rep"], a["grasp_id"])
        assert a["seed"] == s
        ref = planner.plan(gs.pose(a["grasp_id"]), a["planner"], a["objective"], seed=s, start=cell.scan())
        assert a["outcome"] == ref.outcome, a["grasp_id"]
        if ref.outcome == "success":
            assert a["path_length"] == pytest.approx(ref.path_length, abs=1e-12)
            assert a["execution_time"] == pytest.approx(ref.execution_time, abs=1e-12)
            np.testing.assert_allclose(a["goal"], ref.goal, atol=1e-12)
        per_grasp.setdefault(a["grasp_id"], []).append(ref)
    m = {r["grasp_id"]: r for r in pq.read_table(out["map"]).to_pylist()}
    assert set(m) == set(range(len(gs)))
    for g, refs in per_grasp.items():
        ok = [r for r in refs if r.outcome == "success"]
        assert m[g]["reachable"] == bool(ok) and m[g]["success_count"] == len(ok)
        if ok:
            assert m[g]["path_length"] == pytest.approx(np.mean([r.path_length for r in ok]), abs=1e-12)
            assert math.isfinite(m[g]["cost"])
        else:
            assert math.isinf(m[g]["cost"])
    assert 0 < np.mean([r["reachable"] for r in m.values()]) <= 1
    assert out["figures"] and all(os.path.getsize(p) > 0 for p in out["figures"])
    meta = pq.read_schema(out["map"]).metadata
    assert meta[b"sweep_id"].decode() == spec.sweep_id and b"ompl" in meta[b"versions"]


def test_resume_recomputes_only_damaged_shards(tiny_run, local_ray):
    from sweep.run import run_sweep
    spec, out = tiny_run
    before = pq.read_table(out["map"])
    files = shard_files(spec.root)
    os.unlink(files[0])
    with open(files[1], "r+b") as f:
        f.truncate(os.path.getsize(files[1]) // 2)
    again = run_sweep(spec, progress=False)
    redone = sorted(os.path.join(spec.root, "shards", c.relpath) for c in again["computed"])
    assert redone == sorted(files[:2])
    after = pq.read_table(again["map"])
    for c in DETERMINISTIC:  # planning times are measured, so they differ for the recomputed shards
        a, b = after[c].to_numpy(), before[c].to_numpy()
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), c
    untouched = run_sweep(spec, progress=False)
    assert untouched["computed"] == []
    import json
    log = json.load(open(os.path.join(spec.root, "run.json")))
    runs = log["invocations"][-3:]  # the fixture's run, the repair, the no-op
    assert [r["computed_chunks"] for r in runs] == [len(spec.chunks()), 2, 0]
    assert [r["reused_chunks"] for r in runs] == [0, len(spec.chunks()) - 2, len(spec.chunks())]
    assert log["total_wall_time_s"] == pytest.approx(sum(r["wall_time_s"] for r in log["invocations"]), abs=1e-3)
    assert untouched["invocations"] == len(log["invocations"]) and log["wall_time_s"] == runs[-1]["wall_time_s"]


def test_run_log_keeps_the_time_of_a_killed_invocation(tmp_path):
    import json
    import time

    from tasks.run_log import RunLog
    a = RunLog(str(tmp_path), attempts=100, reused=0, t0=time.time() - 5.0)
    a.update(computed_chunks=3, nodes=["n1"])  # after a chunk; then the process is killed
    b = RunLog(str(tmp_path), attempts=100, reused=3, t0=time.time() - 2.0)
    b.update(computed_chunks=7)
    log = json.load(open(tmp_path / "run.json"))
    assert [r["computed_chunks"] for r in log["invocations"]] == [3, 7]
    assert log["invocations"][0]["wall_time_s"] == pytest.approx(5.0, abs=0.5)
    assert log["total_wall_time_s"] == pytest.approx(7.0, abs=1.0) and log["reused_chunks"] == 3
    (tmp_path / "run.json").write_text("{not json")  # a damaged log starts over rather than failing the sweep
    RunLog(str(tmp_path), 100, 10, time.time()).update()
    assert len(json.load(open(tmp_path / "run.json"))["invocations"]) == 1


def test_same_config_same_sweep_id_and_runtime_keys_do_not_matter(tmp_path):
    a = tiny_spec(tmp_path)
    b = tiny_spec(tmp_path / "elsewhere", ["ray.address=auto", "sweep.resume=false"])
    c = tiny_spec(tmp_path, ["seed=1"])
    assert a.sweep_id == b.sweep_id != c.sweep_id


def test_reweighting_re_reduces_without_re_planning(tiny_run, local_ray):
    from sweep.run import run_sweep
    spec, out = tiny_run
    other = tiny_spec(os.path.dirname(spec.root), ["weights.alpha=2", "weights.beta=0"])
    assert other.sweep_id == spec.sweep_id  # the weights only enter the reducer
    again = run_sweep(other, progress=False)
    assert again["computed"] == []
    m = pq.read_table(again["map"]).to_pydict()
    reach = np.asarray(m["reachable"], bool)
    assert reach.any()
    np.testing.assert_allclose(np.asarray(m["cost"])[reach],
                               2 * np.asarray(m["phi3"])[reach] + np.asarray(m["phi5"])[reach], rtol=1e-12)
    assert run_sweep(spec, progress=False)["computed"] == []  # and back: the original weights' map


def test_group_overrides_select_one_axis_value():
    d = compose(["sweep=thesis_bin", "planner=RRTConnect", "objective=clearance"])
    assert d["sweep"]["planners"] == ["RRTConnect"] and d["sweep"]["objectives"] == ["clearance"]
    d = compose(["region=workspace"])
    assert d["sweep"]["regions"] == ["workspace"]


@pytest.mark.parametrize("override,field", [
    ("sweep.planners=[Nope]", "sweep.planners"),
    ("sweep.objectives=[fast]", "sweep.objectives"),
    ("sweep.time_limit=-1", "sweep.time_limit"),
    ("sweep.chunk_size=0", "sweep.chunk_size"),
    ("sweep.regions=[]", "sweep.regions"),
    ("sweep.region_overrides.bin.counts=[0,3]", "regions.bin"),
    ("sweep.repetitions=0", "sweep.repetitions"),
    ("cell.scan_configurations.north=[0,0,0,0,0,9]", "cell.scan_configurations.north"),  # (no + : the cell is complete)
    ("cell.bin.yaw=abc", "cell.bin.yaw"),
    ("sweep.region_overrides.bin.counts=5", "regions.bin.counts"),  # was a TypeError traceback
    ("++sweep.region_overrides.bin.orientations.tilt_deg=x", "regions.bin.orientations.tilt_deg"),
    ("++regions.bin.count=[3,3]", "regions.bin.count"),  # a typo no longer falls back to the default grid
    ("ray.max_in_flight=-1", "ray.max_in_flight"),  # was accepted, then Ray hung in ray.wait([])
    ("ray.max_retries=-1", "ray.max_retries"),
    ("ray.num_cpus=0", "ray.num_cpus"),  # was silently "all cores"
    ("++cell.bin.heigth=0.2", "cell.bin.heigth"),
    ("cell.robot.limits.velocity=fast", "cell.robot.limits.velocity"),  # was a ValueError traceback
    ("planning.repair_check_mm=-1", "planning.repair_check_mm"),  # was silently "off"
    ("planning.simplify=maybe", "planning.simplify"),
])
def test_bad_config_fails_before_any_work(tmp_path, override, field):
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "sweep", "sweep=tiny", f"output_root={out}", override],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode != 0
    err = [l for l in r.stderr.splitlines() if l.startswith("error:")]
    assert len(err) == 1 and field in err[0], r.stderr[-2000:]
    assert not out.exists()  # nothing half-written


def test_unknown_planner_group_is_rejected_by_hydra(tmp_path):
    r = subprocess.run([sys.executable, "-m", "sweep", "planner=Nope", f"output_root={tmp_path}/o"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "planner" in r.stderr and "RRTConnect" in r.stderr


def test_sweep_id_changes_with_the_planning_code(tmp_path, monkeypatch):
    import tasks.spec as spec_mod
    a = tiny_spec(tmp_path)
    monkeypatch.setattr(spec_mod, "code_hash", lambda: "another-version")
    b = tiny_spec(tmp_path)
    assert a.sweep_id != b.sweep_id
    assert spec_mod.SweepSpec.from_record(a.record().to_json()).sweep_id == a.sweep_id  # a recorded config keeps its id
