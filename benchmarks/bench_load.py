"""The same sweep on a quiet and on a saturated machine, under each planning budget: which attempts differ.

    python benchmarks/bench_load.py [--sweeps tiny,default] [--budgets checks,time] [--work /tmp/binpick-load]
                                    [--out benchmarks/results/bench_load.txt]

For each sweep preset and budget, ``python -m sweep sweep=<preset> planning.budget=<budget>`` runs twice from this
checkout, into separate output roots (``--work``; a root that already holds the finished sweep is read back, so delete
``--work`` for fresh runs): once on the machine as it is (its load average is printed), once with a
bounded busy loop (a CPU hog, ``bench_budget.hog``) running on every core beside it. The two runs' shards and maps
are compared with ``benchmarks/equivalence.py``'s column-by-column comparison: every column but the measured times.
Under ``budget: checks`` they must be identical; under ``budget: time`` the number of differing attempts is what a
wall-clock limit costs in reproducibility.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_budget import hog  # noqa: E402
from equivalence import SORT_KEYS, compare_maps, compare_shards, compare_tables, read_shards  # noqa: E402


def sweep(preset: str, budget: str, root: Path, hogs: int) -> tuple[str, float, float]:
    """Run the sweep (a finished one in ``root`` is resumed, i.e. read back); (its folder, its planning wall time
    [s] from run.json, load average at the start)."""
    load = os.getloadavg()[0]
    procs = [mp.Process(target=hog, args=(3600.0,)) for _ in range(hogs)]
    for p in procs:
        p.start()
    try:
        subprocess.run([sys.executable, "-m", "sweep", f"sweep={preset}", f"planning.budget={budget}",
                        f"output_root={root}", "report=false"], cwd=ROOT, check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    finally:
        for p in procs:
            p.terminate()
            p.join()
    folder = root / (root / "LATEST").read_text().strip()
    wall = json.loads((folder / "run.json").read_text())["total_wall_time_s"]
    return str(folder), wall, load


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sweeps", default="tiny,default")
    ap.add_argument("--budgets", default="checks,time")
    ap.add_argument("--work", default="/tmp/binpick-load")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    cores = os.cpu_count() or 2
    lines = [f"# bench_load: {time.strftime('%Y-%m-%d %H:%M')} UTC, {cores} cores; "
             f"`python benchmarks/bench_load.py {' '.join(argv if argv is not None else sys.argv[1:])}`"]
    for preset in args.sweeps.split(","):
        for budget in args.budgets.split(","):
            runs = []
            for label, hogs in (("as found", 0), (f"+{cores} hogs", cores)):
                root = Path(args.work) / f"{preset}-{budget}-{hogs}"
                runs.append((label, *sweep(preset, budget, root, hogs)))
            (la, fa, wa, ga), (lb, fb, wb, gb) = runs
            limit = float(json.loads(pq.read_schema(os.path.join(fa, "map.parquet"))
                                                   .metadata[b"config"])["sweep"]["time_limit"])
            verdict, bound = compare_shards(read_shards(fa), read_shards(fb), limit, (budget, budget))
            maps = [pq.read_table(os.path.join(f, "map.parquet")) for f in (fa, fb)]
            head = (f"{preset} budget={budget}: {la} {wa:.0f} s (load {ga:.1f}) vs {lb} {wb:.0f} s (load {gb:.1f})")
            for text in (head, f"  shards: {verdict}", f"  map: {compare_maps(*maps, bound)}",
                         f"  map, strictly: {compare_tables(*maps, SORT_KEYS)}"):
                print(text, flush=True)
                lines.append(text)
    if args.out:
        with open(args.out, "a") as f:
            f.write("\n".join(lines) + "\n\n")


if __name__ == "__main__":
    main()
