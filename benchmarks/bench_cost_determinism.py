"""Two independent runs of the tiny sweep (same seed, resume off): is the cost column reproducible per
weights.phi4 mode?

    python benchmarks/bench_cost_determinism.py    # output: benchmarks/results/bench_cost_determinism.txt
"""
import os
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import numpy as np
from scipy.stats import kendalltau
from tasks.config import load_spec
from sweep.run import run_sweep
from results.reduce import read_attempts
from binpick_core.reachability.reduce import build_map
maps = []
tmp = tempfile.mkdtemp(prefix="bench_det_")
lines = []
for i in range(2):
    spec = load_spec(["sweep=tiny", f"output_root={tmp}/run{i}", "report=false", "sweep.resume=false"])
    run_sweep(spec, progress=False)
    att, _ = read_attempts(spec.root)
    maps.append({mode: build_map(att, {"alpha": 1, "beta": 1, "delta": 1, "phi4": mode}) for mode in ("time", "checks")})
for mode in ("time", "checks"):
    a, b = (m[mode]["cost"].to_numpy() for m in maps)
    r = np.isfinite(a) & np.isfinite(b)
    tau = kendalltau(a[r], b[r]).statistic
    same = np.array_equal(a, b)
    best = (int(np.argmin(a)), int(np.argmin(b)))
    lines.append(f"phi4={mode:<6} identical cost column: {same}  Kendall tau {tau:.3f}  best grasp {best[0]} vs {best[1]}  ({r.sum()} reachable)")
text = "\n".join(lines)
print(text)
out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "bench_cost_determinism.txt")
with open(out, "w") as f:
    f.write("$ python benchmarks/bench_cost_determinism.py  (sweep=tiny, 108 grasps x 2 repetitions, twice)\n" + text + "\n")
