"""Core performance benchmark: collision checker, RRTConnect plans, throughput vs a thesis-faithful baseline, IK.

    python benchmarks/bench_core.py [--grasps N] [--time-limit S] [--seed K] [--cache-dir DIR] [--profile]

Everything is measured in one run, single process (one core), on the default cell and the default bin grasp set
(14×20 points × 27 orientations = 7560 grasps), of which ``--grasps`` are sampled with a fixed seed.

Sections
  1. checker   µs/config of ``in_collision`` (hull-first, exact) and ``mesh_in_collision`` (pure mesh) on
               (a) uniform random configurations and (b) the configurations our planner actually checks
               (recorded in an instrumented planning pass), plus the in-loop cost: OMPL planning + simplify time
               divided by the validity checks made in those phases.
  2. ours      PathPlanner with the default PlanSettings (only time_limit and keep_path=True changed):
               attempts/s (IK + plan + simplify + dense re-check + clearance, wall time) and the median OMPL
               planning time of the successful plans.
  3. baseline  thesis-faithful (MoveIt + FCL as the thesis ran it): same planner, grasps and seeds, but every
               validity check is the pure mesh check (IK goals, planning, simplification) and OMPL's default
               DiscreteMotionValidator at longest-valid-segment fraction 0.01; no dense re-check of the result
               (only its waypoints are checked, as MoveIt's isPathValid does) and no clearance computation.
  4. re-check  every successful path of both runs, independently re-checked with the pure mesh check at 2 mm
               swept-distance spacing (sweep_bounds.dense_states with the joint sweep radii).
  5. ik        IKSolver.solve with collision filtering on all 7560 bin poses × all analytic branches.

Times are wall time with this process's CPU time next to them (the same on an otherwise idle core); PASS/MISS is
judged on CPU time where it is measured, so that other jobs on a shared machine do not decide it. OMPL's own
planning times are wall time.
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import io
import os
import pstats
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import binpick_core.planning.planner as planning  # noqa: E402
from binpick_core.cell.build import build_cell  # noqa: E402
from binpick_core.collision.checker import CollisionChecker  # noqa: E402
from binpick_core.reachability.grasps import make_grasp_set  # noqa: E402
from binpick_core.planning.ik import IKSolver  # noqa: E402
from binpick_core.collision.sweep_bounds import dense_states, joint_sweep_radii  # noqa: E402
from binpick_core.planning.planner import PathPlanner, PlanSettings  # noqa: E402

TARGET_CHECK_US = 30.0
TARGET_PLAN_MS = 3.0
TARGET_RATIO = 10.0
TARGET_IK_S = 3.0
RECHECK_MM = 2.0
PLANNER, OBJECTIVE = "RRTConnect", "length"


# -- thesis-faithful baseline ---------------------------------------------------------------------------------
class MeshOnlyChecker:
    """Our checker's interface, every answer from the pure mesh check (what MoveIt's FCL checker does)."""

    def __init__(self, checker: CollisionChecker):
        self._c = checker
        self.checks = 0

    def in_collision(self, q) -> bool:
        self.checks += 1
        return self._c.mesh_in_collision(q)

    def mesh_in_collision(self, q) -> bool:
        return self._c.mesh_in_collision(q)

    def colliding_pairs(self, q):
        return self._c.colliding_pairs(q)

    def clearance(self, q, exact: bool = True) -> float:
        return self._c.clearance(q, exact=True)


class ThesisBaselinePlanner(PathPlanner):
    """PathPlanner with a pure-mesh validity checker and OMPL's DiscreteMotionValidator at a longest valid
    segment of ``fraction`` × the space's maximum extent (MoveIt's longest_valid_segment_fraction). The result
    is not densely re-checked: only its waypoints are (dense_check_mm huge -> one check per segment end)."""

    def __init__(self, cell, settings: PlanSettings, fraction: float = 0.01):
        settings = dataclasses.replace(settings, motion_check_mm=0.0, dense_check_mm=1e12, repair_check_mm=0.0,
                                       path_clearance=False)
        super().__init__(cell, settings)
        mesh = MeshOnlyChecker(self.checker)
        self.checker = mesh  # waypoint check and messages
        self.ik.checker = mesh  # IK goal filtering
        ob, nq = self._ob, self.nq

        class MeshValidity(ob.StateValidityChecker):
            def isValid(self, s):
                return not mesh.in_collision(s[0:nq])

            def clearance(self, s):
                return mesh.clearance(s[0:nq])

        self._validity = MeshValidity(self.si)  # keep a Python reference: the SpaceInformation holds it
        self.si.setStateValidityChecker(self._validity)
        self.si.setStateValidityCheckingResolution(fraction)
        self.si.setup()  # recompute the longest valid segment from the new fraction
        self.fraction = fraction


# -- helpers ----------------------------------------------------------------------------------------------------
class Stopwatch:
    """Wall time and this process's CPU time of a block (CPU time = wall time when the core is not shared)."""

    def __enter__(self):
        self._w, self._c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall, self.cpu = time.perf_counter() - self._w, time.process_time() - self._c


