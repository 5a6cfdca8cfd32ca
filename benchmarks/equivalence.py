"""Before/after equivalence: the same artefacts built at two commits, compared column by column.

    python benchmarks/equivalence.py --before <git ref> [--after <git ref>] [--only tiny,default,rerank]
           [--cpus 2] [--work /tmp/binpick-equivalence] [--out benchmarks/results/equivalence.txt]

Each side is a ``git worktree`` of its commit (``--after`` absent: this checkout as it is) run on this machine
with the same seeds: ``python -m sweep sweep=tiny`` and ``python -m sweep sweep=default`` (the embedded default
map, 3780 plans), then ``python -m results.rank`` re-ranks one fixed detector file (synthetic scene 0, made
once by ``binpick_core.ranking.detector``) with each side's tiny and default map. Compared: every shard attempt, every
map row and every ranked row, all columns but the timing ones (OMPL's and our wall clocks, the worker's node),
which vary run to run. The sweep id is expected to differ (it hashes the source code); the map's recorded config
is compared without it.

Under ``planning.budget: checks`` (the default) an attempt's outcome is a function of its seed; only one that the
wall-clock safety net stopped (``wall_capped``) is listed apart. Under ``budget: time`` OMPL stops at a wall-clock
time limit, so an attempt that ran into the limit on either side (``planning_time`` ≥ ``sweep.time_limit``; a
machine shared with other jobs runs slower at times) can end differently run to run without any code change: such
attempts are listed apart (``budget-bound``), and a map differing only in them and
in the log-min-max normalised columns they shift (φ3-φ5, cost) is reported as such. Two checks have no such
noise: the after commit's reducer re-reduces the before commit's shards (``re-reduced``: must equal the before
map) and the after commit's ranker re-ranks with the before commit's maps (``rerank ... same map``).

One verdict line per artefact; exit code 1 if any deterministic difference remains.

A side of a commit is cached in ``--work/<sha>/`` (its outputs are a function of the commit), so a rerun against
the same ``--before`` computes only the other side; ``--work/<sha>/src`` is a registered worktree (``git worktree
remove`` it, or delete ``--work`` and ``git worktree prune``).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shutil
import subprocess
import sys
import time

import pyarrow as pa
import pyarrow.ipc as ipc
import pyarrow.parquet as pq

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TIMING = ("planning_time", "simplify_time", "attempt_time", "node", "wall")  # column name contains one: skipped
SORT_KEYS = ("planner", "objective", "region", "rep", "grasp_id")
# recorded per run, not results: the sweep id (hashes the code), where it was written, the command line
PROVENANCE_KEYS = ("_sweep_id", "_command", "output_root", "_acm_srdf")


def git(*args, cwd=ROOT) -> str:
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True, text=True).stdout.strip()


def side_dir(ref: str | None, work: str) -> tuple[str, str, bool]:
    """(checkout, label, cacheable): a detached worktree of ``ref``, or this checkout for None."""
    if ref is None:
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
        return ROOT, f"{git('rev-parse', '--short', 'HEAD')}{'+dirty' if dirty else ''} (this checkout)", False
    sha = git("rev-parse", ref)
    path = os.path.join(work, sha, "src")
    if not os.path.isdir(path):
        os.makedirs(os.path.dirname(path), exist_ok=True)
        git("worktree", "add", "--detach", path, sha)
    return path, f"{sha[:7]} ({ref})", True


def run(cmd, cwd, log):
    env = dict(os.environ, PYTHONPATH=cwd, BINPICK_DEBUG="1")
    t0 = time.time()
    with open(log, "a") as f:
        f.write(f"$ {' '.join(cmd)}\n")
        f.flush()
        r = subprocess.run(["nice", "-n", "10", sys.executable, *cmd], cwd=cwd, env=env, stdout=f, stderr=f)
    if r.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed in {cwd} (exit {r.returncode}); see {log}")
    return time.time() - t0


def build_side(src: str, out: str, only, cpus: int, grasps: str) -> dict:
    """Build the artefacts of one side into ``out`` (reused when complete)."""
    os.makedirs(out, exist_ok=True)
    log, made = os.path.join(out, "log.txt"), {}
    for name in ("tiny", "default"):
        if name not in only and not ("rerank" in only):
            continue
        root = os.path.join(out, name)
        done = os.path.join(root, "DONE")
        if not os.path.isfile(done):
            secs = run(["-m", "sweep", f"sweep={name}", f"output_root={root}", "report=false",
                        f"ray.num_cpus={cpus}"], src, log)
            sweep_id = open(os.path.join(root, "LATEST")).read().strip()
            with open(done, "w") as f:
                json.dump({"sweep_id": sweep_id, "wall_s": secs}, f)
        made[name] = os.path.join(root, json.load(open(done))["sweep_id"])
    if "rerank" in only:
        for name in ("tiny", "default"):
            made[f"rerank_{name}"] = rerank(made[name], grasps, os.path.join(out, f"ranked_{name}.csv"), src, log)
    return made


def rerank(sweep: str, grasps: str, ranked: str, src: str, log: str) -> str:
    """``results.rank`` of the fixed grasps against a sweep's map, with ``src``'s code (once)."""
    if not os.path.isfile(ranked):
        run(["-m", "results.rank", "--map", os.path.join(sweep, "map.parquet"), "--grasps", grasps, "--out", ranked],
            src, log)
    return ranked


def cross_side(src: str, out: str, before: dict, only, grasps: str) -> dict:
    """The after commit's reducer on the before commit's shards, its ranker on the before commit's maps."""
    os.makedirs(out, exist_ok=True)
    log, made = os.path.join(out, "log.txt"), {}
    for name in ("tiny", "default"):
        if name not in before or name not in only:
            continue
        copy = os.path.join(out, name, os.path.basename(before[name]))
        if not os.path.isfile(os.path.join(copy, "map.parquet")):
            shutil.rmtree(copy, ignore_errors=True)
            shutil.copytree(before[name], copy, ignore=shutil.ignore_patterns("map.parquet", "figures", "*.lock"))
            run(["-m", "results.reduce", copy, "--no-figures"], src, log)
        made[f"rereduced_{name}"] = copy
        if "rerank" in only:
            made[f"rerank_{name}"] = rerank(before[name], grasps, os.path.join(out, f"ranked_{name}_before_map.csv"),
                                            src, log)
    return made


