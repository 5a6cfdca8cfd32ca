"""Place the bin from a workspace map, check it in the cell, and write the cell that has it there.

    python -m results.place <workspace sweep root> [--inner W,L] [--height H] [--planner P --objective O
                            --region R] [--out DIR] [--name NAME] [--counts NX,NY]

1. The best bin pose on the best level of the map (``binpick_core.reachability.placement.place_from_map``: the thesis's
   level rule, the score and keep-away rule of that module). Without ``--planner/--objective`` the report's
   best planner and objective of the region are used.
2. The bin at that pose is checked against every obstacle of the sweep's cell (the table included: a bin
   resting on the table touches it, one that sinks into it collides) and against the robot and tool at the
   scan configuration (``binpick_core.reachability.placement.check_bin``). A collision is an error naming both objects.
3. Written to ``--out`` (default ``<root>/placement``): ``cell/<name>.yaml`` (the sweep's cell with the placed
   bin, a complete cell description), ``overrides.txt`` (the equivalent command-line overrides on the sweep's
   own cell), ``placement.json`` (pose, score, rule, checks). Printed: the checks and the command that sweeps
   the bin map at the placement (``python -m sweep -cd <out> cell=<name> …``).

Bad input (an IK-only map, a bin region, a bin that fits nowhere, a placement that collides) is one line,
exit code 2.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys

import pyarrow.parquet as pq
import yaml  # PyYAML comes with hydra-core

from binpick_core import BinpickError, checked_number
from binpick_core.cell.build import CellSpec, build_cell
from binpick_core.files import write_text_atomic
from binpick_core.reachability.placement import DEFAULT_INNER, PlacementSettings, check_bin, place_from_map
from results import thesis as th
from results.cli import run_checked
from results.export import sweep_record
from tasks.spec import SweepRecord

DEFAULT_NAME = "placed"


def hydra_overrides(placement, region_name: str = DEFAULT_NAME, counts=(14, 20)) -> list[str]:
    """Hydra command-line overrides that put the cell's bin at ``placement`` (enabled) and map the new bin area as
    region ``region_name``. ``++`` (add or override): the cell presets do not spell out ``cell.bin``, so a plain
    ``cell.bin.yaw=…`` is refused by Hydra. Obstacles (the table) are not moved."""
    b = placement.cell_bin()
    return ["++cell.bin.enabled=true", f"++cell.bin.center=[{','.join(f'{v:.6f}' for v in b['center'])}]",
            f"++cell.bin.yaw={b['yaw']:.9f}", f"++cell.bin.inner=[{','.join(f'{v:.6f}' for v in b['inner'])}]",
            f"++regions.{region_name}={_hydra_value(placement.region(counts))}", f"sweep.regions=[{region_name}]"]


def _hydra_value(v) -> str:
    """A config value in Hydra's override grammar (dicts as {k:v,...}, lists as [...])."""
    if isinstance(v, dict):
        return "{" + ",".join(f"{k}:{_hydra_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(_hydra_value(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(round(v, 9))
    return str(v)


def _pair(text: str, flag: str, integer=False) -> tuple:
    try:
        v = tuple((int if integer else float)(x) for x in str(text).split(","))
    except ValueError:
        v = ()
    if len(v) != 2 or min(v) <= 0:
        raise BinpickError(f"{flag}: give two positive {'integers' if integer else 'numbers'} as A,B, got {text!r}")
    return v


def choose_group(m, record: SweepRecord, planner=None, objective=None, region=None) -> tuple[str, str, str]:
    """(planner, objective, region) to place from: a boxes region with a path-planner map."""
    regions = th.regions(m)

    def kind(r):
        return record.regions[r].type if r in record.regions else "boxes"
    if region is None:
        boxes = [r for r in regions if kind(r) == "boxes"]
        if not boxes:
            raise BinpickError(f"map: regions {regions} are bin regions (they map only the bin's own area); sweep a "
                               f"workspace region (region=workspace) to place the bin")
        region = boxes[0]
    elif region not in regions:
        raise BinpickError(f"--region: {region!r} is not in the map; it has {regions}")
    if kind(region) != "boxes":
        raise BinpickError(f"--region: {region!r} is a {kind(region)} region (it maps only the bin's own area); give a "
                           f"boxes region (e.g. region=workspace)")
    paths = th.groups(m, region)
    if not paths:
        raise BinpickError(f"map: region {region!r} has only the IK pseudo-planner (an IK map has no paths); "
                           f"sweep it with a path planner (sweep.planners=[LBKPIECE1])")
    if planner is None and objective is None:
        b = th.best_planner(m, region)
        return b.data["planner"], b.data["objective"], region
    for p, o, _ in paths:
        if (planner is None or p == planner) and (objective is None or o == objective):
            return p, o, region
    raise BinpickError(f"--planner/--objective: no path map for {planner}/{objective} in region {region!r}; "
                       f"it has {[g[:2] for g in paths]}")


def place(root: str, inner=DEFAULT_INNER, height: float | None = None, planner=None, objective=None, region=None,
          out: str | None = None, name: str = DEFAULT_NAME, counts=(14, 20), **search) -> dict:
    """Steps 1–3 of the module doc; returns the placement, the checks, the written paths and the command."""
    mp = os.path.join(root, "map.parquet")
    if not os.path.isfile(mp):
        raise BinpickError(f"root: {root} has no map.parquet; give a sweep folder (<output_root>/<sweep id>)")
    m = pq.read_table(mp)
    record = sweep_record(root)
    g = choose_group(m, record, planner, objective, region)
    kw = dict(search)
    if height is not None:
        kw["grasp_height"] = checked_number(height, "--height", above=0)
    placement, levels = place_from_map(m, *g, inner=inner, **kw)
    d = record.cell.to_dict()
    d["name"] = name
    d["bin"] = {**d["bin"], **placement.cell_bin(), "enabled": True}
    cell = build_cell(CellSpec.from_dict(d))  # also refuses a scan configuration in collision (ACM-filtered)
    q = cell.scan(record.settings.scan)
    checks = check_bin(cell, q)
    if checks["collisions"]:
        part, other, dist = min(checks["collisions"], key=lambda c: c[2])
        raise BinpickError(f"placement: the placed bin collides: {part} with {other} ({1000 * dist:+.1f} mm); "
                           f"move {other} (cell.obstacles) or change --height/--inner")
    out = os.path.abspath(out or os.path.join(root, "placement"))
    cell_yaml = os.path.join(out, "cell", f"{name}.yaml")
    write_text_atomic(cell_yaml, f"# The cell of sweep {os.path.basename(os.path.abspath(root))} with the bin placed by "
                                 f"python -m results.place (map {g[0]}/{g[1]}/{g[2]}).\n"
                      + yaml.safe_dump(json.loads(json.dumps(cell.spec.to_dict(), default=float)), sort_keys=False))
    overrides = hydra_overrides(placement, name, counts)
    write_text_atomic(os.path.join(out, "overrides.txt"), "\n".join(overrides) + "\n")
    region_override = next(o for o in overrides if o.startswith(f"++regions.{name}="))
    command = ["python", "-m", "sweep", "-cd", out, f"cell={name}", region_override, f"sweep.regions=[{name}]",
               f"sweep.planners=[{g[0]}]", f"sweep.objectives=[{g[1]}]"]
    result = {"group": list(g), "placement": placement.to_dict(), "levels": levels, "checks": checks,
              "cell_yaml": cell_yaml, "overrides": overrides, "command": command}
    write_text_atomic(os.path.join(out, "placement.json"), json.dumps(result, indent=1, default=float))
    return result


def describe(r: dict) -> str:
    p, c = r["placement"], r["checks"]
    nearest = lambda k: min(c[k].items(), key=lambda kv: kv[1]["distance"])  # noqa: E731
    ob, rb = nearest("obstacles"), nearest("robot")
    sup = c["support"]
    lines = [f"map {' / '.join(r['group'])}: level z = {p['level_z']:+.3f} m; bin inner {p['inner'][0]:g} x "
             f"{p['inner'][1]:g} m at ({p['center'][0]:+.3f}, {p['center'][1]:+.3f}, {p['center'][2]:+.3f}) m, yaw "
             f"{p['yaw_deg']:+.1f} deg; covers {p['score']:.1f} % path reachability, {p['base_distance']:.3f} m "
             f"from the base axis",
             f"checks: no collision; nearest obstacle {ob[0]} {1000 * ob[1]['distance']:.1f} mm ({ob[1]['part']}), "
             f"robot at the scan configuration {1000 * rb[1]['distance']:.1f} mm ({rb[0]} - {rb[1]['part']})",
             (f"support: rests on {sup['obstacle']}" if sup and sup["gap"] <= 1e-6 else
              f"support: NOTE the bin floor is {1000 * sup['gap']:.1f} mm above {sup['obstacle']}" if sup else
              "support: NOTE no box obstacle under the bin (it stands on nothing in the model)"),
             f"cell:      {r['cell_yaml']}",
             f"overrides: {os.path.join(os.path.dirname(os.path.dirname(r['cell_yaml'])), 'overrides.txt')}",
             "sweep the bin map there:", "  " + " ".join(shlex.quote(x) for x in r["command"])]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m results.place", description=__doc__.splitlines()[0])
    ap.add_argument("root", help="sweep folder of a workspace (boxes) region with a path-planner map")
    ap.add_argument("--inner", default=",".join(f"{v:g}" for v in DEFAULT_INNER),
                    help="bin inner bottom, short,long side [m] (default %(default)s)")
    ap.add_argument("--height", type=float, default=None,
                    help="grasp height above the inner bottom [m]: the level's grasps lie this high in the bin "
                         "(default 0.035, the bin region's height)")
    ap.add_argument("--planner"), ap.add_argument("--objective"), ap.add_argument("--region")
    ap.add_argument("--counts", default="14,20", help="test points of the printed bin sweep (default %(default)s)")
    search = PlacementSettings.__pydantic_fields__  # the search's defaults have their home in the model
    for flag, key, what in (("--min-base-distance", "min_base_distance", "keep-away rule [m]"),
                            ("--step", "step", "centre search step [m]"), ("--yaw-step", "yaw_step_deg",
                                                                           "yaw search step [deg]")):
        ap.add_argument(flag, type=float, dest=key, help=f"{what} (default {search[key].default:g})")
    ap.add_argument("--out", default=None, help="folder (default <root>/placement)")
    ap.add_argument("--name", default=DEFAULT_NAME, help="name of the written cell and region (default %(default)s)")
    a = ap.parse_args(argv)

    def run(a):
        return place(a.root, _pair(a.inner, "--inner"), a.height, a.planner, a.objective, a.region, a.out, a.name,
                     _pair(a.counts, "--counts", integer=True),
                     **{k: getattr(a, k) for k in ("min_base_distance", "step", "yaw_step_deg")
                        if getattr(a, k) is not None})

    r, code = run_checked(run, a)
    if r:
        print(describe(r))
    return code


if __name__ == "__main__":
    sys.exit(main())
