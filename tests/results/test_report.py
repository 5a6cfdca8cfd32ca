"""The thesis figures/tables (results/thesis.py), the IK seed study and the HTML report on two small real sweeps
(local Ray, 2 CPUs): a bin sweep with 2 planners × 2 objectives, and a 2-box region sharing a face (the thesis's
two voxels in miniature) with the IK pseudo-planner and RRTConnect. Every number a figure draws is checked
against the map / attempts it came from."""

import json
import os
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from results import thesis as th
from results import thesis_ch7 as ch7
from results import thesis_ch8 as ch8

pytestmark = pytest.mark.slow  # sweeps, Ray or subprocesses: outside the `-m "not slow"` loop

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
# 2 boxes of 2 x 2 x 2 points sharing the face y = 0 (index_offset puts it in a common grid), 3 spins straight down
MINI = ("{type:boxes,boxes:[{lo:[0.3,-0.4,-0.2],hi:[0.9,0.0,0.0],counts:[2,2,2],index_offset:[0,0,0]},"
        "{lo:[0.3,0.0,-0.2],hi:[0.9,0.4,0.0],counts:[2,2,2],index_offset:[0,1,0]}],"
        "orientations:{tilt_deg:30,tilts:1,spins_deg:[0,120,240]}}")


def _run(overrides):
    from results.reduce import load_attempts
    from tasks.config import load_spec
    from sweep.run import run_sweep
    spec = load_spec(overrides)
    out = run_sweep(spec, progress=False)
    return {"spec": spec, "out": out, "root": spec.root, "map": pq.read_table(out["map"]),
            "attempts": load_attempts(spec.root)}


@pytest.fixture(scope="module")
def bin_sweep(local_ray, tmp_path_factory):
    """1 x 2 bin points x 9 approach directions = 18 test grasps, 2 reps, RRTConnect/LBKPIECE1 x length/statecost."""
    tmp = tmp_path_factory.mktemp("bin_sweep")
    return _run(["sweep=tiny", f"output_root={tmp}", "sweep.planners=[RRTConnect,LBKPIECE1]",
                 "sweep.objectives=[length,statecost]", "sweep.region_overrides.bin.counts=[1,2]",
                 "sweep.region_overrides.bin.orientations.spins_deg=[0]", "sweep.time_limit=0.3"])


@pytest.fixture(scope="module")
def boxes_sweep(local_ray, tmp_path_factory):
    """The thesis scene (no bin/table), region 'mini' = 2 boxes, 16 points (4 shared) x 3 spins, IK + RRTConnect."""
    tmp = tmp_path_factory.mktemp("boxes_sweep")
    return _run(["sweep=tiny", "cell=no_bin", f"output_root={tmp}", f"+regions.mini={MINI}", "sweep.regions=[mini]",
                 "sweep.planners=[IK,RRTConnect]", "sweep.objectives=[length]", "sweep.time_limit=0.3",
                 "sweep.chunk_size=24"])


def cols(t):
    return {k: t[k].to_numpy(zero_copy_only=False) for k in t.column_names}


def sel(c, p=None, o=None, r=None):
    s = np.ones(len(c["planner"]), bool)
    for k, v in (("planner", p), ("objective", o), ("region", r)):
        if v is not None:
            s &= c[k] == v
    return s


# ---- ch. 8 figures -----------------------------------------------------------------------------------
def test_fig_8_1_bar_heights_are_the_map_reachability(bin_sweep, tmp_path):
    m = bin_sweep["map"]
    a = ch8.reachability_bars(m, str(tmp_path / "f81.png"))
    assert os.path.getsize(a.path) > 0
    c = cols(m)
    expected = {g: 100 * c["reachable"][sel(c, *g)].mean() for g in set(zip(c["planner"], c["objective"], c["region"]))}
    assert set(a.data["heights"]) == set(expected) and len(expected) == 4
    for g, h in a.data["heights"].items():
        assert h == pytest.approx(expected[g], abs=1e-9)


def test_best_planner_follows_its_rule(bin_sweep):
    b = th.best_planner(bin_sweep["map"], tol_pp=0.5)
    rows = b.rows
    top = max(r["reachability_pct"] for r in rows)
    chosen = [r for r in rows if r["chosen"]]
    assert len(chosen) == 1 and chosen[0]["reachability_pct"] >= top - 0.5
    tied = [r for r in rows if r["reachability_pct"] >= top - 0.5]
    assert chosen[0]["median_execution_time"] == min(r["median_execution_time"] for r in tied)
    assert (b.data["planner"], b.data["objective"]) == (chosen[0]["planner"], chosen[0]["objective"])
    assert "**chosen**" in b.markdown


