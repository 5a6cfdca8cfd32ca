"""Before/after equivalence: the same artefacts built at two commits, compared column by column.

    python benchmarks/equivalence.py --before <git ref> [--after <git ref>] [--only tiny,default,rerank]
           [--cpus 2] [--work /tmp/binpick-equivalence] [--out benchmarks/results/equivalence.txt]

Each side is a ``git worktree`` of its commit (``--after`` absent: this checkout as it is) run on this machine
with the same seeds: ``python -m sweep sweep=tiny`` and ``python -m sweep sweep=default`` (the embedded default
map, 3780 plans), then ``python -m results.rank`` re-ranks one fixed detector file (synthetic scene 0, made
once by ``binpick_core.detector``) with each side's tiny and default map. Compared: every shard attempt, every
map row and every ranked row, all columns but the timing ones (OMPL's and our wall clocks, the worker's node),
which vary run to run. The sweep id is expected to differ (it hashes the source code); the map's recorded config
is compared without it. One verdict line per artefact; exit code 1 if any differs.

A side of a commit is cached in ``--work/<sha>/`` (its outputs are a function of the commit), so a rerun against
the same ``--before`` computes only the other side.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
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
            ranked = os.path.join(out, f"ranked_{name}.csv")
            if not os.path.isfile(ranked):
                run(["-m", "results.rank", "--map", os.path.join(made[name], "map.parquet"), "--grasps", grasps,
                     "--out", ranked], src, log)
            made[f"rerank_{name}"] = ranked
    return made


def fixed_grasps(path: str) -> str:
    """One detector file for both sides: synthetic scene 0 (``binpick_core.detector``, 400 grasps in the
    thesis bin, with their quadrant and detector rank)."""
    if os.path.isfile(path):
        return path
    sys.path.insert(0, ROOT)
    from binpick_core.detector import detect, make_scene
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
    return [n for n in names if not any(t in n for t in TIMING)]


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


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
        sides.append((label, build_side(src, out, only, args.cpus, grasps)))
    (la, a), (lb, b) = sides
    lines = [f"# equivalence {la} -> {lb}; {time.strftime('%Y-%m-%d %H:%M')} UTC; "
             f"`python benchmarks/equivalence.py {' '.join(argv if argv is not None else sys.argv[1:])}`"]
    for name in ("tiny", "default"):
        if name in a and name in only:
            lines.append(f"{name} shards: {compare_tables(read_shards(a[name]), read_shards(b[name]), SORT_KEYS)}")
            maps = [pq.read_table(os.path.join(side[name], "map.parquet")) for side in (a, b)]
            lines.append(f"{name} map: {compare_tables(*maps, SORT_KEYS)}")
            lines.append(f"{name} map config: {compare_config(a[name], b[name])}")
            lines.append(f"{name} sweep id: {os.path.basename(a[name])} -> {os.path.basename(b[name])} "
                         f"(hashes the source code: expected to change)")
    for name in ("rerank_tiny", "rerank_default"):
        if name in a:
            lines.append(f"{name.replace('_', ' ')}: {compare_csv(a[name], b[name])}")
    text = "\n".join(lines)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return 1 if "DIFFERENT" in text else 0


if __name__ == "__main__":
    sys.exit(main())
