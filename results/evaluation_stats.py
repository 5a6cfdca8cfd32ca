"""The evaluation's statistics: Fig 8.10's first-10 means, the ground truth's paired comparisons (bootstrap over
scenes, paired t, McNemar) and the validation's confusion metrics. Pure functions of the planned records."""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from binpick_core.ranking.ranker import QUADRANTS
from results.evaluation_report import N_FIRST
from tasks.provenance import derived_seed


def cluster_bootstrap(values_a, values_b, clusters, stat, n=10000, seed=0):
    """95% percentile interval of stat(a) − stat(b), resampling clusters (scenes) with replacement."""
    rng = np.random.default_rng(seed)
    a, b, c = np.asarray(values_a, float), np.asarray(values_b, float), np.asarray(clusters)
    ids = np.unique(c)
    members = [np.flatnonzero(c == i) for i in ids]
    diffs = np.empty(n)
    for k in range(n):
        pick = rng.integers(0, len(ids), len(ids))
        idx = np.concatenate([members[i] for i in pick])
        diffs[k] = stat(a[idx]) - stat(b[idx])
    return float(np.percentile(diffs, 2.5)), float(np.percentile(diffs, 97.5))


def paired_t(a, b) -> dict:
    d = np.asarray(a, float) - np.asarray(b, float)
    n = len(d)
    m, s = float(d.mean()), float(d.std(ddof=1)) if n > 1 else 0.0
    half = float(stats.t.ppf(0.975, n - 1) * s / math.sqrt(n)) if n > 1 and s > 0 else 0.0
    p = float(stats.ttest_rel(a, b).pvalue) if n > 1 and s > 0 else float("nan")
    return {"mean_diff": m, "ci95": [m - half, m + half], "p": p, "n": n}


def binary_metrics(pred, truth) -> dict:
    pred, truth = np.asarray(pred, bool), np.asarray(truth, bool)
    tp, fp = int((pred & truth).sum()), int((pred & ~truth).sum())
    fn, tn = int((~pred & truth).sum()), int((~pred & ~truth).sum())
    n = len(pred)
    return {"n": n, "accuracy": (tp + tn) / n if n else float("nan"),
            "precision": tp / (tp + fp) if tp + fp else float("nan"),
            "recall": tp / (tp + fn) if tp + fn else float("nan"),
            "tp": tp, "fp": fp, "fn": fn, "tn": tn, "base_rate": (tp + fn) / n if n else float("nan")}


def rank_agreement(pred, truth, n_boot: int = 1000, seed: int = 0) -> dict:
    """How well ``pred`` orders ``truth``: Spearman ρ and the pairwise concordance (over the pairs whose truths
    differ, the share that ``pred`` orders the same way; a tie in ``pred`` counts one half), each with a 95%
    percentile bootstrap interval over the items (``n_boot`` resamples). +inf in ``pred`` ranks last (tied)."""
    pred, truth = np.asarray(pred, float), np.asarray(truth, float)
    n = len(pred)
    if n < 3:
        return {"n": n, "spearman": float("nan"), "spearman_ci95": [float("nan")] * 2,
                "concordance": float("nan"), "concordance_ci95": [float("nan")] * 2}
    rp, rt = stats.rankdata(pred), stats.rankdata(truth)

    def rho(idx):
        a, b = stats.rankdata(rp[idx]), stats.rankdata(rt[idx])
        a, b = a - a.mean(), b - b.mean()
        den = math.sqrt(float((a * a).sum() * (b * b).sum()))
        return float((a * b).sum() / den) if den > 0 else float("nan")

    def concordance(idx):
        dp = np.sign(rp[idx][:, None] - rp[idx][None, :])
        dt = np.sign(rt[idx][:, None] - rt[idx][None, :])
        pairs = dt != 0
        return float(np.where(dp == dt, 1.0, np.where(dp == 0, 0.5, 0.0))[pairs].mean()) if pairs.any() else float("nan")

    rng = np.random.default_rng(seed)
    boot = [rng.integers(0, n, n) for _ in range(n_boot)]
    out = {"n": n}
    for name, f in (("spearman", rho), ("concordance", concordance)):
        b = np.array([f(i) for i in boot])
        out[name] = f(np.arange(n))
        b = b[np.isfinite(b)]  # resamples without a defined value (all one truth) carry no interval
        out[f"{name}_ci95"] = ([float(np.percentile(b, 2.5)), float(np.percentile(b, 97.5))] if len(b)
                               else [float("nan")] * 2)
    return out


def proportion_ci(k: int, n: int) -> list:
    """95% Wilson interval of a proportion k/n."""
    if n == 0:
        return [float("nan")] * 2
    z, p = 1.959963984540054, k / n
    c, h = (p + z * z / (2 * n)) / (1 + z * z / n), z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return [max(0.0, c - h), min(1.0, c + h)]