def test_fig_8_2_boxes_are_the_map_metric_distributions(bin_sweep, tmp_path):
    m = bin_sweep["map"]
    a = ch8.metric_boxplots(m, str(tmp_path / "f82.png"))
    assert os.path.getsize(a.path) > 0
    c = cols(m)
    assert len(a.data["stats"]) == 4 * 3
    for (p, o, k), s in a.data["stats"].items():
        v = c[k][sel(c, p, o, "bin") & c["reachable"]]
        assert s["n"] == c["reachable"][sel(c, p, o, "bin")].sum()
        assert s["median"] == pytest.approx(np.median(v)) and s["q3"] == pytest.approx(np.percentile(v, 75))


def test_fig_8_4_fit_and_lower_envelope(bin_sweep, tmp_path):
    at = bin_sweep["attempts"]
    a = ch8.exec_vs_length(at, str(tmp_path / "f84.png"))
    assert os.path.getsize(a.path) > 0
    c = cols(at)
    for (p, o), fit in a.data["fits"].items():
        s = sel(c, p, o) & (c["outcome"] == "success")
        L, T = c["path_length"][s], c["execution_time"][s]
        assert fit["n"] == s.sum() > 2
        slope, icpt = np.polyfit(L, T, 1)
        assert fit["slope"] == pytest.approx(slope) and fit["intercept"] == pytest.approx(icpt)
        assert fit["slope"] > 0
        # the lower envelope lies under every path, and every path respects the kinematic bound
        env = np.array(fit["envelope"])
        assert np.all(T >= np.interp(L, env[:, 0], env[:, 1]) - 1e-9)
        assert fit["min_margin"] >= -1e-9
        assert np.all(T >= ch8.min_execution_time(L) - 1e-9)


def test_fig_8_8_histograms(bin_sweep, tmp_path):
    m = bin_sweep["map"]
    a = ch8.histograms(m, str(tmp_path / "f88.png"), "RRTConnect", "length", "bin")
    assert os.path.getsize(a.path) > 0
    c = cols(m)
    n = c["reachable"][sel(c, "RRTConnect", "length", "bin")].sum()
    assert all(a.data["skewness"][k]["n"] == n for k in ("path_length", "planning_time", "execution_time"))


# ---- ch. 7 figures and tables ------------------------------------------------------------------------
def test_fig_7_13_successes_per_repetition(bin_sweep, tmp_path):
    at = bin_sweep["attempts"]
    a = ch7.nondeterminism(at, str(tmp_path / "f713.png"), "LBKPIECE1", "length", "bin")
    assert os.path.getsize(a.path) > 0
    c = cols(at)
    s = sel(c, "LBKPIECE1", "length", "bin")
    counts = [int((s & (c["rep"] == k) & (c["outcome"] == "success")).sum()) for k in (0, 1)]
    assert a.data["counts"] == counts and a.data["attempts_per_rep"] == 18
    assert a.data["mean"] == pytest.approx(np.mean(counts)) and a.data["median"] == pytest.approx(np.median(counts))


def test_fig_7_26_one_vs_all_repetitions(bin_sweep, tmp_path):
    m, at = bin_sweep["map"], bin_sweep["attempts"]
    a = ch7.saturation(at, str(tmp_path / "f726.png"), "RRTConnect", "length", "bin")
    assert os.path.getsize(a.path) > 0
    c, cm = cols(at), cols(m)
    s = sel(c, "RRTConnect", "length", "bin")
    first = s & (c["rep"] == 0)
    assert a.data["avg_first"] == pytest.approx(100 * (c["outcome"][first] == "success").mean())
    assert a.data["avg_all"] == pytest.approx(100 * cm["reachable"][sel(cm, "RRTConnect", "length", "bin")].mean())
    assert a.data["avg_all"] >= a.data["avg_first"]  # OR over more repetitions never loses a grasp


