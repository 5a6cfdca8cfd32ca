"""Hand a sweep to the tools the field already uses.

    python -m results.export ompl-benchmark <sweep root> [--out DIR]   # OMPL benchmark logs + Planner Arena DB
    python -m results.export parquet <sweep root> [--out DIR]          # hive-partitioned Parquet (duckdb, polars)

``ompl-benchmark`` writes one OMPL benchmark log per (region, objective) — an OMPL "experiment" — with one
planner block per planner and one run per attempt (every repetition of every test grasp), then converts the
logs with the ompl wheel's own ``ompl/ompl_benchmark_statistics.py`` into ``benchmark.db``, the SQLite
database Planner Arena (plannerarena.org, or ``ompl_planner_arena`` locally) loads. The run properties are
OMPL's names where our attempt measures the same thing, plus ours (docs/interop.md lists them).

``parquet`` writes ``<out>/attempts/planner=…/objective=…/region=…/rep=…/*.parquet`` (every shard column with
its unit/frame/meaning metadata) and ``<out>/map/planner=…/objective=…/region=…/*.parquet`` (the map).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import time

import numpy as np
import pyarrow as pa
import pyarrow.dataset as pads
import pyarrow.parquet as pq

from binpick_core import BinpickError
from binpick_core.columns import with_field_metadata
from binpick_core.files import Storage, write_text_atomic
from binpick_core.planning.planner import IK_ONLY, OUTCOMES
from binpick_core.typed import to_dict
from results.cli import run_checked
from results.reduce import load_attempts
from tasks.spec import SweepRecord, plain_region

# OMPL's ompl::base::PlannerStatus, in enum order (the log's "status" enum).
OMPL_STATUS = ("Unknown status", "Invalid start", "Invalid goal", "Unrecognized goal type", "Timeout",
               "Approximate solution", "Exact solution", "Crashed", "Abort")
# Our outcome -> the PlannerStatus that means the same (path_invalid: OMPL has no "failed the re-check").
OUTCOME_STATUS = {"success": "Exact solution", "no_ik": "Invalid goal", "goal_in_collision": "Invalid goal",
                  "not_found": "Timeout", "path_invalid": "Unknown status", "error": "Crashed"}

# (OMPL log property, type, attempt column or function of the attempt columns). OMPL's names first.
RUN_PROPERTIES = [
    ("time", "REAL", "planning_time"),  # s, OMPL solve time (0 for the IK pseudo-planner)
    ("solved", "BOOLEAN", lambda c: c["outcome"] == "success"),
    ("status", "ENUM", lambda c: np.array([OMPL_STATUS.index(OUTCOME_STATUS[o]) for o in c["outcome"]])),
    ("solution length", "REAL", "path_length"),  # rad, of the returned (simplified, re-checked) path
    ("simplification time", "REAL", "simplify_time"),
    ("simplified solution length", "REAL", "path_length"),
    ("simplified solution clearance", "REAL", "min_clearance"),
    ("simplified solution segments", "INTEGER", lambda c: np.maximum(np.asarray(c["waypoints"]) - 1, 0)),
    # ours
    ("execution time", "REAL", "execution_time"),
    ("min clearance", "REAL", "min_clearance"),
    ("outcome", "ENUM", lambda c: np.array([OUTCOMES.index(o) for o in c["outcome"]])),
    ("waypoints", "INTEGER", "waypoints"),
    ("ik branches", "INTEGER", "n_branches"),
    ("ik valid branches", "INTEGER", "n_valid_branches"),
    ("repaired", "BOOLEAN", "repaired"),
    ("attempt time", "REAL", "attempt_time"),
    ("grasp id", "INTEGER", "grasp_id"),
    ("repetition", "INTEGER", "rep"),
    ("seed", "INTEGER", "seed"),
]


def ompl_benchmark_script() -> str:
    """The ompl wheel's ``ompl_benchmark_statistics.py`` (the log -> SQLite converter Planner Arena expects)."""
    import ompl
    path = os.path.join(os.path.dirname(ompl.__file__), "ompl_benchmark_statistics.py")
    if not os.path.isfile(path):
        raise BinpickError(f"ompl-benchmark: the ompl wheel has no {path}; install ompl>=2.0.1")
    return path


