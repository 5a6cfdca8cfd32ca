"""results.evaluation_stats.rank_agreement / proportion_ci against scipy and hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from results.evaluation_stats import proportion_ci, rank_agreement


def test_spearman_and_concordance_equal_scipys_and_the_pair_count(rng=np.random.default_rng(3)):
    truth = rng.normal(size=200)
    pred = truth + rng.normal(scale=1.0, size=200)
    pred[:20] = np.inf  # unreachable-looking predictions rank last, tied
    r = rank_agreement(pred, truth, n_boot=200, seed=1)
    assert r["spearman"] == pytest.approx(stats.spearmanr(pred, truth)[0])
    # concordance = (concordant + ½ pred-tied) / pairs with distinct truths, counted pair by pair
    c = t = 0.0
    for i in range(200):
        for j in range(i + 1, 200):
            if truth[i] == truth[j]:
                continue
            t += 1
            dp = 0 if pred[i] == pred[j] else np.sign(pred[i] - pred[j])
            c += 1.0 if dp == np.sign(truth[i] - truth[j]) else (0.5 if dp == 0 else 0.0)
    assert r["concordance"] == pytest.approx(c / t)
    lo, hi = r["spearman_ci95"]
    assert lo < r["spearman"] < hi and hi - lo < 0.3
    assert rank_agreement(truth, truth, n_boot=50)["concordance"] == 1.0
    rev = rank_agreement(-truth, truth, n_boot=50)
    assert rev["spearman"] == pytest.approx(-1.0) and rev["concordance"] == 0.0
    assert rank_agreement(np.zeros(50), truth[:50], n_boot=50)["concordance"] == 0.5
    assert math.isnan(rank_agreement([1.0, 2.0], [1.0, 2.0])["spearman"])


def test_wilson_interval_hand_computed():
    lo, hi = proportion_ci(8, 10)  # p = 0.8, n = 10, z = 1.96: 0.4902 .. 0.9433
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    assert proportion_ci(10, 10)[1] == pytest.approx(1.0) and proportion_ci(0, 10)[0] == 0.0