def first_grasps_stats(rankings, extra=None) -> dict:
    """Fig 8.10. Per quadrant: mean φ3, φ4, φ5, J over the finite-cost grasps among the first 10, and the ∞ count,
    of the detector's order and the re-ranked order of ``rankings`` (scored by the same ranker); ``extra``:
    {name: rankings of another ranker} add their re-ranked first 10 (scored by that ranker)."""
    out = {}
    for q in QUADRANTS:
        acc = {"detector": [], "reranked": [], **{name: [] for name in (extra or {})}}
        orders = [("reranked", rankings)] + list((extra or {}).items())
        for name, rks in orders:
            for rk in rks:
                qr = rk.quadrant(q)
                s = qr.scores
                idx = np.arange(min(N_FIRST, len(qr)))
                acc[name].append(np.column_stack([s.phi3[idx], s.phi4[idx], s.phi5[idx], s.cost[idx]]))
                if name == "reranked":
                    det = np.argsort(qr.grasps.rank, kind="stable")[:N_FIRST]
                    acc["detector"].append(np.column_stack([s.phi3[det], s.phi4[det], s.phi5[det], s.cost[det]]))
        out[q] = {}
        for name, arrs in acc.items():
            a = np.concatenate(arrs) if arrs else np.zeros((0, 4))
            fin = np.isfinite(a[:, 3])
            out[q][name] = {"phi3": float(np.mean(a[fin, 0])) if fin.any() else float("nan"),
                            "phi4": float(np.mean(a[fin, 1])) if fin.any() else float("nan"),
                            "phi5": float(np.mean(a[fin, 2])) if fin.any() else float("nan"),
                            "cost": float(np.mean(a[fin, 3])) if fin.any() else float("nan"),
                            "n": int(len(a)), "n_inf": int((~fin).sum())}
    return out



def summarize_gt(episodes, max_tries, seed) -> dict:
    rows = []
    for e in episodes:
        att = e["attempts"]
        row = {"scene": e["key"][0], "quadrant": e["key"][1]}
        for name, seq in e["tried"].items():
            t, ok, ex = 0.0, False, 0.0
            for k in seq:
                a = att[str(k)]
                t += a["wall"]
                if a["outcome"] == "success":
                    ex = a["execution_time"] or 0.0
                    ok = True
            row[name] = {"time": t + ex, "planning": t, "execution": ex, "tries": len(seq), "success": ok,
                         "first_try": att[str(seq[0])]["outcome"] == "success" if seq else False}
        rows.append(row)
    det = lambda k: np.array([r["detector"][k] for r in rows], float)  # noqa: E731
    rr = lambda k: np.array([r["reranked"][k] for r in rows], float)  # noqa: E731
    clusters = [r["scene"] for r in rows]
    ft_ci = cluster_bootstrap(rr("first_try"), det("first_try"), clusters, np.mean, seed=derived_seed(seed, "boot1"))
    t_ci = cluster_bootstrap(det("time"), rr("time"), clusters, np.mean, seed=derived_seed(seed, "boot2"))
    n_plans = sum(len(e["attempts"]) for e in episodes)
    disc_rr = int(((rr("first_try") == 1) & (det("first_try") == 0)).sum())
    disc_det = int(((rr("first_try") == 0) & (det("first_try") == 1)).sum())
    mcnemar = float(stats.binomtest(disc_rr, disc_rr + disc_det, 0.5).pvalue) if disc_rr + disc_det else float("nan")
    outcomes = {}
    for e in episodes:
        for a in e["attempts"].values():
            outcomes[a["outcome"]] = outcomes.get(a["outcome"], 0) + 1
    return {"n_episodes": len(rows), "n_scenes": len(set(clusters)), "max_tries": max_tries, "n_plans": n_plans,
            "outcomes": outcomes, "episodes": rows,
            "summary": {"first_try": {"detector": float(det("first_try").mean()), "reranked": float(rr("first_try").mean()),
                                      "diff_ci95": list(ft_ci), "mcnemar_p": mcnemar,
                                      "discordant": {"reranked_only": disc_rr, "detector_only": disc_det}},
                        "time": {"detector_mean": float(det("time").mean()), "reranked_mean": float(rr("time").mean()),
                                 "detector_median": float(np.median(det("time"))),
                                 "reranked_median": float(np.median(rr("time"))),
                                 "diff_ci95_bootstrap": list(t_ci), "paired_t": paired_t(det("time"), rr("time"))},
                        "tries": {"detector": float(det("tries").mean()), "reranked": float(rr("tries").mean())},
                        "parts": {k: {"detector": float(det(k).mean()), "reranked": float(rr(k).mean())}
                                  for k in ("planning", "execution")},
                        "no_success": {"detector": int((det("success") == 0).sum()),
                                       "reranked": int((rr("success") == 0).sum())}}}


def gt_diagnostics(episodes, ranks, rmap) -> dict:
    """Planned success of every ground-truth attempt by what the map says of its matched test grasp
    (success_count of repetitions), and how often the detector's first grasp is unreachable in the map."""
    sc_col = np.asarray(rmap.columns.get("success_count", rmap.reachable.astype(int)), int)
    rep_col = np.asarray(rmap.columns.get("repetitions", np.ones(len(rmap), int)), int)
    by = {}
    first_unreach = []
    for e in episodes:
        s, q = e["key"]
        qr = ranks[s].quadrant(q)
        for k, a in e["attempts"].items():
            row = int(qr.scores.row[int(k)])
            key = f"{sc_col[row]}/{rep_col[row]}"
            n, ok = by.get(key, (0, 0))
            by[key] = (n + 1, ok + (a["outcome"] == "success"))
        first_unreach.append(not qr.scores.reachable[int(np.argmin(qr.grasps.rank))])
    return {"by_map_success_count": {k: {"attempts": n, "planned_success": ok / n} for k, (n, ok) in sorted(by.items())},
            "detector_first_unreachable_in_map": float(np.mean(first_unreach))}
