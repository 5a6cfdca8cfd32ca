"""results.validate's truth (``--truth-plans`` K): a pose is reachable if any of K independent plans succeeds;
plans 2..K only where every plan so far failed in planning, never where the goal itself failed."""

from __future__ import annotations

import argparse

import numpy as np

import results.validate as validate
from results.evaluate import derived_seed


def _fake_planner(calls):
    def plan_poses(rmap, raw, T, seeds, workers):  # success iff the seed is even: independent of the pose
        calls.append([int(t[0, 3]) for t in T])
        return {name: [{"outcome": "success" if s % 2 == 0 else "not_found"} for s in ss]
                for name, ss in seeds.items()}
    return plan_poses


def test_any_of_k_plans_replans_only_planning_failures(tmp_path, monkeypatch):
    n = 40
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = np.arange(n)  # the pose's index, for the fake planner's record
    outcomes = ["success", "not_found", "path_invalid", "goal_in_collision", "no_ik"] * (n // 5)
    recs = [{"outcome": o} for o in outcomes]
    calls = []
    monkeypatch.setattr(validate, "plan_poses", _fake_planner(calls))
    args = argparse.Namespace(truth_plans=1, seed=0, workers=1, fresh=False)
    truth, rescued = validate.robust_truth(None, {}, T, recs, args, "k", str(tmp_path))
    assert rescued == 0 and not calls and np.array_equal(truth, [o == "success" for o in outcomes])

    args.truth_plans = 3
    truth, rescued = validate.robust_truth(None, {}, T, recs, args, "k", str(tmp_path))
    failed = [i for i, o in enumerate(outcomes) if o in ("not_found", "path_invalid")]
    assert calls[0] == failed  # round 2: every planning failure, no goal failure, no success
    ok2 = {i for i in failed if derived_seed(0, "held-out", i, "truth", 2) % 2 == 0}
    assert calls[1] == [i for i in failed if i not in ok2]  # round 3: those round 2 did not rescue
    ok3 = {i for i in calls[1] if derived_seed(0, "held-out", i, "truth", 3) % 2 == 0}
    expect = np.array([o == "success" or i in ok2 | ok3 for i, o in enumerate(outcomes)])
    assert np.array_equal(truth, expect) and rescued == len(ok2 | ok3) > 0
    assert not truth[[i for i, o in enumerate(outcomes) if o in ("goal_in_collision", "no_ik")]].any()

    calls.clear()  # the rounds are cached with their poses: a rerun plans nothing
    again = validate.robust_truth(None, {}, T, recs, args, "k", str(tmp_path))
    assert not calls and np.array_equal(again[0], truth)
    recs2 = [{"outcome": "not_found"}] * n  # other first plans: round 2's cache holds other poses, replanned
    validate.robust_truth(None, {}, T, recs2, args, "k", str(tmp_path))
    assert calls[0] == list(range(n))
