"""Where an attempt's CPU goes on the thesis_bin mix, with coal's calls counted per phase.

    python benchmarks/profile_coal_calls.py [--grasps N] [--seed K] [--pairs P:O,...]

In-process, the default PathPlanner (compiled check on, tables filled by ``prepare``), ``--grasps`` thesis bin
grasps per pair, seed = grasp id. Phases (CPU, wrapped): the path certificate, the ``clearance`` objective's
motionCost, coal's finish of flagged states (from the compiled check's functor; inside a certificate it counts
there), IK. Coal calls are counted by a proxy for pinocchio's module in the checker and the certifier: per phase,
distance and collision calls on hulls and meshes (for the mesh pairs of the certificate: clearance pairs, ``env``,
or self pairs), the mesh calls with their CPU (the wrapping adds ~1 µs a call to the phases' shares).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter, defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_thesis_bin import sample_grasps  # noqa: E402
import binpick_core.planning.planner as planning  # noqa: E402
from binpick_core.collision.exact_filter import prepare  # noqa: E402

PAIRS = ",".join(f"{p}:{o}" for p in ("LBKPIECE1", "RRTConnect", "SBL")
                 for o in ("length", "clearance", "work", "statecost"))


class Counted:
    """pinocchio's module with computeDistance/computeCollision counted per (phase, call, model), mesh calls timed."""

    def __init__(self, pin, cell, where):
        self._p, self._where = pin, where
        self._kind = {id(cell.hull_model): "hull", id(cell.mesh_model): "mesh"}
        self.n, self.t = defaultdict(int), defaultdict(float)
        self.env = set()
        self.by_pair = defaultdict(Counter)  # the same keys: calls per collision pair
        for name in ("computeDistance", "computeCollision"):
            setattr(self, name, self._counted(name))

    def _counted(self, name):
        fn = getattr(self._p, name)

        def call(model, *a):
            kind = self._kind.get(id(model), "?")
            if name == "computeDistance" and kind == "mesh":  # which pairs need the exact mesh distance
                kind += "/env" if a[-1] in self.env else "/self"
            key = ("/".join(self._where[1:]) or "other", name, kind)
            self.n[key] += 1
            self.by_pair[key][a[-1]] += 1
            if not kind.startswith("mesh"):  # (a clock read costs ~1 µs: the ~5 µs hull calls go untimed)
                return fn(model, *a)
            c = time.process_time()
            try:
                return fn(model, *a)
            finally:
                self.t[key] += time.process_time() - c
        return call

    def __getattr__(self, name):
        return getattr(self._p, name)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grasps", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--pairs", default=PAIRS)
    args = ap.parse_args(argv)
    cell, gs, ids = sample_grasps(args.grasps, args.seed)
    prepare(cell, 10 ** 9)
    pp = planning.PathPlanner(cell, planning.PlanSettings(time_limit=5.0))
    pp.plan(gs.pose(int(ids[0])), "RRTConnect", "clearance", seed=1)  # warm
    where = ["other"]
    proxy = Counted(pp.checker._pin, cell, where)
    pp.checker._pin = pp.certifier._pin = proxy
    proxy.env = set(pp.checker.clearance_pairs)
    t = defaultdict(float)
    calls = defaultdict(int)

    def wrap(owner, name, phase):
        fn = getattr(owner, name)

        def timed(*a, **k):
            where.append(phase)
            c = time.process_time()
            try:
                return fn(*a, **k)
            finally:
                t[phase] += time.process_time() - c
                calls[phase] += 1
                where.pop()
        setattr(owner, name, timed)
    from binpick_core.planning import objectives
    wrap(pp.certifier, "certify", "certificate")
    wrap(pp.checker, "_finish", "finish")
    wrap(objectives._classes()[0], "motionCost", "motionCost")
    wrap(pp.ik, "solve", "ik")
    wrap(pp.checker, "clearance_along", "clearance_along")
    total, n = 0.0, 0
    for pair in args.pairs.split(","):
        planner, objective = pair.split(":")
        for g in ids:
            c = time.process_time()
            pp.plan(gs.pose(int(g)), planner, objective, seed=int(g))
            total += time.process_time() - c
            n += 1
    print(f"# {n} attempts ({args.grasps} grasps x {len(args.pairs.split(','))} pairs), "
          f"{total / n * 1e3:.1f} CPU ms per attempt")
    print(f"{'phase':16s} {'share':>6s} {'calls/att':>9s}  (clearance_along: in motionCost and the certificate)")
    for k in ("certificate", "motionCost", "finish", "ik", "clearance_along"):
        print(f"{k:16s} {t[k] / total:6.1%} {calls[k] / n:9.1f}")
    print(f"{'phase':28s} {'coal call':18s} {'model':9s} {'per att':>8s} {'µs each':>8s} {'share':>6s}")
    for key in sorted(proxy.n):
        timed = key in proxy.t
        print(f"{key[0]:28s} {key[1]:18s} {key[2]:9s} {proxy.n[key] / n:8.1f} "
              + (f"{proxy.t[key] / proxy.n[key] * 1e6:8.1f} {proxy.t[key] / total:6.1%}" if timed else
                 f"{'-':>8s} {'-':>6s}"))
    names = [f"{cell.geom_links[a]}-{cell.geom_links[b]}" for a, b in pp.checker.pairs]
    print("the pairs most of them are for (calls per attempt):")
    for key in sorted(proxy.n):
        top = proxy.by_pair[key].most_common(3)
        print(f"  {key[0]} {key[1]} {key[2]}: " + ", ".join(f"{names[k]} {c / n:.1f}" for k, c in top))


if __name__ == "__main__":
    main()
