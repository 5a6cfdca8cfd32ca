"""Exports of a tiny real sweep: OMPL benchmark logs through the ompl wheel's own converter into the Planner
Arena database (checked with SQL against the attempts and the map), and the hive-partitioned Parquet dataset
(read back with duckdb and pandas), every column explained by its field metadata."""

import os
import sqlite3
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

import interop_sweeps

pytestmark = pytest.mark.slow  # sweeps, Ray or subprocesses: outside the `-m "not slow"` loop

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture(scope="module")
def bin_sweep(local_ray, tmp_path_factory):
    return interop_sweeps.run(tmp_path_factory, interop_sweeps.BIN)


def cols(t):
    return {k: t[k].to_numpy(zero_copy_only=False) for k in t.column_names}


def test_planner_arena_database_reproduces_the_map(bin_sweep, tmp_path):
    out = tmp_path / "ompl"
    r = subprocess.run([sys.executable, "-m", "results.export", "ompl-benchmark", bin_sweep["root"], "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    printed = r.stdout.split()
    assert printed[-1] == str(out / "benchmark.db") and sorted(printed[:-1]) == sorted(
        str(out / f"bin_{o}.log") for o in ("length", "statecost"))
    db = sqlite3.connect(out / "benchmark.db")
    q = lambda s: db.execute(s).fetchall()  # noqa: E731
    assert sorted(q("SELECT name FROM experiments")) == [("bin_length",), ("bin_statecost",)]
    assert {n for (n,) in q("SELECT name FROM plannerConfigs")} == {"geometric_RRTConnect", "IK"}
    rows = q("""SELECT e.region, e.objective, p.name, COUNT(*), AVG(r.solved), SUM(r.outcome = 0),
                       SUM(r.status = 6)
                FROM runs r JOIN experiments e ON e.id = r.experimentid JOIN plannerConfigs p ON p.id = r.plannerid
                GROUP BY e.id, p.id""")
    assert len(rows) == 4
    a, m = cols(bin_sweep["attempts"]), cols(bin_sweep["map"])
    for region, objective, name, n, solved, n_success, n_exact in rows:
        planner = name.removeprefix("geometric_")
        s = (a["planner"] == planner) & (a["objective"] == objective) & (a["region"] == region)
        sm = (m["planner"] == planner) & (m["objective"] == objective) & (m["region"] == region)
        assert n == s.sum() == m["repetitions"][sm].sum() == 18 * 2  # one run per attempt
        assert solved == pytest.approx((a["outcome"][s] == "success").mean())
        assert solved == pytest.approx(m["success_count"][sm].sum() / m["repetitions"][sm].sum())
        assert n_success == n_exact == (a["outcome"][s] == "success").sum()
    assert 0 < rows[0][4] < 1 or any(0 < r[4] < 1 for r in rows)  # the data is not trivially all/none solved
    # our properties are columns, with the values of the attempts (NULL where the attempt had none)
    (n_null,) = q("""SELECT COUNT(*) FROM runs r JOIN plannerConfigs p ON p.id = r.plannerid
                     WHERE p.name != 'IK' AND r.solved = 1 AND r.execution_time IS NULL""")[0]
    assert n_null == 0
    got = sorted(v for (v,) in q("SELECT execution_time FROM runs WHERE execution_time IS NOT NULL"))
    want = sorted(a["execution_time"][np.isfinite(a["execution_time"])].tolist())
    np.testing.assert_allclose(got, want, rtol=1e-12)
    assert [d for (d,) in q("SELECT description FROM enums WHERE name = 'outcome' ORDER BY value")][0] == "success"
    assert q("SELECT COUNT(*) FROM bestPlannerConfigs")[0][0] == 2  # the converter's views (Planner Arena reads them)


def test_bad_root_is_one_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "results.export", "ompl-benchmark", str(tmp_path)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "shards" in r.stderr


def test_field_metadata_explains_every_column(bin_sweep):
    import pyarrow as pa
    from sweep_helpers import shard_files
    from tasks.shard_layout import SHARD_SCHEMA
    with pa.memory_map(shard_files(bin_sweep["root"])[0]) as src:
        shard = pa.ipc.open_file(src).schema
    for schema in (pq.read_schema(os.path.join(bin_sweep["root"], "map.parquet")), shard, SHARD_SCHEMA):
        for f in schema:
            md = f.metadata or {}
            assert md.get(b"unit") and md.get(b"meaning"), f.name
    ms = pq.read_schema(os.path.join(bin_sweep["root"], "map.parquet"))
    assert ms.field("x").metadata[b"unit"] == b"m" and b"base" in ms.field("x").metadata[b"frame"]
    assert b"(x, y, z, w)" in ms.field("qw").metadata[b"meaning"]
    assert ms.field("planning_time").metadata[b"unit"] == b"s" and b"sweep_id" in ms.metadata  # file metadata kept


def test_parquet_dataset_reads_in_duckdb_and_pandas(bin_sweep, tmp_path):
    import duckdb
    import pandas as pd
    out = tmp_path / "pq"
    r = subprocess.run([sys.executable, "-m", "results.export", "parquet", bin_sweep["root"], "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    a, m = bin_sweep["attempts"], bin_sweep["map"]
    con = duckdb.connect()
    glob = f"{out}/attempts/**/*.parquet"
    got = con.execute(f"""SELECT planner, objective, region, rep, COUNT(*), SUM(CAST(outcome = 'success' AS INT))
                          FROM read_parquet('{glob}', hive_partitioning = true)
                          GROUP BY ALL ORDER BY ALL""").fetchall()
    c = cols(a)
    want = sorted({(p, o, g, int(k)) for p, o, g, k in zip(c["planner"], c["objective"], c["region"], c["rep"])})
    assert [tuple(r[:4]) for r in got] == [(p, o, g, k) for p, o, g, k in want]
    for p, o, g, k, n, ok in got:
        s = (c["planner"] == p) & (c["objective"] == o) & (c["region"] == g) & (c["rep"] == k)
        assert n == s.sum() and ok == (c["outcome"][s] == "success").sum()
    (n_map, n_reach) = con.execute(f"""SELECT COUNT(*), SUM(CAST(reachable AS INT)) FROM
        read_parquet('{out}/map/**/*.parquet', hive_partitioning = true) WHERE planner = 'RRTConnect'""").fetchone()
    cm = cols(m)
    assert n_map == (cm["planner"] == "RRTConnect").sum() and n_reach == cm["reachable"][cm["planner"] == "RRTConnect"].sum()
    df = pd.read_parquet(out / "map")  # pyarrow engine: hive partitions become columns
    assert len(df) == m.num_rows and set(df["planner"].astype(str)) == {"IK", "RRTConnect"}
    assert df["cost"].replace(np.inf, np.nan).count() == np.isfinite(cm["cost"]).sum()
    f = next((out / "map").rglob("*.parquet"))
    assert pq.read_schema(f).field("z").metadata[b"unit"] == b"m"


def test_every_console_script_has_help():
    """Each [project.scripts] entry resolves to a function whose --help exits 0 (python -m sweep: Hydra's)."""
    import importlib
    import tomllib
    scripts = tomllib.load(open(os.path.join(ROOT, "pyproject.toml"), "rb"))["project"]["scripts"]
    assert {"binpick-sweep", "binpick-rank", "binpick-place", "binpick-view", "binpick-report",
            "binpick-export"} <= set(scripts)
    for name, target in scripts.items():
        module, func = target.split(":")
        assert callable(getattr(importlib.import_module(module), func)), name
        cmd = [sys.executable, "-m", module.removesuffix(".__main__"), "--help"]
        r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
        out = r.stdout.lower() + r.stderr.lower()
        assert r.returncode == 0 and ("usage" in out or "powered by hydra" in out), (name, out[-1500:])
        assert not os.path.exists(os.path.join(ROOT, "--help.png")), name
