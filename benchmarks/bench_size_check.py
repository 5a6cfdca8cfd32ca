"""Size before work: how long the driver takes to print a sweep's size (``--dry-run``) and to refuse a sweep too
big to run, and the driver's peak memory while doing so (the issue-23 cases: a 10⁹-point grid grew to 22 GB
before the kernel killed it after 228 s).

Each command is run as ``python -m sweep ...`` in a fresh process; wall and CPU time and the peak RSS come from
the kernel's accounting of the child (``os.wait4``). The machine's load average is printed with them: wall times
on a shared machine are readings of its load as much as of the code. ``--before DIR`` (a checkout of an earlier
commit, e.g. ``git archive <sha> | tar -x -C DIR``) runs every case on it too, interleaved with this checkout, so
both see the same load. Bytecode is written (to a cache of each tree's own, warmed by one run first), as in a
normal install: without it every run compiles the project's sources (~0.3 CPU s).

    python benchmarks/bench_size_check.py [--before DIR] [--reps 3]   # output: benchmarks/results/bench_size_check.txt
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CASES = [
    ("thesis_bin --dry-run", ["sweep=thesis_bin", "--dry-run"]),
    ("10^9-point grid", ["sweep=thesis_bin", "++sweep.region_overrides.bin.counts=[31623,31623]"]),
    ("sweep.repetitions=1e9", ["sweep=thesis_bin", "sweep.repetitions=1000000000"]),
    ("tilts=9999", ["sweep=thesis_bin", "++sweep.region_overrides.bin.orientations.tilts=9999"]),
    ("324 M chunks (memory)", ["sweep=tiny", "sweep.chunk_size=1", "++sweep.region_overrides.bin.counts=[3000,3000]",
                               "sweep.max_attempts=1000000000"]),
]


def measure(args, out, root=ROOT):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env.update(PYTHONPATH=root, PYTHONPYCACHEPREFIX=os.path.join(out, "pyc", root.strip("/").replace("/", "_")))
    p = subprocess.Popen([sys.executable, "-m", "sweep", *args, f"output_root={out}"], cwd=root,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    t0 = time.time()
    _, status, ru = os.wait4(p.pid, 0)
    wall = time.time() - t0
    text = (p.stdout.read() + p.stderr.read()).decode()
    lines = text.splitlines()
    line = next((l for l in lines if l.startswith("error:")), next((l for l in lines if l.startswith("size:")), ""))
    return os.waitstatus_to_exitcode(status), wall, ru.ru_utime + ru.ru_stime, ru.ru_maxrss / 1024, line


def main() -> None:
    import argparse
    ap = argparse.ArgumentParser()
    ap.add_argument("--before", default=None, metavar="DIR", help="an earlier checkout, run interleaved")
    ap.add_argument("--reps", type=int, default=1)
    a = ap.parse_args()
    trees = [("before", os.path.abspath(a.before))] if a.before else []
    trees.append(("after" if a.before else "this", ROOT))
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for _, root in trees:
            measure(CASES[0][1], d, root)  # writes each tree's bytecode
        for name, args in CASES:
            for _ in range(a.reps):
                for tree, root in trees:
                    load = os.getloadavg()[0]
                    code, wall, cpu, rss, line = measure(args, d, root)
                    rows.append(f"| {name} | {tree} | {code} | {wall:.2f} | {cpu:.2f} | {rss:.0f} | {load:.1f} |")
                    print(rows[-1], "\n   ", line[:200], flush=True)
    print("\n| case | code | exit | wall [s] | CPU [s] | peak RSS [MB] | load (1 min) |\n|---|---|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