def test_fig_7_21_and_7_20_on_the_boxes(boxes_sweep, tmp_path):
    m = boxes_sweep["map"]
    a = ch7.ik_vs_path(m, str(tmp_path / "f721.png"), "RRTConnect", "length", "mini", iz=1)
    assert os.path.getsize(a.path) > 0
    c = cols(m)
    lv = sel(c, "RRTConnect", "length", "mini") & (c["iz"] == 1)
    assert a.data["path_avg"] == pytest.approx(100 * c["reachable"][lv].mean())
    assert a.data["ik_avg"] == pytest.approx(100 * c["ik_exists"][lv].mean())
    ik = sel(c, "IK", "length", "mini") & (c["iz"] == 1)
    assert a.data["ik_free_avg"] == pytest.approx(100 * c["reachable"][ik].mean())
    assert a.data["path_avg"] <= a.data["ik_free_avg"] + 1e-9 <= a.data["ik_avg"] + 2e-9  # path map is conservative
    lev = ch7.combined_levels(m, str(tmp_path / "levels"), "RRTConnect", "length", "mini")
    assert lev.data["levels"] == 2 and all(os.path.getsize(p) > 0 for p in lev.paths)
    assert os.path.basename(lev.path).startswith("levels_")


def test_table_7_2_left_right_total(boxes_sweep):
    m, at = boxes_sweep["map"], boxes_sweep["attempts"]
    t = ch7.level_table(m, at, "RRTConnect", "length", "mini")
    assert [r["z"] for r in t.rows] == pytest.approx([0.0, -0.2])
    c, ca = cols(m), cols(at)
    for r in t.rows:
        lv = sel(c, "RRTConnect", "length", "mini") & (c["iz"] == r["iz"])
        assert r["grasps"] == lv.sum() == 6 * 3  # 2 x 3 merged points per level (the shared face once)
        assert r["total_pct"] == pytest.approx(100 * c["reachable"][lv].mean())
        for name, box in (("left", 1), ("right", 0)):
            s = sel(ca, "RRTConnect", "length", "mini") & (ca["iz"] == r["iz"]) & (ca["box"] == box)
            ok = {}
            for g, out in zip(ca["grasp_id"][s], ca["outcome"][s]):
                ok[g] = ok.get(g, False) or out == "success"
            assert len(ok) == 4 * 3  # each box: 4 points per level including the shared face
            assert r[f"{name}_pct"] == pytest.approx(100 * np.mean(list(ok.values())))
    assert "| level z [m] | left (box 1) [%] | right (box 0) [%] | total [%] |" in t.markdown
    with pytest.raises(ValueError, match="2 boxes"):
        ch7.level_table(boxes_sweep["map"], boxes_sweep["attempts"], "IK", "length", "nope")


def test_table_7_3_orientations(boxes_sweep):
    m, at = boxes_sweep["map"], boxes_sweep["attempts"]
    a = ch7.orientation_table(m, at, "RRTConnect", "length", "mini")
    c = cols(m)
    iz = a.data["level"]["iz"]
    assert len(a.rows) == 3 and [r["spin_deg"] for r in a.rows] == [0, 120, 240]
    for r in a.rows:
        s = sel(c, "RRTConnect", "length", "mini") & (c["iz"] == iz) & (c["orientation_id"] == r["orientation_id"])
        assert r["total_pct"] == pytest.approx(100 * c["reachable"][s].mean())
        assert "box0_pct" in r and "box1_pct" in r


