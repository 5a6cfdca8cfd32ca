"""The thesis_bin planner × objective mix: this checkout's default vs another commit's, interleaved attempt by attempt.

    python benchmarks/bench_mix.py [--before c09be0c[,<ref>...]] [--grasps N] [--seed K] [--pairs P:O,...]
           [--work /tmp/binpick-equivalence] [--python-checker]

One worker process per side (each ``--before`` ref: a detached worktree of that commit, made as
benchmarks/equivalence.py makes it, with its optional compiled state check built as ``pip install`` builds it;
the last side: this checkout), each with its own code on PYTHONPATH, its default PlanSettings (5 s, the cell's
certificate tables filled by ``prepare``) and its own sample of the thesis bin grasps (checked equal by a hash).
The driver sends the same (pair, grasp, seed = grasp id) to every side, one after the other, the order rotating,
and never runs two at once; each worker measures the CPU of its ``plan`` call (time.process_time: the other load
on the shared machine does not count). ``--python-checker``: a third side,
this checkout with the compiled state check off (the Python checker, still selectable).

Identical = same outcome, waypoints, n_checks, repaired, min_clearance (bit for bit) and path; "≈" counts the
attempts equal in all of them but a min_clearance within 1e-12 m (coal's last bits: the cell's placements were
composed differently in older commits). An attempt that ended by its
budget on either side (``not_found``) is listed apart: before the work budget (``planning.budget: checks``, the
default since 014a424) a solve ran to OMPL's wall clock, so such attempts differ by design, not by the change
measured here; the CPU ratios are over the attempts that ended by themselves.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAIRS = ",".join(f"{p}:{o}" for p in ("LBKPIECE1", "RRTConnect", "SBL")
                 for o in ("length", "clearance", "work", "statecost"))
TAG = "@@bench_mix "  # the worker's protocol lines (anything else it prints is passed over)


# ---- worker (runs with one side's code on PYTHONPATH) ---------------------------------------------------------
def worker(n: int, seed: int, python_checker: bool) -> None:
    import numpy as np
    src = os.environ["PYTHONPATH"].split(os.pathsep)[0]
    sys.path.insert(0, os.path.join(src, "benchmarks"))
    from bench_thesis_bin import sample_grasps  # (each side's own: its cell and grasp set)
    try:  # the wings (binpick_core/collision, planning) or the flat core of older commits
        import binpick_core.planning.planner as planning
        from binpick_core.collision.exact_filter import prepare
    except ImportError:
        import binpick_core.planning as planning
        from binpick_core.exact_filter import prepare
    cell, gs, ids = sample_grasps(n, seed)
    prepare(cell, 10 ** 9)
    if python_checker:
        planning.compiled_check = lambda checker: None
    pp = planning.PathPlanner(cell, planning.PlanSettings(time_limit=5.0, keep_path=True))
    if python_checker:
        assert pp.compiled is None
    pp.plan(gs.pose(int(ids[0])), "RRTConnect", "clearance", seed=1)  # warm: numba loads, first allocations
    poses = hashlib.sha256(np.array([gs.pose(int(g)) for g in ids]).tobytes()).hexdigest()[:16]
    say = sys.stdout.write
    say(TAG + json.dumps({"ids": [int(g) for g in ids], "poses": poses,
                          "compiled": getattr(pp, "compiled", None) is not None}) + "\n")
    sys.stdout.flush()
    for line in sys.stdin:
        pair, g = json.loads(line)
        planner, objective = pair.split(":")
        c = time.process_time()
        a = pp.plan(gs.pose(int(g)), planner, objective, seed=int(g))
        cpu = time.process_time() - c
        mc = float(a.min_clearance)
        rec = [a.outcome, int(a.waypoints), int(a.n_checks), bool(a.repaired), None if mc != mc else mc.hex(),
               None if a.path is None else hashlib.sha256(np.ascontiguousarray(a.path).tobytes()).hexdigest()]
        say(TAG + json.dumps({"cpu": cpu, "rec": rec}) + "\n")
        sys.stdout.flush()


# ---- driver ---------------------------------------------------------------------------------------------
class Side:
    def __init__(self, name, src, args, python_checker=False):
        env = dict(os.environ, PYTHONPATH=src)
        cmd = ["nice", "-n", "5", sys.executable, os.path.abspath(__file__), "--worker", "--grasps",
               str(args.grasps), "--seed", str(args.seed)] + (["--python-checker"] if python_checker else [])
        self.name = name
        self.p = subprocess.Popen(cmd, cwd=src, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=subprocess.DEVNULL, text=True)
        self.hello = self._read()

    def _read(self):
        for line in self.p.stdout:
            if line.startswith(TAG):
                return json.loads(line[len(TAG):])
        raise SystemExit(f"error: worker {self.name}: ended without answering (exit {self.p.wait()})")

    def plan(self, pair, g):
        self.p.stdin.write(json.dumps([pair, g]) + "\n")
        self.p.stdin.flush()
        return self._read()

    def close(self):
        self.p.stdin.close()
        self.p.wait()


def build_compiled_check(src: str) -> None:
    """Build a side's optional compiled state check in its checkout, as ``pip install`` does (its default): a
    side without it would be measured with the Python checker. Commits before the extension have none."""
    ext = os.path.join(src, "binpick_core", "collision", "_ompl_state_check.cpp")
    if os.path.isfile(ext) and not any(f.startswith("_ompl_state_check.") and f.endswith(".so")
                                       for f in os.listdir(os.path.dirname(ext))):
        subprocess.run([sys.executable, "setup.py", "build_ext", "--inplace"], cwd=src, check=True,
                       env=dict(os.environ, PYTHONPATH=src), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def same(a, b, tol=1e-12) -> bool:
    """Equal records but for a min_clearance within ``tol`` m."""
    if a[4] is None or b[4] is None:
        return a == b
    return a[:4] == b[:4] and a[5] == b[5] and abs(float.fromhex(a[4]) - float.fromhex(b[4])) <= tol


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--before", default="c09be0c", help="the commits to compare with (git refs, comma-separated)")
    ap.add_argument("--grasps", type=int, default=90, help="thesis bin grasps per pair")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--pairs", default=PAIRS)
    ap.add_argument("--work", default="/tmp/binpick-equivalence")
    ap.add_argument("--python-checker", action="store_true")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        return worker(args.grasps, args.seed, args.python_checker)
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    from equivalence import git, side_dir
    head = git("rev-parse", "--short", "HEAD") + ("+dirty" if git("status", "--porcelain", "--untracked-files=no")
                                                  else "")
    srcs, labels = {}, {}
    for ref in args.before.split(","):
        srcs[ref], labels[ref], _ = side_dir(ref, args.work)
        build_compiled_check(srcs[ref])
    befores = list(srcs)
    srcs["after"] = ROOT
    if args.python_checker:
        srcs["python"] = ROOT
    names = list(srcs)
    others = [n for n in names if n != "after"]
    c0 = time.process_time()
    sides = {n: Side(n, srcs[n], args, python_checker=(n == "python")) for n in names}
    hello = sides["after"].hello
    for s in sides.values():
        assert s.hello["ids"] == hello["ids"] and s.hello["poses"] == hello["poses"], f"{s.name}: other grasps"
    assert sides["after"].hello["compiled"], "the after side runs without the compiled check"
    ids, pairs = hello["ids"], args.pairs.split(",")
    print(f"# {time.strftime('%Y-%m-%d')} python benchmarks/bench_mix.py --before {args.before} --grasps "
          f"{args.grasps} --seed {args.seed}{' --python-checker' if args.python_checker else ''}")
    on = {n: "on" if sides[n].hello.get("compiled") else "off" for n in names}
    print("# sides: " + "; ".join(f"{r}: {labels[r]}, compiled check {on[r]}" for r in befores) + f"; after: {head} "
          f"(this checkout, compiled check on)"
          + ("; python: this checkout, the Python checker" if args.python_checker else ""))
    print(f"# per attempt: {len(ids)} thesis bin grasps per pair, seed = grasp id, 5 s; CPU ms per attempt (worker "
          f"process time) over the attempts that ended by themselves; sides interleaved attempt by attempt, the "
          f"order rotating; per side: ms, its ratio to after, identical / ≈ attempts")
    print(f"{'pair':22s} {'after':>7s}  " + "  ".join(f"{n:>24s}" for n in others) + "  (planned, budget-ended)")
    tot = {n: 0.0 for n in names}
    n_all = n_bound = 0
    n_same, n_near = dict.fromkeys(others, 0), dict.fromkeys(others, 0)
    lines = []
    for pair in pairs:
        t = {n: 0.0 for n in names}
        sm, nr = dict.fromkeys(others, 0), dict.fromkeys(others, 0)
        planned = bound = 0
        for i, g in enumerate(ids):
            k = i % len(names)
            order = names[k:] + names[:k]
            res = {n: sides[n].plan(pair, g) for n in order}
            recs = {n: res[n]["rec"] for n in names}
            if any(r[0] == "not_found" for r in recs.values()):
                bound += 1
                lines.append(f"  budget-ended: {pair} grasp {g}: " + ", ".join(
                    f"{n} {recs[n][0]} ({recs[n][2]} checks, {res[n]['cpu']:.2f} CPU s)" for n in names))
                continue
            for n in names:
                t[n] += res[n]["cpu"]
            planned += recs["after"][0] not in ("no_ik", "goal_in_collision")
            for n in others:
                sm[n] += recs[n] == recs["after"]
                nr[n] += same(recs[n], recs["after"])
                if not same(recs[n], recs["after"]):
                    lines.append(f"  differs: {pair} grasp {g}: {n} {recs[n]}, after {recs['after']}")
        m = len(ids) - bound
        for n in names:
            tot[n] += t[n]
        for n in others:
            n_same[n] += sm[n]
            n_near[n] += nr[n]
        n_all, n_bound = n_all + m, n_bound + bound
        cols = "  ".join(f"{t[n] / m * 1e3:7.1f} {t[n] / t['after']:5.2f}x {sm[n]:3d}/{nr[n]:3d}" + " " * 4
                         for n in others)
        print(f"{pair:22s} {t['after'] / m * 1e3:7.1f}  {cols}  ({planned}, {bound})", flush=True)
    cols = "  ".join(f"{tot[n] / n_all * 1e3:7.1f} {tot[n] / tot['after']:5.2f}x {n_same[n]:4d}/{n_near[n]:4d}  "
                     for n in others)
    print(f"{'mix (all pairs)':22s} {tot['after'] / n_all * 1e3:7.1f}  {cols}  of {n_all} attempts "
          f"({n_bound} budget-ended apart)")
    for line in lines:
        print(line)
    for s in sides.values():
        s.close()
    print(f"(sides' CPU: " + ", ".join(f"{n} {tot[n]:.0f} s" for n in names) + ")")


if __name__ == "__main__":
    main()
