"""Where one collision check's time goes, and what a Python motion validator or a coarser resolution would change.

    python benchmarks/bench_check_cost.py [--grasps N] [--seed K] [--resolutions R,R,...]

One process, CPU time throughout (other load on the machine does not count, cache sharing still does).

Sections
  1. split     the states LBKPIECE1 + length really checks on ``--grasps`` bin grasps (recorded), re-checked:
               the exact check on states whose hulls are apart vs touching, and its parts — forward kinematics,
               geometry placements, the broad phase's AABB update, the whole hull pass, the mesh pass.
  2. managers  the hull pass with each of pinocchio's broad-phase managers, and whether it agrees.
  3. python    what the Python side costs per check: OMPL calling a trivial Python isValid, reading a state.
  4. validator the same attempts with a Python motion validator (one call per motion; the states OMPL's
               DiscreteMotionValidator checks, in a Python loop) instead of OMPL's, per planner: CPU per attempt
               and how many paths differ. The bindings call Python validators without OMPL's ``lastValid``
               argument, which LBKPIECE1 uses to keep the valid part of a failed motion.
  5. resolution ``planning.resolution`` values (the thesis's MoveIt setting, fraction 0.01, is 0.154 rad on our
               extent): CPU per attempt, checks, repairs and execution time, with length and clearance.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from binpick_core.planning.planner import PathPlanner, PlanSettings  # noqa: E402
from binpick_core.planning.validators import bisection_order  # noqa: E402
from bench_thesis_bin import checks_made, sample_grasps  # noqa: E402


def cpu_us(f, X):
    t = time.process_time()
    for x in X:
        f(x)
    return (time.process_time() - t) / max(len(X), 1) * 1e6


def attempt(pp, pose, planner, objective, seed):
    """CPU s of one attempt, and its outcome, path length, repaired flag and execution time."""
    t = time.process_time()
    a = pp.plan(pose, planner, objective, seed=seed)
    return time.process_time() - t, (a.outcome, round(float(np.nan_to_num(a.path_length)), 9), a.repaired,
                                     float(np.nan_to_num(a.execution_time)))


def attempts(pp, gs, ids, planner, objective="length"):
    """CPU ms per attempt and the attempts' results."""
    runs = [attempt(pp, gs.pose(int(g)), planner, objective, int(g)) for g in ids]
    return sum(t for t, _ in runs) / len(ids) * 1e3, [r for _, r in runs]


def python_motion_validator(pp):
    """Install a Python validator checking exactly the states OMPL's DiscreteMotionValidator checks."""
    from ompl import base as ob
    ch, nq, space = pp.checker, pp.nq, pp.space

    class PythonLoop(ob.MotionValidator):
        def checkMotion(self, s1, s2, *_):
            a, b = np.asarray(s1[0:nq]), np.asarray(s2[0:nq])
            if ch.in_collision(b):
                return False
            n, d = space.validSegmentCount(s1, s2), b - a
            return not any(ch.in_collision(a + d * (k / n)) for k in bisection_order(n))
    mv = PythonLoop(pp.si)
    pp.si.setMotionValidator(mv)
    pp._keep.append(mv)


