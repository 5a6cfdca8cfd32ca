"""Re-rank a detector's grasp file with a path-reachability map (seed Algorithm 7 + the §9.2 extension).

    python -m results.rank --map outputs/<id>/map.parquet --grasps grasps.csv --out ranked.csv
           [--planner P --objective O --region R] [--chi X --psi Y --tolerance M --alpha A --beta B --delta D]
           [--angle-tolerance DEG|auto|off] [--goal-check auto|on|off] [--checker exact|filtered] [--phi1-max M]
           [--match auto|sequential|joint] [--untrusted demote|keep|drop] [--estimate branch|kernel|nearest]
           [--from-bin X,Y,Z,YAW] [--x-ref X,Y,Z] [--no-quadrants]

Grasp file (CSV or Parquet, one grasp per row): ``dx dy dz`` (point, m, robot base frame), ``vx vy vz`` (outward
surface normal: the tool approaches along −v), optional ``quadrant`` (NE NW SE SW; computed from the point in the
map's bin when absent) and ``rank`` (the detector's order, 1 = best, within the quadrant; file order when
absent). Other columns are copied through. ``--from-bin``: the grasps were detected with the bin at this centre
and yaw (same size as the map's bin); they are moved into the map's bin by Eq 8.1–8.3 first.

``--goal-check`` (default auto: on when the map carries its cell): each grasp's own pose is checked as the planner
would (IK branches in the limits, collision at the goal); ``reachable`` is then that verdict and the map gives the
path cost. ``--checker`` (default exact): the goal check's collision checker; the exact filter (``filtered``, the
library's default) saves ~2 ms per 400 grasps but takes ~1 s to build, which a one-shot command never wins back.
``--estimate`` (default branch): the path cost at a grasp (binpick_core/ranking/estimate.py): kernel-weighted
test grasps around it per IK branch of its pose (``kernel``: without the branches), or the thesis's matched test
grasp's (``nearest``: none when it is unreachable). ``cost_sd`` is the estimate's uncertainty.
``--angle-tolerance`` (default auto: the map's orientation spacing): φ2 beyond it → untrusted.

Output (same formats): one row per grasp, by quadrant and new rank: ``quadrant, new_rank, detector_rank, cost
(J', inf = unreachable or no map cost), cost_sd, reachable, map_reachable, goal (ok | no_ik | goal_in_collision |
unchecked), trusted, outside_region, beyond_tolerance, matched_grasp_id, phi1 [m], phi2 [rad], phi3, phi4, phi5,
match_cost`` and the input columns. A one-line summary goes to stderr.
Bad input: one line ``error: ...`` naming the field or row, exit code 2, nothing written.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

from binpick_core import BinpickError
from binpick_core.files import Storage, is_uri, split_file
from binpick_core.log import note
from binpick_core.ranking.ranker import ESTIMATES
from results.cli import run_checked


def _vec(s: str, n: int, name: str):
    try:
        v = [float(x) for x in s.split(",")]
    except ValueError:
        raise BinpickError(f"--{name}: expected {n} comma-separated numbers, got {s!r}") from None
    if len(v) != n or not all(math.isfinite(x) for x in v):
        raise BinpickError(f"--{name}: expected {n} comma-separated finite numbers, got {s!r}")
    return v


def _angle(s: str):
    """--angle-tolerance: degrees → rad, 'auto', or 'off' (None)."""
    if s in ("auto", "off"):
        return None if s == "off" else "auto"
    try:
        v = float(s)
    except ValueError:
        v = float("nan")
    if not (math.isfinite(v) and v > 0):
        raise BinpickError(f"--angle-tolerance: expected degrees > 0, 'auto' or 'off', got {s!r}")
    return math.radians(v)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m results.rank", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--map", required=True, help="map.parquet (or its sweep folder)")
    p.add_argument("--grasps", required=True, help="grasp file (.csv or .parquet)")
    p.add_argument("--out", required=True, help="output file (.csv or .parquet)")
    p.add_argument("--planner"), p.add_argument("--objective"), p.add_argument("--region")
    p.add_argument("--chi", type=float, default=0.0, help="weight of φ1/φ1_max (default 0: the thesis)")
    p.add_argument("--psi", type=float, default=0.0, help="weight of φ2/π (default 0: the thesis)")
    p.add_argument("--tolerance", type=float, default=0.05, help="m; φ1 beyond it → untrusted (default 0.05)")
    p.add_argument("--angle-tolerance", default="auto",
                   help="degrees, 'auto' (the map's orientation spacing, default) or 'off'; "
                        "φ2 beyond it → untrusted")
    p.add_argument("--goal-check", default="auto", choices=["auto", "on", "off"],
                   help="check each grasp's own goal (IK + collision); auto: when the map carries its cell")
    p.add_argument("--checker", default="exact", choices=["exact", "filtered"],
                   help="collision checker of the goal check (default exact: no ~1 s filter build for one run)")
    p.add_argument("--phi1-max", type=float, default=None, help="m; φ1 normaliser of J' (default: --tolerance)")
    p.add_argument("--alpha", type=float, default=None, help="weight of φ3 (default: the map's)")
    p.add_argument("--beta", type=float, default=None, help="weight of φ4 (default: the map's)")
    p.add_argument("--delta", type=float, default=None, help="weight of φ5 (default: the map's)")
    p.add_argument("--match", default="auto", choices=["auto", "sequential", "joint"])
    p.add_argument("--untrusted", default="demote", choices=["demote", "keep", "drop"])
    p.add_argument("--estimate", default=None, choices=ESTIMATES,
                   help="the path cost at a grasp (default: RankSettings.estimate, branch)")
    p.add_argument("--from-bin", default=None, metavar="X,Y,Z,YAW",
                   help="bin placement (inner-bottom centre, base frame; yaw rad) the grasps were detected in")
    p.add_argument("--x-ref", default="1,0,0", metavar="X,Y,Z", help="frame completion reference axis (base +x)")
    p.add_argument("--no-quadrants", action="store_true", help="one list over all grasps instead of per quadrant")
    return p


def run(args) -> dict:
    import dataclasses

    from binpick_core.reachability.map import load_map
    from binpick_core.ranking.ranker import Ranker, RankSettings, read_grasps, write_ranking

    out_ext = args.out.lower().rsplit(".", 1)[-1] if "." in args.out else ""
    if out_ext not in ("csv", "parquet", "pq"):
        raise BinpickError(f"--out: {args.out!r}: give a .csv or .parquet file")
    rmap = load_map(args.map, args.planner, args.objective, args.region)  # (an s3:// map is read in place)
    settings = RankSettings(chi=args.chi, psi=args.psi, alpha=args.alpha, beta=args.beta, delta=args.delta,
                            tolerance=args.tolerance, phi1_max=args.phi1_max, match=args.match,
                            untrusted=args.untrusted, angle_tolerance=_angle(args.angle_tolerance),
                            goal_check=args.goal_check, checker=args.checker,
                            x_ref=tuple(_vec(args.x_ref, 3, "x-ref")),
                            **({"estimate": args.estimate} if args.estimate else {}))
    grasps = read_grasps(args.grasps)
    b = rmap.bin_spec()
    if args.from_bin:
        if b is None:
            raise BinpickError("--from-bin: the map's region is not a bin; cannot move grasps into it")
        x, y, z, yaw = _vec(args.from_bin, 4, "from-bin")
        old = dataclasses.replace(b, center=(x, y, z), yaw=yaw)
        grasps = grasps.transformed(old, b)
    if grasps.quadrant is None and not args.no_quadrants:
        if b is None:
            raise BinpickError("grasps: no quadrant column and the map's region is not a bin; add a quadrant "
                               "column or pass --no-quadrants")
        grasps = grasps.with_quadrants(b)
    checker = None  # the goal check's cell from the files the sweep folder keeps (tasks.shipment.recorded_cell)
    folder = (split_file(args.map, "map.parquet")[0] if is_uri(args.map)
              else args.map if os.path.isdir(args.map) else os.path.dirname(os.path.abspath(args.map)))
    from tasks.shipment import CELL_DIR, recorded_cell
    from tasks.spec import SweepRecord
    # a sweep folder (local or s3://) keeps its cell's files; a hand-made map's own recorded cell is the Ranker's
    kept = rmap.config and Storage(folder).exists(f"{CELL_DIR}/shipment.json")
    record = SweepRecord.of_map(rmap) if kept else None
    if settings.goal_check != "off" and record is not None:
        from binpick_core.ranking.goal_check import GoalCheck
        checker = GoalCheck(recorded_cell(folder, record.cell), settings.checker)
    ranker = Ranker(rmap, settings, goal_checker=checker)
    ranking = ranker.rank(grasps, by_quadrant=not args.no_quadrants)
    write_ranking(ranking, args.out)
    s = ranking.scores
    return {"grasps": len(grasps), "ranked": len(ranking), "dropped": len(ranking.dropped),
            "goal_check": ranker.goal_check is not None,
            "unreachable": int((~s.reachable).sum()), "untrusted": int((~s.trusted).sum()),
            "map": f"{rmap.planner}/{rmap.objective}/{rmap.region}", "out": args.out}


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    info, code = run_checked(run, args)
    if code:
        return code
    note(f"re-ranked {info['ranked']} of {info['grasps']} grasps with map {info['map']}: "
          f"{info['unreachable']} unreachable (last; goal check {'on' if info['goal_check'] else 'off'}), "
          f"{info['untrusted']} untrusted"
          + (f", {info['dropped']} dropped" if info["dropped"] else "") + f" -> {info['out']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
