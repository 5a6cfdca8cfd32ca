"""Unit, frame and meaning of every column of the shards (attempts) and the map, as Arrow field metadata.

``pyarrow.parquet.read_schema("map.parquet").field("x").metadata`` then says ``unit: m``, ``frame: base_link``
and what the column means, so a file explains itself to duckdb/polars/pandas users without the README.
Keys: ``unit`` (SI, ``1`` = dimensionless, ``-`` = not a quantity), ``frame`` (only for poses), ``meaning``.
"""

from __future__ import annotations

EFFORT = "n_checks"  # optional attempt column (older shards and hand-built tables may lack it)
# weights["phi4"] -> the column φ4 normalizes (here, not in the reducer: the run's settings check it without pyarrow)
PHI4_MODES = {"time": "planning_time", "checks": EFFORT}

BASE = "robot base frame (cell.robot.base_frame, default base_link; z up)"
QUAT = ("component of the TCP orientation quaternion in the base frame; order (qx, qy, qz, qw) = (x, y, z, w), "
        "scalar last, Hamilton convention, unit norm, qw >= 0")

# name -> (unit, frame or "", meaning)
COLUMNS: dict[str, tuple[str, str, str]] = {
    # keys (hive partitions of the shards)
    "planner": ("-", "", "OMPL planner name, or IK for the IK-only pseudo-planner (Alg. 2)"),
    "objective": ("-", "", "OMPL optimization objective (length, clearance, statecost, work)"),
    "region": ("-", "", "name of the test-grasp region (regions.<name> of the config)"),
    "rep": ("1", "", "repetition index (0-based) of the same test grasp"),
    # test grasp
    "grasp_id": ("1", "", "test-grasp index within the region (point_id x orientations + orientation_id)"),
    "point_id": ("1", "", "test-point index within the region"),
    "orientation_id": ("1", "", "index into the region's orientation set (tilts x tilts x spins)"),
    "ix": ("1", "", "grid index of the test point along the box's x"),
    "iy": ("1", "", "grid index of the test point along the box's y"),
    "iz": ("1", "", "grid index of the test point along the box's z (the map's level)"),
    "box": ("1", "", "index of the region box the test point belongs to"),
    "x": ("m", BASE, "TCP position x of the test grasp"),
    "y": ("m", BASE, "TCP position y of the test grasp"),
    "z": ("m", BASE, "TCP position z of the test grasp"),
    "qx": ("1", BASE, QUAT + " (x)"),
    "qy": ("1", BASE, QUAT + " (y)"),
    "qz": ("1", BASE, QUAT + " (z)"),
    "qw": ("1", BASE, QUAT + " (w, scalar)"),
    # one attempt
    "outcome": ("-", "", "success | no_ik | goal_in_collision | not_found | path_invalid | error (seed §7.3.5.1)"),
    "n_branches": ("1", "", "analytic IK branches of the grasp inside the joint limits"),
    "n_valid_branches": ("1", "", "IK branches that are collision-free (the planner's goal states)"),
    "planning_time": ("s", "", "OMPL solve time of the attempt (phi4 before normalization)"),
    "simplify_time": ("s", "", "path simplification time"),
    "path_length": ("rad", "joint space", "sum of Euclidean joint-space segment lengths of the returned path (phi3)"),
    "waypoints": ("1", "", "waypoints of the returned path after MoveIt-style interpolation"),
    "execution_time": ("s", "", "time to run the path with trapezoidal joint profiles at the robot's limits (phi5)"),
    "min_clearance": ("m", "", "smallest robot/tool distance to any obstacle along the path"),
    "seed": ("1", "", "OMPL random seed of the attempt (derived from the sweep seed and the attempt's keys)"),
    "goal": ("rad", "joint space", "joint configuration the path ends in (list, one value per joint)"),
    "path": ("rad", "joint space", "path waypoints (list of joint configurations), null unless store_waypoints"),
    "repaired": ("-", "", "true if the path failed the dense re-check and was repaired"),
    "attempt_time": ("s", "", "wall time of the whole attempt (IK, planning, simplification, checks)"),
    "message": ("-", "", "error or diagnostic message of the attempt"),
    "node": ("-", "", "Ray node id (or host name) that planned the attempt"),
    "n_checks": ("1", "", "state-validity checks OMPL made planning and simplifying (phi4 with weights.phi4=checks)"),
    "wall_capped": ("-", "", "planning.budget=checks: the wall-clock safety net, not the check budget, ended a solve"),
    # map (binpick_core.reachability.reduce)
    "reachable": ("-", "", "path reachable: any repetition succeeded (Alg. 4)"),
    "success_count": ("1", "", "repetitions that succeeded"),
    "repetitions": ("1", "", "repetitions attempted"),
    "duplicates": ("1", "", "test grasps of overlapping boxes merged into this row (§7.3.5.4)"),
    "ik_exists": ("-", "", "some IK branch exists inside the joint limits (IK map)"),
    "ik_collision_free": ("-", "", "some IK branch is collision-free"),
    "phi3": ("1", "", "log-min-max normalized path length over the group's reachable grasps (Eq 8.5)"),
    "phi4": ("1", "", "log-min-max normalized planning effort: n_checks or planning_time (weights.phi4; Eq 8.5)"),
    "phi5": ("1", "", "log-min-max normalized execution time (Eq 8.5)"),
    "cost": ("1", "", "alpha*phi3 + beta*phi4 + delta*phi5 (weights metadata); +inf when unreachable"),
    "rep_path_length": ("rad", "", "path_length of each successful repetition, in repetition order (null: none)"),
    "rep_planning_time": ("s", "", "planning_time of each successful repetition, in repetition order"),
    "rep_n_checks": ("1", "", "n_checks of each successful repetition, in repetition order"),
    "rep_execution_time": ("s", "", "execution_time of each successful repetition, in repetition order"),
    "rep_goal": ("rad", "", "the joint configuration (IK branch) each successful repetition's path ended in"),
}
# In the map, path_length, planning_time, execution_time, min_clearance and waypoints are means over the
# successful repetitions (NaN when none succeeded).


def field_metadata(name: str) -> dict[str, str]:
    """``{unit, frame?, meaning}`` of a column; KeyError for a column this module does not know."""
    unit, frame, meaning = COLUMNS[name]
    return {"unit": unit, **({"frame": frame} if frame else {}), "meaning": meaning}


def with_field_metadata(obj):
    """A pyarrow Schema or Table with every known field's metadata set (unknown fields kept as they are)."""
    import pyarrow as pa
    schema = obj.schema if isinstance(obj, pa.Table) else obj
    fields = [f.with_metadata(field_metadata(f.name)) if f.name in COLUMNS else f for f in schema]
    new = pa.schema(fields, metadata=schema.metadata)
    return pa.Table.from_arrays(obj.columns, schema=new) if isinstance(obj, pa.Table) else new