def main(argv=None):
    import pinocchio as pin
    from ompl import base as ob
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grasps", type=int, default=30)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--resolutions", default="0.03,0.077,0.154")
    args = ap.parse_args(argv)
    cell, gs, ids = sample_grasps(args.grasps, args.seed)
    pp = PathPlanner(cell, PlanSettings(time_limit=5.0))
    ch = pp.checker

    print(f"# 1. one exact check, on the states LBKPIECE1 + length checks ({args.grasps} bin grasps)")
    seen, exact = [], ch.in_collision
    ch.in_collision = lambda q: (seen.append(np.array(q, float)), exact(q))[1]
    attempts(pp, gs, ids, "LBKPIECE1")
    del ch.in_collision
    Q = np.array(seen[::max(1, len(seen) // 20000)])
    touch = np.array([pin.computeCollisions(ch.model, ch.data, ch._hull_bp, q, True) for q in Q])
    apart, close = Q[~touch], Q[touch]
    hm, hd = cell.hull_model, ch.hull_data
    fk = cpu_us(lambda q: pin.forwardKinematics(ch.model, ch.data, q), apart)
    place = cpu_us(lambda q: pin.updateGeometryPlacements(ch.model, ch.data, hm, hd, q), apart)
    update = cpu_us(lambda q: (pin.updateGeometryPlacements(ch.model, ch.data, hm, hd, q), ch._hull_bp.update(False)),
                    apart)
    hull = cpu_us(lambda q: pin.computeCollisions(ch.model, ch.data, ch._hull_bp, q, True), apart)
    c_apart, c_close = cpu_us(exact, apart), cpu_us(exact, close)
    mesh = cpu_us(lambda q: pin.computeCollisions(ch.model, ch.data, ch._mesh_bp, q, True), close)
    print(f"{len(seen)} states checked, {len(Q)} re-checked; hulls touch in {touch.mean():.1%}")
    print(f"exact check, hulls apart   {c_apart:6.2f} µs = FK {fk:.2f} + placements {place - fk:.2f} + AABB update "
          f"{update - place:.2f} + AABB tests and hull narrow phase {hull - update:.2f} (+ call {c_apart - hull:.2f})")
    print(f"exact check, hulls touch   {c_close:6.2f} µs (of it the mesh pass {mesh:.2f})")
    print(f"average                    {touch.mean() * c_close + (1 - touch.mean()) * c_apart:6.2f} µs")

    print("\n# 2. the hull pass with each broad-phase manager (same states)")
    ref = touch
    for name in sorted(n for n in dir(pin) if n.startswith("BroadPhaseManager_")):
        gd = pin.GeometryData(hm)
        bp = getattr(pin, name)(ch.model, hm, gd)
        got = np.array([pin.computeCollisions(ch.model, ch.data, bp, q, True) for q in Q])
        print(f"{name[len('BroadPhaseManager_'):]:36s} {cpu_us(lambda q: pin.computeCollisions(ch.model, ch.data, bp, q, True), Q):6.2f} µs"
              f"   agrees on {np.mean(got == ref):.2%} of states")

    print("\n# 3. the Python side of a check")
    si = ob.SpaceInformation(pp.space)

    class Trivial(ob.StateValidityChecker):
        def isValid(self, s):
            return True
    v = Trivial(si)
    si.setStateValidityChecker(v)
    si.setStateValidityCheckingResolution(1e-5)
    si.setup()
    a, b = pp._state(cell.lower * 0.99), pp._state(cell.upper * 0.99)
    n = pp.space.validSegmentCount(a, b)
    t = time.process_time()
    si.checkMotion(a, b)
    print(f"OMPL calling a trivial Python isValid: {(time.process_time() - t) / n * 1e6:.2f} µs per state ({n} states)")
    print(f"reading a state (s[0:6]):              {cpu_us(lambda _: a[0:6], range(100000)):.2f} µs")

    print("\n# 4. OMPL's motion validator vs a Python loop over the same states (attempts interleaved)")
    base, py = PathPlanner(cell, PlanSettings(time_limit=5.0)), PathPlanner(cell, PlanSettings(time_limit=5.0))
    python_motion_validator(py)
    for planner in ("RRTConnect", "SBL", "LBKPIECE1"):
        pairs = [(attempt(base, gs.pose(int(g)), planner, "length", int(g)),
                  attempt(py, gs.pose(int(g)), planner, "length", int(g))) for g in ids]
        t0, t1 = (sum(p[i][0] for p in pairs) / len(ids) * 1e3 for i in (0, 1))
        diff = sum(a[1][1] != b[1][1] for a, b in pairs)
        print(f"{planner:10s} OMPL {t0:6.1f} ms/attempt   Python loop {t1:6.1f} ms/attempt   paths that differ: "
              f"{diff} of {sum(a[1][0] == 'success' for a, _ in pairs)}")

    print("\n# 5. planning.resolution (rad): CPU per attempt, checks, repairs, mean execution time of the successes")
    for r in (float(x) for x in args.resolutions.split(",")):
        rp = PathPlanner(cell, PlanSettings(time_limit=5.0, resolution=r))
        for planner in ("RRTConnect", "SBL", "LBKPIECE1"):
            for objective in ("length", "clearance"):
                c0 = checks_made(rp)
                ms, out = attempts(rp, gs, ids, planner, objective)
                ok = [x for x in out if x[0] == "success"]
                outcomes = Counter(x[0] for x in out)
                print(f"{r:5.3f} {planner:10s} {objective:9s} {ms:7.1f} ms  {(checks_made(rp) - c0) / len(ids):6.0f} "
                      f"checks  {sum(x[2] for x in out):2d} repaired  exec {np.mean([x[3] for x in ok]):.3f} s  "
                      + ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items())), flush=True)


if __name__ == "__main__":
    main()
