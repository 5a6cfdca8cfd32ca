# binpick sweep configuration. `python -m sweep` runs the embedded default (a small real bin map).
# Override anything on the command line: `python -m sweep planner=RRTConnect objective=clearance sweep=tiny`.
defaults:
  - cell: sintef_ur5
  - planning: default  # binpick_core.planning.planner.PlanSettings's defaults (registered by tasks/config.py)
  - regions: thesis    # binpick_core.reachability.grasps.THESIS_REGIONS: bin, voxel_right, voxel_left, workspace
  - sweep: default
  - ray: local
  - region: null      # region=bin|voxel_right|voxel_left|workspace selects one region
  - planner: null     # planner=RRTConnect selects one planner
  - objective: null   # objective=clearance selects one objective
  - _self_
  - override hydra/job_logging: binpick
  - override hydra/hydra_logging: binpick
  - override hydra/help: binpick

seed: 0                        # every attempt's OMPL seed is derived from this and the attempt's keys
output_root: outputs           # the sweep lands in <output_root>/<sweep id>/: a folder (made absolute) or a
                               # pyarrow.fs URI (s3://bucket/prefix, gs://..., hdfs://...); docs/robustness.md
storage_timeout: 30            # s: an object-store output_root that does not answer by then is one line
scan: null                     # scan configuration to plan from (null: the cell's first)
store_waypoints: false         # keep every path's waypoints in the shards (replay, drawing, re-checks)
report: true                   # build <sweep>/report.html at the end (python -m results.report <sweep> does it later)

weights:                       # cost J = alpha*phi3 (path length) + beta*phi4 (planning effort) + delta*phi5 (execution time)
  alpha: 1.0
  beta: 1.0
  delta: 1.0
  phi4: checks                 # planning effort = collision checks (deterministic: same seed, same cost and
                               # ranking); `time` = OMPL's wall-clock planning time (the thesis's; varies run to run)

sweep:                         # (the grid is the sweep preset's, conf/sweep/; these are the driver's limits)
  max_attempts: 10000000       # a larger sweep is refused before anything is built (22 x thesis_bin)
  max_memory_gb: null          # the driver's estimated memory above this is refused (null: half of the RAM)
  dry_run: false               # true (or --dry-run): print the sweep's size and time estimate, then exit
  region_overrides: {}         # per region, keys replacing its own (a preset's are merged over this)

reduce:
  allow_partial: false         # true: reduce a sweep with missing shards anyway (the map is labelled partial=true)

hydra:
  output_subdir: null
  run:
    dir: .
  sweep:                       # -m multirun: Hydra's own bookkeeping only; each sweep still lands in output_root
    dir: ${output_root}/.multirun
    subdir: ${hydra.job.num}
  job:
    chdir: false
