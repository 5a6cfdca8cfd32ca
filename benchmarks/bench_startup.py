"""Where a `sweep=tiny` rerun's time goes when every chunk is already computed (start-up, reduce, report), the
cell picture's geometry before/after vectorising its face normals and hidden-face test, and the report drawn afresh
vs reusing the figures drawn for the same map (A/B interleaved in one run).

    python benchmarks/bench_startup.py [--cell kinova] [--reps 3] [--report-only]

Part 1 profiles ``python -m sweep cell=<cell> sweep=tiny`` in-process (cProfile) on an output root where the
sweep has been computed once (so 0 chunks are planned): the driver's phases and the report's sections, cumulative
seconds. Part 2 times ``results.cell_figure.scene_faces`` as it was at commit BEFORE (loaded from git) and as it is,
interleaved, and checks both give the same faces and colours. Part 3 builds the report of the rerun's sweep with
``reuse=False`` (every figure drawn, as before results/report_cache.py) and ``reuse=True`` in turn, and checks
both pages are the same but for the line that says when and how fast they were made.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

PHASES = ["sweep/run.py:.*\\(run_sweep\\)", "cell/build.py:.*\\(build_cell\\)", "exact_filter.py:.*\\(prepare\\)",
          "shipment.py:.*\\(collect\\)", "ray_cluster.py:.*\\(init_ray\\)", "reduce.py:.*\\(reduce_sweep\\)",
          "report.py:.*\\(build_report\\)", "ik_seed_study.py:.*\\(ik_seed_study_for_sweep\\)",
          "report.py:.*\\(cell_fig\\)", "view.py:.*\\(report_link\\)", "thesis_ch8.py:.*\\(histograms\\)",
          "figures.py:.*\\(level_heatmaps\\)"]


BEFORE = "c9d4428"  # results/cell_figure.py before its face normals and hidden-face test were vectorised


def module_at(commit: str, path: str, name: str):
    """The module ``path`` as it was at ``commit`` (git show), importable side by side with today's."""
    import subprocess
    import types
    root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
    src = subprocess.run(["git", "-C", root, "show", f"{commit}:{path}"], capture_output=True, text=True,
                         check=True).stdout
    mod = types.ModuleType(name)
    mod.__file__ = os.path.join(root, path)
    exec(compile(src, mod.__file__, "exec"), mod.__dict__)
    return mod


def profile_rerun(cell: str, out: str) -> str:
    """Profile a rerun of sweep=tiny in ``out`` (run once first, not measured); returns the sweep's folder."""
    from sweep.__main__ import main
    args = ["sweep", f"cell={cell}", "sweep=tiny", f"output_root={out}"]
    sys.argv = args
    main()  # the first run plans (not measured)
    sys.argv = args
    prof = cProfile.Profile()
    t = time.perf_counter()
    prof.enable()
    main()
    prof.disable()
    wall = time.perf_counter() - t
    st = pstats.Stats(prof)
    print(f"\n# rerun of `python -m sweep cell={cell} sweep=tiny` with every chunk done: {wall:.1f} s wall")
    import re
    for pat in PHASES:
        rows = [(k, v) for k, v in st.stats.items() if re.search(pat, f"{k[0]}:{k[1]}({k[2]})")]
        cum = sum(v[3] for _, v in rows)
        print(f"  {pat.split(':')[-1].strip('()').replace(chr(92), ''):32s} {cum:8.1f} s")
    (root,) = [os.path.join(out, d) for d in os.listdir(out)
               if not os.path.islink(os.path.join(out, d)) and os.path.isfile(os.path.join(out, d, "map.parquet"))]
    return root


def ab_report(root: str, reps: int) -> None:
    import re

    from results.report import build_report
    pages, times = {}, {"redraw": [], "reuse": []}
    build_report(root)  # the rerun above drew and kept them: warm either way
    for _ in range(reps):
        for name in times:
            t = time.perf_counter()
            path = build_report(root, reuse=name == "reuse")
            times[name].append(time.perf_counter() - t)
            pages[name] = re.sub(r"Report generated .*? in [0-9.]+ s", "", open(path).read())
    print(f"\n# results.report.build_report of that sweep ({root}); {reps} interleaved runs each; redraw = every "
          f"figure drawn (before results/report_cache.py), reuse = the figures kept for this map")
    for name, ts in times.items():
        print(f"  {name:7s} median {np.median(ts):6.2f} s   runs {', '.join(f'{t:.2f}' for t in ts)}")
    print(f"  ratio redraw/reuse {np.median(times['redraw']) / np.median(times['reuse']):.1f}x; "
          f"same page: {pages['redraw'] == pages['reuse']}")


def ab_scene_faces(cell_name: str, reps: int) -> None:
    import results.cell_figure as after
    from binpick_core.cell.build import build_cell
    from binpick_core.cell.schema import CellSpec
    from tasks.config import compose
    before = module_at(BEFORE, "results/cell_figure.py", "cell_figure_before")
    cell = build_cell(CellSpec.from_dict(compose([f"cell={cell_name}"])["cell"]))
    q = cell.scan()
    times, results = {"before": [], "after": []}, {}
    for _ in range(reps):
        for name, mod in (("before", before), ("after", after)):
            t = time.perf_counter()
            results[name] = mod.scene_faces(cell, q)
            times[name].append(time.perf_counter() - t)
    same = all(a[0] == b[0] and len(a[1]) == len(b[1]) and all(np.array_equal(x, y) for x, y in zip(a[1], b[1]))
               and np.allclose(a[2], b[2], rtol=0, atol=1e-12) for a, b in zip(results["before"], results["after"]))
    faces = sum(len(f) for _, f, _ in results["after"])
    print(f"\n# results.cell_figure.scene_faces (the cell picture's geometry) of cell={cell_name}, {faces} faces; "
          f"{reps} interleaved runs each; before = {BEFORE}")
    for name, ts in times.items():
        print(f"  {name:7s} median {np.median(ts):6.2f} s   runs {', '.join(f'{t:.2f}' for t in ts)}")
    print(f"  ratio before/after {np.median(times['before']) / np.median(times['after']):.1f}x; "
          f"same faces and colours: {same}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--cell", default="kinova")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--no-profile", action="store_true")
    ap.add_argument("--report-only", action="store_true", help="part 1 (its profile) and part 3")
    a = ap.parse_args()
    print(f"# {time.strftime('%Y-%m-%d %H:%M')} {os.cpu_count()} CPUs (shared), load {os.getloadavg()[0]:.1f}")
    if not a.no_profile:
        with tempfile.TemporaryDirectory() as d:
            root = profile_rerun(a.cell, d)
            ab_report(root, a.reps)
    if not a.report_only:
        ab_scene_faces(a.cell, a.reps)