def fixed_grasps(path: str) -> str:
    """One detector file for both sides: synthetic scene 0 (``binpick_core.ranking.detector``, 400 grasps in the
    thesis bin, with their quadrant and detector rank)."""
    if os.path.isfile(path):
        return path
    sys.path.insert(0, ROOT)
    from binpick_core.ranking.detector import detect, make_scene
    rows = []
    g = detect(make_scene(0))
    for i in range(len(g.d)):
        row = {f"{c}{a}": repr(float(arr[i, k])) for c, arr in (("d", g.d), ("v", g.v)) for k, a in enumerate("xyz")}
        rows.append({**row, "quadrant": g.quadrant[i], "rank": int(g.rank[i])})
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader(), w.writerows(rows)
    return path


# ---- comparison --------------------------------------------------------------------------------------------
def _deterministic(names) -> list[str]:
    return [n for n in names if n == "wall_capped" or not any(t in n for t in TIMING)]  # (a flag, not a time)


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


NORMALISED = ("phi3", "phi4", "phi5", "cost")  # log-min-max over the whole map: one changed attempt moves them all


def budget_bound(a: pa.Table, b: pa.Table, time_limit: float, budgets=("time", "time")) -> set:
    """Keys (planner, objective, region, rep, grasp_id) of attempts whose outcome the wall clock may have decided
    on either side: under ``planning.budget: time`` those that reached the time limit, under ``checks`` those the
    wall-clock safety net stopped (``wall_capped``)."""
    out = set()
    for t, budget in zip((a, b), budgets):
        keys = zip(*(t.column(k).to_pylist() for k in SORT_KEYS))
        if budget == "checks":
            out |= {k for k, capped in zip(keys, t.column("wall_capped").to_pylist()) if capped}
        else:
            out |= {k for k, pt in zip(keys, t.column("planning_time").to_pylist()) if pt >= time_limit}
    return out


def recorded_budget(sweep: str) -> str:
    """``planning.budget`` of a sweep's recorded config (sweeps from before it existed ran on the wall clock)."""
    cfg = json.loads(pq.read_schema(os.path.join(sweep, "map.parquet")).metadata[b"config"])
    return (cfg.get("planning") or {}).get("budget", "time")


