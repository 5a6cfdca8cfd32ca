"""Small real sweeps shared by the interop tests (export, place, view). Each lands in one folder per pytest
session; the sweep resumes from its shards, so a second test module asking for it only re-reads them."""

from __future__ import annotations

import os

# 2 bin points x 9 approach directions = 18 test grasps, 2 repetitions, IK + RRTConnect x length/statecost
BIN = ["sweep=tiny", "sweep.planners=[RRTConnect,IK]", "sweep.objectives=[length,statecost]",
       "sweep.region_overrides.bin.counts=[1,2]", "sweep.region_overrides.bin.orientations.spins_deg=[0]",
       "sweep.time_limit=0.3"]
# a workspace-like region over the table (the cell's bin removed): 3 x 4 points on 2 levels, straight down,
# IK + RRTConnect, paths stored
WS_REGION = ("{type:boxes,boxes:[{lo:[0.3,-0.45,-0.1],hi:[0.9,0.45,0.0],counts:[3,4,2]}],"
             "orientations:{tilt_deg:30,tilts:1,spins_deg:[0]}}")
WORKSPACE = ["sweep=tiny", "++cell.bin.enabled=false", "sweep.planners=[IK,RRTConnect]", f"+regions.ws={WS_REGION}", "sweep.regions=[ws]",
             "sweep.repetitions=1", "sweep.time_limit=0.3", "store_waypoints=true"]


def run(tmp_path_factory, overrides) -> dict:
    """Run (or resume) the sweep under the session's base temp folder; returns spec, root, map, attempts."""
    import pyarrow.parquet as pq

    from results.reduce import load_attempts
    from tasks.config import load_spec
    from sweep.run import run_sweep
    base = tmp_path_factory.getbasetemp() / "interop_sweeps"
    os.makedirs(base, exist_ok=True)
    spec = load_spec([*overrides, f"output_root={base}", "report=false"])
    out = run_sweep(spec, progress=False)
    return {"spec": spec, "root": spec.root, "map": pq.read_table(out["map"]), "attempts": load_attempts(spec.root)}
