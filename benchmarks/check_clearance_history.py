"""Does an attempt's min_clearance depend on what the process planned before (issue 13)? The tests' small tiny
sweep (tests/sweep_helpers.py: SMALL, 54 attempts) is planned chunk by chunk in fresh processes and after other
work, and every attempt's (min_clearance, outcome, path_length, n_checks) is compared bit for bit (floats as
hex) with a fresh process's. Last, the same sweep with the cell's collision matrix minus its constant-distance
pairs (what a matrix of other code in the shared ACM cache looked like).

    python benchmarks/check_clearance_history.py   # output: benchmarks/results/check_clearance_history.txt
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

OTHER_WORK = (["objective=clearance"], ["cell=panda"], ["cell=ur10"],
              ["sweep.planners=[RRTstar]", "sweep.time_limit=1.0"], ["planning.certify=false"], ["seed=7"])


def plan(mode: str) -> dict:
    from sweep_helpers import SMALL, tiny_spec
    from tasks.shards import plan_chunk
    out = tempfile.mkdtemp()
    spec = tiny_spec(out, SMALL)
    chunks = spec.chunks()

    def run(cs):
        res = {}
        for c in cs:
            t = plan_chunk(spec, c)
            for r in t.select(["grasp_id", "min_clearance", "outcome", "path_length", "n_checks"]).to_pylist():
                res[f"{c.rep}/{r['grasp_id']}"] = [float(r["min_clearance"]).hex(), r["outcome"],
                                                   float(r["path_length"]).hex(), r["n_checks"]]
        return res
    if mode == "reverse_after":
        run(chunks)
        return run(chunks[::-1])
    if mode == "other_work_first":
        for extra in OTHER_WORK:
            other = tiny_spec(out, [*extra, "sweep.chunk_size=4"])
            for c in other.chunks()[:3]:
                plan_chunk(other, c)
    if mode in ("even", "odd"):  # what each of two nodes plans
        return run(chunks[mode == "odd"::2])
    return run(chunks)


def in_fresh_process(mode: str, env=None) -> dict:
    r = subprocess.run([sys.executable, __file__, mode], capture_output=True, text=True, cwd=ROOT,
                       env={**os.environ, **(env or {})})
    return json.loads(r.stdout.strip().splitlines()[-1])


def without_constant_pairs() -> dict:
    """The same sweep with a cache holding the cell's matrix minus its constant-distance pairs."""
    from binpick_core.cell.build import build_cell
    from binpick_core.collision.acm import AllowedCollisionMatrix, acm_path
    from sweep_helpers import SMALL, tiny_spec
    cell = build_cell(tiny_spec(tempfile.mkdtemp(), SMALL).cell_spec())
    cache = tempfile.mkdtemp()
    acm_path(cell, cache).write_text(AllowedCollisionMatrix(dict(cell.acm.disabled)).to_srdf())
    return in_fresh_process("fresh", {"BINPICK_CACHE": cache})


def main():
    if len(sys.argv) > 1:
        print(json.dumps(plan(sys.argv[1])))
        return
    ref = in_fresh_process("fresh")
    cases = {"fresh, PYTHONHASHSEED=1": in_fresh_process("fresh", {"PYTHONHASHSEED": "1"}),
             "fresh, PYTHONHASHSEED=2, 1 BLAS/OpenMP thread": in_fresh_process(
                 "fresh", {"PYTHONHASHSEED": "2", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}),
             "all, then again in reverse order (same planner)": in_fresh_process("reverse_after"),
             "after other sweeps, cells, objectives, planners": in_fresh_process("other_work_first"),
             "split as two nodes split it (even / odd chunks)": {**in_fresh_process("even"),
                                                                 **in_fresh_process("odd")},
             "ACM without its constant-distance pairs": without_constant_pairs()}
    lines = [f"{len(ref)} attempts, {sum(v[1] == 'success' for v in ref.values())} successes; compared with a "
             f"fresh process:"]
    for name, got in cases.items():
        diff = [k for k in ref if ref[k] != got[k]]
        only = all(ref[k][1:] == got[k][1:] for k in diff)
        lines.append(f"  {name:50s} {len(diff):2d} differ" +
                     (f" (in min_clearance only: {only})" if diff else ""))
    text = "\n".join(lines) + "\n"
    print(text, end="")
    (ROOT / "benchmarks" / "results" / "check_clearance_history.txt").write_text(text)


if __name__ == "__main__":
    main()