def sweep_record(root: str) -> SweepRecord:
    """The sweep's record (``config.json``, else the map's ``config`` metadata); one error when it has none."""
    record = SweepRecord.read(root)
    if record is None:
        raise BinpickError(f"root: {root} has no config.json; give a sweep folder (<output_root>/<sweep id>)")
    return record


def check_root(root: str, need=("shards",)) -> None:
    for n in need:
        if not os.path.exists(os.path.join(root, n)):
            raise BinpickError(f"root: {root} has no {n}; give a sweep folder (<output_root>/<sweep id>)")


def _value(v, typ: str) -> str:
    if typ == "BOOLEAN":
        return "1" if bool(v) else "0"
    if typ in ("INTEGER", "ENUM"):
        return str(int(v))
    v = float(v)
    return repr(v) if np.isfinite(v) else "nan"  # the converter stores nan/inf as NULL


def _block(lines: list[str]) -> list[str]:
    return ["<<<|", *lines, "|>>>"]


def write_ompl_logs(root: str, out: str) -> list[str]:
    """One OMPL benchmark log per (region, objective) under ``out``; returns their paths."""
    check_root(root)
    record = sweep_record(root)
    at = load_attempts(root)
    if at.num_rows == 0:
        raise BinpickError(f"ompl-benchmark: {root} has no attempts in its shards")
    c = {k: at[k].to_numpy(zero_copy_only=False) for k in at.column_names}
    # (time_limit and keep_path are sweep.time_limit and store_waypoints: written once, as before)
    planning = {k: v for k, v in to_dict(record.settings.planning).items() if k not in ("time_limit", "keep_path")}
    host = socket.gethostname().split()[0] or "localhost"
    os.makedirs(out, exist_ok=True)
    paths = []
    for region in sorted(set(c["region"])):
        for objective in sorted(set(c["objective"][c["region"] == region])):
            exp = (c["region"] == region) & (c["objective"] == objective)
            planners = sorted(set(c["planner"][exp]))
            runs = {p: int((exp & (c["planner"] == p)).sum()) for p in planners}
            setup = json.dumps({"sweep_id": os.path.basename(os.path.abspath(root)), "region": region,
                                "objective": objective,
                                "regions": plain_region(record.regions[region]) if region in record.regions
                                else None, "planning": planning, "cell": record.cell.name}, default=str)
            lines = [f"OMPL version {_ompl_version()}",
                     f"Experiment {region}_{objective}",
                     "4 experiment properties",
                     f"region VARCHAR(128) = {region}",
                     f"objective VARCHAR(128) = {objective}",
                     f"sweep_id VARCHAR(128) = {os.path.basename(os.path.abspath(root))}",
                     f"repetitions INTEGER = {len(set(c['rep'][exp]))}",
                     f"Running on {host}",
                     f"Starting at {time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime(os.path.getmtime(root)))}",
                     *_block(["binpick path-reachability sweep (one run = one planning attempt to one test grasp "
                              "from the scan configuration)", setup]),
                     f"{record.settings.seed} is the random seed",
                     f"{float(record.settings.sweep.time_limit)} seconds per run",
                     "0 MB per run",
                     *([f"{runs[planners[0]]} runs per planner"] if len(set(runs.values())) == 1 else []),
                     f"{float(np.sum(c['attempt_time'][exp]))} seconds spent to collect the data",
                     "2 enum types",
                     "status|" + "|".join(OMPL_STATUS),
                     "outcome|" + "|".join(OUTCOMES),
                     f"{len(planners)} planners"]
            for p in planners:
                s = exp & (c["planner"] == p)
                order = np.lexsort((c["grasp_id"][s], c["rep"][s]))
                sc = {k: np.asarray(v)[s][order] for k, v in c.items()}
                common = [f"time_limit = {record.settings.sweep.time_limit}", f"objective = {objective}",
                          *(f"{k} = {v}" for k, v in sorted(planning.items()))]
                lines += [p if p == IK_ONLY else f"geometric_{p}", f"{len(common)} common properties", *common,
                          f"{len(RUN_PROPERTIES)} properties for each run",
                          *(f"{name} {typ}" for name, typ, _ in RUN_PROPERTIES),
                          f"{int(s.sum())} runs"]
                cols = [(typ, np.asarray(src(sc) if callable(src) else sc[src])) for _, typ, src in RUN_PROPERTIES]
                for i in range(int(s.sum())):
                    lines.append("".join(f"{_value(v[i], typ)}; " for typ, v in cols))
                lines.append(".")
            path = os.path.join(out, f"{region}_{objective}.log")
            write_text_atomic(path, "\n".join(lines) + "\n")
            paths.append(path)
    return paths