def compare_shards(a: pa.Table, b: pa.Table, time_limit: float, budgets=("time", "time")) -> tuple[str, set]:
    """The shards' verdict, and the keys of differing attempts that are budget-bound."""
    a, b = (t.sort_by([(k, "ascending") for k in SORT_KEYS]) for t in (a, b))
    verdict = compare_tables(a, b, SORT_KEYS)
    if not verdict.startswith("DIFFERENT in"):
        return verdict, set()
    cols = _deterministic(a.column_names)
    rows_a, rows_b = ([dict(zip(cols, r)) for r in zip(*(t.column(c).to_pylist() for c in cols))] for t in (a, b))
    differing = {tuple(ra[k] for k in SORT_KEYS) for ra, rb in zip(rows_a, rows_b)
                 if any(not _same(ra[c], rb[c]) for c in cols)}
    bound = budget_bound(a, b, time_limit, budgets)
    if differing <= bound:
        shown = ", ".join(f"rep {k[3]} grasp {k[4]}" for k in sorted(differing))
        return (f"IDENTICAL but for {len(differing)} of {a.num_rows} attempts that reached the {time_limit:g} s "
                f"time limit on one side (budget-bound: {shown}); {verdict.removeprefix('DIFFERENT ')}"), differing
    return f"{verdict}; {len(differing - bound)} of them not budget-bound", differing


def compare_maps(a: pa.Table, b: pa.Table, bound: set) -> str:
    verdict = compare_tables(a, b, SORT_KEYS)
    if not bound or not verdict.startswith("DIFFERENT in"):
        return verdict
    a, b = (t.sort_by([(k, "ascending") for k in SORT_KEYS if k in t.column_names]) for t in (a, b))
    keys = [k for k in SORT_KEYS if k != "rep"]
    grasps = {tuple(k[i] for i in (0, 1, 2, 4)) for k in bound}
    cols = [c for c in _deterministic(a.column_names) if c not in NORMALISED]
    other = 0
    for i, g in enumerate(zip(*(a.column(k).to_pylist() for k in keys))):
        if g not in grasps and any(not _same(a.column(c)[i].as_py(), b.column(c)[i].as_py()) for c in cols):
            other += 1
    if other:
        return f"{verdict}; {other} rows outside the budget-bound attempts differ"
    return (f"EXPLAINED: differs only at the budget-bound attempts' grasps and in the normalised columns "
            f"{', '.join(NORMALISED)} their values shift ({verdict.removeprefix('DIFFERENT ')})")


def compare_tables(a: pa.Table, b: pa.Table, keys) -> str:
    cols_a, cols_b = _deterministic(a.column_names), _deterministic(b.column_names)
    if cols_a != cols_b:
        return f"DIFFERENT columns: only before {sorted(set(cols_a) - set(cols_b))}, only after " \
               f"{sorted(set(cols_b) - set(cols_a))}"
    if a.num_rows != b.num_rows:
        return f"DIFFERENT row count {a.num_rows} vs {b.num_rows}"
    keys = [k for k in keys if k in cols_a]
    order = [(k, "ascending") for k in keys]
    a, b = (t.sort_by(order) if order else t for t in (a, b))
    bad = {}
    for c in cols_a:
        va, vb = a.column(c).to_pylist(), b.column(c).to_pylist()
        n = sum(not _same(x, y) for x, y in zip(va, vb))
        if n:
            bad[c] = n
    skipped = sorted(set(a.column_names) - set(cols_a))
    if bad:
        return f"DIFFERENT in {len(bad)} columns (rows differing: {bad})"
    return f"IDENTICAL ({a.num_rows} rows x {len(cols_a)} columns; timing columns skipped: {', '.join(skipped) or '-'})"


def read_shards(root: str) -> pa.Table:
    tables = []
    for d, _dirs, files in sorted(os.walk(os.path.join(root, "shards"))):
        for name in sorted(files):
            if name.endswith(".arrow"):
                t = ipc.open_file(os.path.join(d, name)).read_all()
                parts = dict(p.split("=", 1) for p in os.path.relpath(d, os.path.join(root, "shards")).split(os.sep))
                for k in ("planner", "objective", "region"):
                    t = t.append_column(k, pa.array([parts[k]] * t.num_rows))
                t = t.append_column("rep", pa.array([int(parts["rep"])] * t.num_rows, pa.int32()))
                tables.append(t.replace_schema_metadata(None))
    return pa.concat_tables(tables)