def test_placement_study_on_the_boxes(boxes_sweep, tmp_path):
    from binpick_core.cell.build import BinSpec
    from binpick_core.reachability.grasps import make_grasp_set
    from binpick_core.reachability.placement import level_averages
    m = boxes_sweep["map"]
    a = ch7.placement_study(m, str(tmp_path / "placement.png"), "RRTConnect", "length", "mini", step=0.02,
                           yaw_step_deg=10)
    assert os.path.getsize(a.path) > 0
    pl = a.data["placement"]
    levels = level_averages(m, "RRTConnect", "length", "mini")
    assert pl["level_z"] == pytest.approx(max(levels, key=lambda r: r["mean"])["z"])  # the thesis's level rule
    assert 0 <= pl["score"] <= 100 and pl["base_distance"] >= 0.3 - 1e-9
    # the whole bin is on the mapped area x 0.3..0.9, y -0.4..0.4
    new = BinSpec.from_dict(a.data["cell_bin"])
    assert np.all(new.corners()[:, 0] >= 0.3 - 1e-9) and np.all(new.corners()[:, 0] <= 0.9 + 1e-9)
    assert np.all(np.abs(new.corners()[:, 1]) <= 0.4 + 1e-9)
    # Eq 8.1–8.3: the transform carries the current (cell's) bin onto the new one
    T = np.array(a.data["transform"]["T"])
    cur = BinSpec()
    np.testing.assert_allclose((T[:3, :3] @ cur.corners().T).T + T[:3, 3], new.corners(), atol=1e-9)
    gs = make_grasp_set(a.data["region_config"])  # usable as regions.<name>
    assert len(gs) == 14 * 20 * 27
    # ... and the command-line overrides compose into a valid sweep over the new bin
    from tasks.config import load_spec
    spec = load_spec(["sweep=tiny", f"output_root={tmp_path}", *a.data["overrides"]])
    assert spec.sweep.regions == ("placed",) and spec.cell_spec().bin.enabled
    np.testing.assert_allclose(spec.cell_spec().bin.corners(), new.corners(), atol=1e-6)
    np.testing.assert_allclose(spec.grasp_set("placed").points.xyz, gs.points.xyz, atol=1e-6)


# ---- Table 7.1 ----------------------------------------------------------------------------------------
def test_ik_seed_study_against_the_map(bin_sweep):
    from results.ik_seed_study import ik_seed_study_for_sweep
    a = ik_seed_study_for_sweep(bin_sweep["root"], "bin", planner="RRTConnect", time_limit=0.3)
    by = {r["method"]: r for r in a.rows}
    assert set(by) == {"scan", "first", "previous", "analytic"}
    c = cols(bin_sweep["map"])
    s = sel(c, "RRTConnect", "length", "bin")
    # all analytic branches = what the sweep recorded per grasp
    assert by["analytic"]["ik_pct"] == pytest.approx(100 * c["ik_exists"][s].mean())
    assert by["analytic"]["ik_free_pct"] == pytest.approx(100 * c["ik_collision_free"][s].mean())
    for k in ("scan", "first", "previous"):  # one numeric solution is one of the analytic branches at best
        assert by[k]["ik_pct"] <= by["analytic"]["ik_pct"] + 1e-9
        assert by[k]["ik_free_pct"] <= by["analytic"]["ik_free_pct"] + 1e-9
        assert by[k]["path_pct"] <= by[k]["ik_free_pct"] + 1e-9
    assert "difference (first − scan)" in a.markdown and "IK + Path" in a.markdown


# ---- the report ---------------------------------------------------------------------------------------
def _report_index(path):
    with open(os.path.join(os.path.dirname(path), "report_assets", "report.json")) as f:
        return json.load(f)


def test_report_of_the_bin_sweep(bin_sweep):
    from results.report import build_report
    path = build_report(bin_sweep["root"])
    assert path == os.path.join(os.path.abspath(bin_sweep["root"]), "report.html")
    page = open(path, encoding="utf-8").read()
    idx = _report_index(path)
    assert idx["failed"] == []
    made = " ".join(idx["made"])
    for fig in ("Fig 8.1", "Fig 8.2", "Fig 8.4", "Fig 8.8", "Fig 7.13", "Fig 7.26", "Fig 7.20", "Fig 7.21",
                "Table 7.3", "Table 7.1", "cell"):
        assert fig in made, fig
    skipped = dict((t, r) for t, r in idx["skipped"])
    assert "2 boxes" in skipped["Table 7.2 (bin)"] and "Placement (bin)" in skipped
    assert page.count("data:image/png;base64,") >= 9 and "<img src=\"report_assets" not in page
    assert bin_sweep["spec"].sweep_id in page and "ompl" in page and "wall time" in page