def us_per_call(fn, configs, repeat: int = 1) -> tuple[float, float]:
    """(wall, CPU) µs per call, each the best of ``repeat`` passes."""
    wall = cpu = float("inf")
    for _ in range(repeat):
        with Stopwatch() as sw:
            for q in configs:
                fn(q)
        wall, cpu = min(wall, sw.wall), min(cpu, sw.cpu)
    return wall / len(configs) * 1e6, cpu / len(configs) * 1e6


def run_attempts(pp: PathPlanner, gs, ids):
    with Stopwatch() as sw:
        out = [pp.plan(gs.pose(g), PLANNER, OBJECTIVE, seed=int(g)) for g in ids]
    return out, sw


def dense_mesh_recheck(attempts, checker: CollisionChecker, radii, max_move: float):
    """(number of successful paths in collision, states checked, seconds)."""
    bad, n, t = 0, 0, time.perf_counter()
    for a in attempts:
        if a.outcome != "success":
            continue
        for q in dense_states(a.path, radii, max_move):
            n += 1
            if checker.mesh_in_collision(q):
                bad += 1
                break
    return bad, n, time.perf_counter() - t


def fmt_outcomes(attempts) -> str:
    c = Counter(a.outcome for a in attempts)
    return ", ".join(f"{k} {c[k]}" for k in planning.OUTCOMES if c[k])


class Instrument:
    """Records every in_collision call of a PathPlanner with the phase it came from (ik / plan / recheck) and
    times the phases. Patches only this process's objects; used on a separate pass, not the timed runs."""

    def __init__(self, pp: PathPlanner):
        self.pp, self.phase = pp, "plan"
        self.configs = {"ik": [], "plan": [], "recheck": []}
        self.time = Counter()
        self._orig = pp.checker.in_collision
        self._ik_solve = pp.ik.solve
        self._first_collision = planning.first_collision
        self._min_clearance = planning.min_clearance

    def __enter__(self):
        pp, inst = self.pp, self

        def in_collision(q):
            inst.configs[inst.phase].append(q)
            return inst._orig(q)

        def timed(name, fn):
            def wrapper(*a, **k):
                prev, inst.phase = inst.phase, name
                t = time.perf_counter()
                try:
                    return fn(*a, **k)
                finally:
                    inst.time[name] += time.perf_counter() - t
                    inst.phase = prev
            return wrapper

        pp.checker.in_collision = in_collision
        pp.ik.solve = timed("ik", self._ik_solve)
        planning.first_collision = timed("recheck", self._first_collision)
        planning.min_clearance = timed("clearance", self._min_clearance)
        return self

    def __exit__(self, *exc):
        del self.pp.checker.in_collision
        del self.pp.ik.solve
        planning.first_collision = self._first_collision
        planning.min_clearance = self._min_clearance