def _ompl_version() -> str:
    from importlib import metadata
    try:
        return metadata.version("ompl")
    except metadata.PackageNotFoundError:
        return "0.0.0"


def ompl_benchmark(root: str, out: str | None = None) -> dict:
    """Logs + ``benchmark.db`` (via the ompl wheel's converter) in ``out`` (default ``<root>/ompl_benchmark``)."""
    out = out or os.path.join(root, "ompl_benchmark")
    logs = write_ompl_logs(root, out)
    db = os.path.join(out, "benchmark.db")
    r = subprocess.run([sys.executable, ompl_benchmark_script(), "-d", db, *logs], capture_output=True, text=True)
    if r.returncode != 0:
        raise BinpickError(f"ompl-benchmark: ompl_benchmark_statistics.py failed: "
                           f"{(r.stderr.strip().splitlines() or ['?'])[-1]}")
    return {"logs": logs, "database": db}


# ---- Parquet ------------------------------------------------------------------------------------------
def export_parquet(root: str, out: str | None = None) -> dict:
    """The sweep's attempts (all shard columns) and map as hive-partitioned Parquet datasets, every column
    carrying its unit/frame/meaning (``binpick_core.columns``)."""
    from results.reduce import read_attempts
    from tasks.shard_layout import PARTITIONING
    check_root(root, ("shards", "map.parquet"))
    out = out or os.path.join(root, "parquet")
    at, _ = read_attempts(root)  # the sweep's own shards only (docs/robustness.md); an incomplete sweep refuses
    at = with_field_metadata(at)
    for d in ("attempts", "map"):  # a re-export replaces the datasets whole (no stale partitions)
        shutil.rmtree(os.path.join(out, d), ignore_errors=True)
    part = pads.partitioning(pa.schema([at.schema.field(k) for k in PARTITIONING.names]), flavor="hive")
    pads.write_dataset(at, os.path.join(out, "attempts"), format="parquet", partitioning=part,
                       existing_data_behavior="delete_matching")
    m = with_field_metadata(pq.read_table(os.path.join(root, "map.parquet")))
    mpart = pads.partitioning(pa.schema([m.schema.field(k) for k in ("planner", "objective", "region")]),
                              flavor="hive")
    pads.write_dataset(m, os.path.join(out, "map"), format="parquet", partitioning=mpart,
                       existing_data_behavior="delete_matching")
    return {"attempts": os.path.join(out, "attempts"), "map": os.path.join(out, "map"),
            "attempt_rows": at.num_rows, "map_rows": m.num_rows}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m results.export", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    p = sub.add_parser("ompl-benchmark", help="OMPL benchmark logs + the Planner Arena SQLite database")
    p.add_argument("root", help="sweep folder (<output_root>/<sweep id>)")
    p.add_argument("--out", default=None, help="folder (default <root>/ompl_benchmark)")
    p = sub.add_parser("parquet", help="hive-partitioned Parquet datasets of the attempts and the map")
    p.add_argument("root", help="sweep folder (<output_root>/<sweep id>)")
    p.add_argument("--out", default=None, help="folder (default <root>/parquet)")
    a = ap.parse_args(argv)

    def run(a):
        from results.reduce import local_sweep
        a.root = local_sweep(a.root)  # an s3:// sweep: its local copy
        if a.what == "ompl-benchmark":
            r = ompl_benchmark(a.root, a.out)
            return [*r["logs"], r["database"]]
        r = export_parquet(a.root, a.out)
        return [r["attempts"], r["map"]]

    paths, code = run_checked(run, a)
    for path in paths or []:
        print(path)
    return code


if __name__ == "__main__":
    sys.exit(main())
