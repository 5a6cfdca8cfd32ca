"""The evaluation pipeline end to end on a tiny bin map: Fig 8.10 statistics, ground-truth episodes and the held-out
validation, checked against planning the same poses directly."""

import json

import numpy as np
import pytest

from sweep_helpers import tiny_spec

pytestmark = pytest.mark.slow  # sweeps, Ray or subprocesses: outside the `-m "not slow"` loop


@pytest.fixture(scope="module")
def evaluation(tmp_path_factory, local_ray):
    from results.evaluate import main
    from sweep.run import run_sweep
    tmp = tmp_path_factory.mktemp("eval")
    spec = tiny_spec(tmp)
    run_sweep(spec, progress=False)
    out = tmp / "evaluation"
    code = main(["--map", spec.root, "--scenes", "2", "--gt-scenes", "1", "--validation", "16", "--max-tries", "2",
                 "--workers", "2", "--out", str(out)])
    assert code == 0
    return spec, out, json.loads((out / "results.json").read_text())


def test_outputs_and_fig810(evaluation):
    _, out, res = evaluation
    for name in ("index.html", "summary.md", "fig810_all.png", "ground_truth.png", "validation.png"):
        assert (out / name).is_file()
    assert res["provenance"]["planner"] == "RRTConnect" and res["detections"]["per_scene"] == 400


def test_ground_truth_episodes_stop_at_the_first_success(evaluation):
    _, out, _ = evaluation
    (cache,) = out.glob("cache/gt_*.json")
    episodes = json.loads(cache.read_text())
    assert len(episodes) == 4  # one scene × four quadrants
    for e in episodes:
        for seq in e["tried"].values():
            assert 1 <= len(seq) <= 2
            outcomes = [e["attempts"][str(k)]["outcome"] for k in seq]
            assert "success" not in outcomes[:-1]  # nothing is tried after a success


def test_validation_truth_equals_planning_each_pose_directly(evaluation):
    from binpick_core.cell.build import build_cell
    from binpick_core.planning.planner import PathPlanner
    from results.evaluate import derived_seed, random_bin_poses
    spec, out, res = evaluation
    (cache,) = out.glob("cache/validation_*.json")
    recs = json.loads(cache.read_text())
    assert len(recs) == res["validation"]["n"] == 16
    cell = build_cell(spec.cell_spec())
    planner = PathPlanner(cell, spec.plan_settings())
    from binpick_core.reachability.map import load_map
    b = load_map(spec.root).bin_spec()
    T = random_bin_poses(b, 16, derived_seed(0, "validation"))
    for i in range(0, 16, 3):
        a = planner.plan(T[i], "RRTConnect", "length", seed=derived_seed(0, "validation", i), start=cell.scan(None))
        assert a.outcome == recs[i]["outcome"]
        if a.outcome == "success":
            assert a.path_length == pytest.approx(recs[i]["path_length"], rel=1e-12)
    m = res["validation"]["maps"]
    (v,) = m.values()
    confusion = v["all"]
    assert sum(confusion[k] for k in ("tp", "fp", "fn", "tn")) == 16
    truth = np.array([r["outcome"] == "success" for r in recs])
    assert confusion["tp"] + confusion["fn"] == truth.sum()