def code_version() -> str:
    """git HEAD and a hash of the binpick_core sources as run (the core may have uncommitted edits)."""
    import hashlib
    import subprocess
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for f in sorted((root / "binpick_core").glob("*.py")):
        h.update(f.read_bytes())
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, timeout=10).stdout.strip() or "?"
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "binpick_core"], capture_output=True,
                               text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        head, dirty = "?", ""
    return f"git {head}{' + uncommitted binpick_core edits' if dirty else ''}, binpick_core sha {h.hexdigest()[:12]}"


def verdict(ok) -> str:
    return "-" if ok is None else ("PASS" if ok else "MISS")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grasps", type=int, default=200, help="bin grasps sampled from the 7560 (default 200)")
    ap.add_argument("--time-limit", type=float, default=PlanSettings.time_limit,
                    help=f"planning time limit per attempt [s] (default {PlanSettings.time_limit})")
    ap.add_argument("--seed", type=int, default=0, help="seed of the grasp sample and random configs")
    ap.add_argument("--random-configs", type=int, default=20000)
    ap.add_argument("--instrumented", type=int, default=60, help="grasps in the instrumented planning pass")
    ap.add_argument("--cache-dir", default=None, help="ACM cache (default $BINPICK_CACHE or ~/.cache/binpick)")
    ap.add_argument("--profile", action="store_true", help="also cProfile the instrumented attempts")
    args = ap.parse_args(argv)

    total = Stopwatch().__enter__()
    load0 = os.getloadavg()
    with Stopwatch() as sw:
        cell = build_cell(cache_dir=args.cache_dir)
    gs = make_grasp_set({"type": "bin", "counts": [14, 20]}, cell.spec)
    rng = np.random.default_rng(args.seed)
    n = min(args.grasps, len(gs))
    ids = rng.choice(len(gs), n, replace=False)
    radii = joint_sweep_radii(cell)
    settings = PlanSettings(time_limit=args.time_limit, keep_path=True)
    print(f"binpick core benchmark: cell {cell.spec.name} ({cell.hash}), {len(cell.mesh_model.collisionPairs)} "
          f"active pairs, {len(gs)} bin grasps, {n} sampled (seed {args.seed}), {PLANNER}/{OBJECTIVE}, "
          f"time limit {args.time_limit:g} s; cell built in {sw.wall:.2f} s")
    print(f"  code: {code_version()}")
    print(f"  single process; load average at start {load0[0]:.2f} on {os.cpu_count()} cores. Times are wall "
          f"time, with this process's CPU time next to it (equal when the core is not shared).")
    rows = []  # (metric, wall value, cpu value, target, verdict)

    # 1. checker ------------------------------------------------------------------------------------------------
    sec = Stopwatch().__enter__()
    checker = CollisionChecker(cell)
    Qr = rng.uniform(cell.lower, cell.upper, (args.random_configs, cell.nq)).tolist()
    ours_r = us_per_call(checker.in_collision, Qr, 2)
    mesh_r = us_per_call(checker.mesh_in_collision, Qr, 2)
    coll_r = np.mean([checker.in_collision(q) for q in Qr])

    pp_i = PathPlanner(cell, settings)
    k = min(args.instrumented, n)
    prof = cProfile.Profile() if args.profile else None
    with Instrument(pp_i) as inst, Stopwatch() as sw_i:
        if prof:
            prof.enable()
        att_i = [pp_i.plan(gs.pose(g), PLANNER, OBJECTIVE, seed=int(g)) for g in ids[:k]]
        if prof:
            prof.disable()
    wall_i = sw_i.wall
    Qp = inst.configs["plan"]
    sub = [Qp[i] for i in np.random.default_rng(1).choice(len(Qp), min(len(Qp), 40000), replace=False)]
    ours_p = us_per_call(checker.in_collision, sub, 2)
    mesh_p = us_per_call(checker.mesh_in_collision, sub, 2)
    coll_p = np.mean([checker.in_collision(q) for q in sub])
    hull_hit_p = np.mean([bool(planning_hull(checker, q)) for q in sub])
    hull_p = us_per_call(lambda q: planning_hull(checker, q), sub, 1)
    t_plan = sum(a.planning_time for a in att_i if np.isfinite(a.planning_time))
    t_simp = sum(a.simplify_time for a in att_i if np.isfinite(a.simplify_time))
    inloop = (t_plan + t_simp) / max(len(Qp), 1) * 1e6
    sec.__exit__()

    def us(p):
        return f"{p[0]:6.1f} µs (cpu {p[1]:5.1f})"

    print(f"\n[1] collision checker ({sec.wall:.1f} s)")
    print(f"  uniform random configs: {len(Qr)} ({coll_r:.0%} in collision)")
    print(f"    in_collision {us(ours_r)}   mesh_in_collision {us(mesh_r)}   mesh/ours {mesh_r[1] / ours_r[1]:.2f}×")
    print(f"  planner's configs: {len(Qp)} checked in planning+simplify of {k} attempts, {len(sub)} re-timed "
          f"({coll_p:.0%} in collision, hulls touch in {hull_hit_p:.0%})")
    print(f"    in_collision {us(ours_p)}   mesh_in_collision {us(mesh_p)}   mesh/ours {mesh_p[1] / ours_p[1]:.2f}×")
    print(f"    hull stage alone (broad phase + hull narrow phase) {us(hull_p)}")
    print(f"    in-loop: (OMPL planning {t_plan:.2f} s + simplify {t_simp:.2f} s) / {len(Qp)} checks = "
          f"{inloop:.1f} µs per check (wall; incl. OMPL and the Python callback)")
    n_ik, n_re = len(inst.configs["ik"]), len(inst.configs["recheck"])
    other = wall_i - t_plan - t_simp - inst.time["ik"] - inst.time["recheck"] - inst.time["clearance"]
    print(f"  where an attempt's time goes ({k} attempts, {wall_i:.2f} s wall, cpu {sw_i.cpu:.2f} s; "
          f"{fmt_outcomes(att_i)}):")
    print(f"    {'phase':<22}{'s':>8}{'share':>8}{'checks':>10}")
    for name, t, c in (("IK + goal checks", inst.time["ik"], n_ik), ("OMPL solve", t_plan, None),
                       ("OMPL simplify", t_simp, None), ("  (solve+simplify)", t_plan + t_simp, len(Qp)),
                       ("dense re-check 5 mm", inst.time["recheck"], n_re),
                       ("clearance (hulls)", inst.time["clearance"], None), ("other", other, None)):
        print(f"    {name:<22}{t:8.2f}{t / wall_i:8.0%}{'' if c is None else c:>10}")
    rows += [("in_collision µs/config, random", f"{ours_r[0]:.1f}", f"{ours_r[1]:.1f}", f"≤ {TARGET_CHECK_US:g}",
              verdict(ours_r[1] <= TARGET_CHECK_US)),
             ("in_collision µs/config, planner's", f"{ours_p[0]:.1f}", f"{ours_p[1]:.1f}", f"≤ {TARGET_CHECK_US:g}",
              verdict(ours_p[1] <= TARGET_CHECK_US)),
             ("mesh_in_collision µs/config, random", f"{mesh_r[0]:.1f}", f"{mesh_r[1]:.1f}", "ref", "-"),
             ("mesh_in_collision µs/config, planner's", f"{mesh_p[0]:.1f}", f"{mesh_p[1]:.1f}", "ref", "-"),
             ("in-loop µs per planner check", f"{inloop:.1f}", "", "info", "-")]
    if prof:
        buf = io.StringIO()
        pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(14)
        print("  cProfile of the instrumented pass (tottime):")
        print("\n".join("    " + line for line in buf.getvalue().strip().splitlines()[3:]))

    # 2. ours ---------------------------------------------------------------------------------------------------
    pp = PathPlanner(cell, settings)
    ours, sw_o = run_attempts(pp, gs, ids)
    ok_o = [a for a in ours if a.outcome == "success"]
    med_o = float(np.median([a.planning_time for a in ok_o])) * 1e3 if ok_o else float("nan")
    rate_o = (n / sw_o.wall, n / sw_o.cpu)
    print(f"\n[2] ours: default PlanSettings, resolution {settings.resolution} rad "
          f"(fraction {pp.si.getStateValidityCheckingResolution():.5f}), hull-first exact checker, dense re-check "
          f"{settings.dense_check_mm:g} mm, clearance ({sw_o.wall:.1f} s)")
    print(f"  {n} attempts in {sw_o.wall:.2f} s (cpu {sw_o.cpu:.2f}) = {rate_o[0]:.1f} attempts/s "
          f"(cpu {rate_o[1]:.1f}); {pp.checker.checks} checks ({pp.checker.checks / n:.0f}/attempt)")
    print(f"  outcomes: {fmt_outcomes(ours)}")
    if ok_o:
        pt = np.array([a.planning_time for a in ok_o]) * 1e3
        print(f"  OMPL planning time of {len(ok_o)} successes: median {med_o:.2f} ms, mean {pt.mean():.2f}, "
              f"p90 {np.percentile(pt, 90):.2f}, max {pt.max():.1f} ms")

    # 3. baseline -----------------------------------------------------------------------------------------------
    bl = ThesisBaselinePlanner(cell, settings, fraction=0.01)
    base, sw_b = run_attempts(bl, gs, ids)
    assert bl.checker._c.checks == 0, "baseline used the hull-first checker somewhere"
    ok_b = [a for a in base if a.outcome == "success"]
    med_b = float(np.median([a.planning_time for a in ok_b])) * 1e3 if ok_b else float("nan")
    rate_b = (n / sw_b.wall, n / sw_b.cpu)
    ratio = (rate_o[0] / rate_b[0], rate_o[1] / rate_b[1])
    print(f"\n[3] thesis baseline: pure mesh checks, DiscreteMotionValidator fraction {bl.fraction} "
          f"(= {bl.si.getStateValidityCheckingResolution() * bl.space.getMaximumExtent():.3f} rad), waypoint check "
          f"only, no clearance ({sw_b.wall:.1f} s)")
    print(f"  {n} attempts in {sw_b.wall:.2f} s (cpu {sw_b.cpu:.2f}) = {rate_b[0]:.1f} attempts/s "
          f"(cpu {rate_b[1]:.1f}); {bl.checker.checks} checks ({bl.checker.checks / n:.0f}/attempt)")
    print(f"  outcomes: {fmt_outcomes(base)}")
    if ok_b:
        print(f"  OMPL planning time of {len(ok_b)} successes: median {med_b:.2f} ms")
    print(f"  throughput ratio ours/baseline: {ratio[0]:.2f}× (cpu {ratio[1]:.2f}×)")

    # 4. independent dense re-check -----------------------------------------------------------------------------
    sec = Stopwatch().__enter__()
    ref = CollisionChecker(cell)
    bad_o, n_o, s_o = dense_mesh_recheck(ours, ref, radii, RECHECK_MM / 1000)
    bad_b, n_b, s_b = dense_mesh_recheck(base, ref, radii, RECHECK_MM / 1000)
    sec.__exit__()
    print(f"\n[4] independent re-check of successful paths, pure mesh, {RECHECK_MM:g} mm swept-distance spacing "
          f"({sec.wall:.1f} s)")
    print(f"  ours:     {bad_o} of {len(ok_o)} successful paths in collision ({n_o} states, {s_o:.2f} s)")
    print(f"  baseline: {bad_b} of {len(ok_b)} successful paths in collision ({n_b} states, {s_b:.2f} s)")
    rows += [(f"{PLANNER} median ms/plan (ours, successes)", f"{med_o:.2f}", "", f"≤ {TARGET_PLAN_MS:g}",
              verdict(med_o <= TARGET_PLAN_MS)),
             (f"{PLANNER} median ms/plan (baseline)", f"{med_b:.2f}", "", "info", "-"),
             ("attempts/s ours", f"{rate_o[0]:.1f}", f"{rate_o[1]:.1f}", "info", "-"),
             ("attempts/s baseline", f"{rate_b[0]:.1f}", f"{rate_b[1]:.1f}", "info", "-"),
             ("throughput ratio ours/baseline", f"{ratio[0]:.2f}×", f"{ratio[1]:.2f}×", f"≥ {TARGET_RATIO:g}×",
              verdict(ratio[1] >= TARGET_RATIO)),
             ("colliding successes ours (2 mm mesh)", f"{bad_o}/{len(ok_o)}", "", "0", verdict(bad_o == 0)),
             ("colliding successes baseline (2 mm mesh)", f"{bad_b}/{len(ok_b)}", "", "info", "-")]

    # 5. IK-only reachability -----------------------------------------------------------------------------------
    sec = Stopwatch().__enter__()
    poses = gs.poses(range(len(gs)))
    ik_checker = CollisionChecker(cell)
    ik = IKSolver(cell, ik_checker)
    with Stopwatch() as sw_ik:
        res = [ik.solve(T) for T in poses]
    reach = np.mean([bool(r.valid) for r in res])
    in_lim = np.mean([bool(r.branches) for r in res])
    nb = sum(len(r.branches) for r in res)
    nv = sum(len(r.valid) for r in res)
    ik_bare = IKSolver(cell, None)
    with Stopwatch() as sw_bare:
        for T in poses:
            ik_bare.solve(T, check_collision=False)
    sec.__exit__()
    print(f"\n[5] IK-only reachability of all {len(gs)} bin poses, {ik.method} IK, all branches, collision-filtered "
          f"({sec.wall:.1f} s)")
    print(f"  {sw_ik.wall:.2f} s wall, cpu {sw_ik.cpu:.2f} s ({sw_ik.cpu / len(gs) * 1e6:.0f} µs/pose): IK alone "
          f"cpu {sw_bare.cpu:.2f} s, {ik_checker.checks} collision checks cpu {sw_ik.cpu - sw_bare.cpu:.2f} s")
    print(f"  {in_lim:.1%} of poses have an IK branch in the limits, {reach:.1%} a collision-free one; "
          f"{nb} branches, {nv} valid")
    rows += [(f"IK-only {len(gs)} poses s", f"{sw_ik.wall:.2f}", f"{sw_ik.cpu:.2f}", f"≤ {TARGET_IK_S:g}",
              verdict(sw_ik.cpu <= TARGET_IK_S)),
             ("IK-only reachable %", f"{reach:.1%}", "", "info", "-")]

    # table -----------------------------------------------------------------------------------------------------
    total.__exit__()
    share = total.cpu / total.wall
    w = max(len(r[0]) for r in rows)
    print(f"\nSummary ({total.wall:.0f} s wall, {total.cpu:.0f} s cpu: this process had {share:.0%} of a core; "
          f"load average {load0[0]:.2f} -> {os.getloadavg()[0]:.2f})")
    print("  PASS/MISS is judged on the cpu column where it has a value (immune to other load on the machine), "
          "else on wall time" + ("; NOTE: the machine was busy, wall times are inflated" if share < 0.9 else ""))
    print(f"  {'metric':<{w}}  {'wall':>9}  {'cpu':>7}  {'target':>7}  result")
    for name, val, cpu, tgt, v in rows:
        print(f"  {name:<{w}}  {val:>9}  {cpu:>7}  {tgt:>7}  {v}")
    missed = [r[0] for r in rows if r[4] == "MISS"]
    print(f"  missed: {'; '.join(missed) if missed else 'none'}")
    return 0


def planning_hull(checker: CollisionChecker, q) -> bool:
    """Only the hull stage of in_collision (broad phase + hull narrow phase): its share of the check's cost."""
    return checker._pin.computeCollisions(checker.model, checker.data, checker._hull_bp, np.asarray(q, float), True)


if __name__ == "__main__":
    sys.exit(main())