def test_report_of_the_boxes_sweep_via_the_cli(boxes_sweep, tmp_path):
    out = tmp_path / "r.html"
    r = subprocess.run([sys.executable, "-m", "results.report", boxes_sweep["root"], "--out", str(out), "--no-cell"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip().splitlines()[-1] == str(out)
    idx = _report_index(str(out))
    assert idx["failed"] == []
    made = " ".join(idx["made"])
    for fig in ("Table 7.2", "§7.4", "Fig 7.21", "Table 7.3", "Fig 7.13", "Table 7.1"):
        assert fig in made, fig
    page = out.read_text(encoding="utf-8")
    assert "++cell.bin.center=" in page and "++regions.placed=" in page
    r = subprocess.run([sys.executable, "-m", "results.report", str(tmp_path / "nothing")], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "map.parquet" in r.stderr
    before = sorted(os.listdir(boxes_sweep["root"]))
    r = subprocess.run([sys.executable, "-m", "results.report", boxes_sweep["root"], "--ik-path", "RRTconnect"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    err = [l for l in r.stderr.splitlines() if l.startswith("error:")]
    assert r.returncode == 2 and len(err) == 1 and "--ik-path" in err[0] and "RRTConnect" in err[0], r.stderr
    assert sorted(os.listdir(boxes_sweep["root"])) == before  # nothing written


def _hand_built_sweep(root, length0=1.0):
    """A one-repetition sweep of 9 grasps, RRTConnect and IK, without config.json (no Ray)."""
    from binpick_core.reachability.reduce import build_map
    from results.reduce import load_attempts, write_parquet_atomic
    from sweep_helpers import row, write_shards
    rows = [row(g, "success" if g % 3 else "not_found", length=length0 + g, ptime=0.01 * (g + 1),
                etime=0.5 + 0.3 * g, oid=g % 3, ix=g // 3, iy=0) for g in range(9)]
    write_shards(str(root), {0: rows}, planner="RRTConnect", objective="length", region="R")
    write_shards(str(root), {0: [dict(r, outcome="success") for r in rows]}, planner="IK", objective="length",
                 region="R")
    write_parquet_atomic(build_map(load_attempts(str(root)), {}), str(root / "map.parquet"))


def test_report_skips_what_the_data_cannot_support(tmp_path):
    """A hand-built one-repetition sweep without config.json (no Ray): the report is still written, and says
    which sections it skipped and why."""
    from results.report import build_report
    _hand_built_sweep(tmp_path)
    path = build_report(str(tmp_path), cell_picture=False)
    idx = _report_index(path)
    assert idx["failed"] == []
    skipped = " ".join(f"{t}: {r}" for t, r in idx["skipped"])
    assert "≥ 2 repetitions" in skipped and "2 boxes" in skipped and "Table 7.1" in skipped
    made = " ".join(idx["made"])
    assert "Fig 8.1" in made and "Fig 7.21" in made and "Fig 7.13" not in made


def test_a_rerun_reuses_the_figures_of_the_same_map_and_only_those(tmp_path, monkeypatch):
    """The report of an unchanged map takes its figures from the cache (results/report_cache.py): the same page
    without drawing; a new map, a damaged cached figure or a damaged entry is drawn afresh, never trusted."""
    import re

    from results.report import build_report
    _hand_built_sweep(tmp_path)
    page = lambda p: re.sub(r"Report generated .*? in [0-9.]+ s", "", open(p, encoding="utf-8").read())  # noqa: E731
    first = page(build_report(str(tmp_path), cell_picture=False))
    drawn = []
    real = ch8.reachability_bars
    monkeypatch.setattr(ch8, "reachability_bars", lambda *a, **k: (drawn.append(1), real(*a, **k))[1])
    assert page(build_report(str(tmp_path), cell_picture=False)) == first and drawn == []  # reused
    assert page(build_report(str(tmp_path), cell_picture=False, reuse=False)) == first and len(drawn) == 1
    cache = tmp_path / "report_assets" / ".cache"
    (folder,) = cache.iterdir()
    index = json.loads((folder / "index.json").read_text())
    png = tmp_path / "report_assets" / next(iter(index["Fig 8.1"]["files"]))
    png.write_bytes(png.read_bytes()[:100])  # a damaged figure: drawn again
    assert page(build_report(str(tmp_path), cell_picture=False)) == first and len(drawn) == 2
    (folder / index["Fig 8.1"]["entry"]).write_bytes(os.urandom(64))  # a damaged entry: drawn again
    assert page(build_report(str(tmp_path), cell_picture=False)) == first and len(drawn) == 3
    _hand_built_sweep(tmp_path, length0=2.0)  # another map: another key, the old entries removed
    assert page(build_report(str(tmp_path), cell_picture=False)) != first and len(drawn) == 4
    assert [f.name for f in cache.iterdir()] != [folder.name] and len(list(cache.iterdir())) == 1