def compare_config(a_root: str, b_root: str) -> str:
    def cfg(root):
        meta = pq.read_schema(os.path.join(root, "map.parquet")).metadata or {}
        c = json.loads(meta.get(b"config", b"{}"))
        return {k: v for k, v in c.items() if k not in PROVENANCE_KEYS}
    a, b = cfg(a_root), cfg(b_root)
    if a == b:
        return "IDENTICAL (the map's recorded config, provenance keys aside)"
    diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
    detail = "; ".join(f"{k}: {json.dumps(a.get(k), sort_keys=True)[:200]} -> "
                       f"{json.dumps(b.get(k), sort_keys=True)[:200]}" for k in diff)
    return f"DIFFERENT keys {diff}: {detail}"


def compare_csv(a: str, b: str) -> str:
    def table(p):
        with open(p) as f:
            rows = list(csv.DictReader(f))
        return pa.table({k: [r[k] for r in rows] for k in rows[0]}) if rows else pa.table({})
    return compare_tables(table(a), table(b), ())  # file order is the ranking: compared as written


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--before", required=True)
    p.add_argument("--after", default=None, help="git ref (default: this checkout as it is)")
    p.add_argument("--only", default="tiny,default,rerank")
    p.add_argument("--cpus", type=int, default=2)
    p.add_argument("--work", default="/tmp/binpick-equivalence")
    p.add_argument("--out", default=None, help="also write the verdicts here")
    args = p.parse_args(argv)
    only = set(args.only.split(","))
    grasps = fixed_grasps(os.path.join(args.work, "grasps_scene0.csv"))
    sides = []
    for ref in (args.before, args.after):
        src, label, cache = side_dir(ref, args.work)
        out = os.path.join(args.work, git("rev-parse", "HEAD", cwd=src), "out") if cache else \
            os.path.join(args.work, f"checkout-{os.getpid()}")
        print(f"building {label} in {out}", file=sys.stderr, flush=True)
        sides.append((label, out, src, build_side(src, out, only, args.cpus, grasps)))
    (la, _, _, a), (lb, out_b, src_b, b) = sides
    cross = cross_side(src_b, os.path.join(out_b, f"cross-{git('rev-parse', args.before)[:12]}"), a, only, grasps)
    lines = [f"# equivalence {la} -> {lb}; {time.strftime('%Y-%m-%d %H:%M')} UTC; "
             f"`python benchmarks/equivalence.py {' '.join(argv if argv is not None else sys.argv[1:])}`"]
    map_verdict = {}
    for name in ("tiny", "default"):
        if name in a and name in only:
            limit = json.loads(pq.read_schema(os.path.join(a[name], "map.parquet")).metadata[b"config"])["sweep"][
                "time_limit"]
            verdict, bound = compare_shards(read_shards(a[name]), read_shards(b[name]), float(limit),
                                            (recorded_budget(a[name]), recorded_budget(b[name])))
            lines.append(f"{name} shards: {verdict}")
            maps = [pq.read_table(os.path.join(side[name], "map.parquet")) for side in (a, b)]
            map_verdict[name] = compare_maps(*maps, bound)
            lines.append(f"{name} map: {map_verdict[name]}")
            re_map = pq.read_table(os.path.join(cross[f"rereduced_{name}"], "map.parquet"))
            lines.append(f"{name} map re-reduced by the after commit from the before shards: "
                         f"{compare_tables(maps[0], re_map, SORT_KEYS)}")
            lines.append(f"{name} map config: {compare_config(a[name], b[name])}")
            lines.append(f"{name} sweep id: {os.path.basename(a[name])} -> {os.path.basename(b[name])} "
                         f"(hashes the source code: expected to change)")
    for name in ("rerank_tiny", "rerank_default"):
        if name in a:
            lines.append(f"{name.replace('_', ' ')}, same (before) map: {compare_csv(a[name], cross[name])}")
            own = compare_csv(a[name], b[name])
            if own.startswith("DIFFERENT") and map_verdict.get(name.split("_")[1], "").startswith("EXPLAINED"):
                own = f"EXPLAINED by its map above ({own.removeprefix('DIFFERENT ')})"
            lines.append(f"{name.replace('_', ' ')}, each side's own map: {own}")
    text = "\n".join(lines)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return 1 if "DIFFERENT" in text else 0


if __name__ == "__main__":
    sys.exit(main())
