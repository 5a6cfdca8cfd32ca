# binpick sweep configuration. `python -m sweep` runs the embedded default (a small real bin map).
# Override anything on the command line: `python -m sweep planner=RRTConnect objective=clearance sweep=tiny`.
defaults:
  - cell: sintef_ur5
  - sweep: default
  - ray: local
  - region: null      # region=bin|voxel_right|voxel_left|workspace selects one region
  - planner: null     # planner=RRTConnect selects one planner
  - objective: null   # objective=clearance selects one objective
  - _self_
  - override hydra/job_logging: disabled
  - override hydra/hydra_logging: disabled
  - override hydra/help: binpick

seed: 0                        # every attempt's OMPL seed is derived from this and the attempt's keys
output_root: outputs           # the sweep lands in <output_root>/<sweep id>/: a folder (made absolute) or a
                               # pyarrow.fs URI (s3://bucket/prefix, gs://..., hdfs://...); docs/robustness.md
scan: null                     # scan configuration to plan from (null: the cell's first)
store_waypoints: false         # keep every path's waypoints in the shards (replay, drawing, re-checks)
report: true                   # build <sweep>/report.html at the end (python -m results.report <sweep> does it later)

planning:
  resolution: 0.03             # rad, OMPL discrete motion-validation segment (fraction = resolution / max extent)
  motion_check_mm: 0.0         # > 0: swept-distance motion validation instead of `resolution`
  certify: true                # certify every returned path continuously (docs/certification.md)
  dense_check_mm: 5.0          # (certify=false) dense re-check of every returned path: max robot point motion between checks
  repair_check_mm: 5.0         # failing the re-check -> re-simplify / re-plan with swept checks (0: path_invalid)
  simplify: true               # simplify as MoveIt does (to convergence: reproducible)
  simplify_time_cap: 30.0      # s, guard only
  min_waypoints: 10            # MoveIt's minimum_waypoint_count
  path_clearance: true         # record the minimum clearance along each path
  checker: filtered            # exact | filtered (exact filter in front of coal, same verdicts; docs/performance.md)
  per_motion: true             # with checker=filtered: one validator call per motion (not for the KPIECE family)

weights:                       # cost J = alpha*phi3 (path length) + beta*phi4 (planning effort) + delta*phi5 (execution time)
  alpha: 1.0
  beta: 1.0
  delta: 1.0
  phi4: checks                 # planning effort = collision checks (deterministic: same seed, same cost and
                               # ranking); `time` = OMPL's wall-clock planning time (the thesis's; varies run to run)

reduce:
  allow_partial: false         # true: reduce a sweep with missing shards anyway (the map is labelled partial=true)

regions:                       # named test-grasp regions; sweep.regions picks among them
  bin:                         # the bin of the cell, 14 x 20 points (seed §7.5.1) x 27 orientations
    type: bin
    counts: [14, 20]
    height: 0.035              # grasp points this far above the inner bottom
    orientations: {tilt_deg: 30, tilts: 3, spins_deg: [0, 120, 240]}
  voxel_right:                 # seed §7.3: 1 m voxel with the base at a corner, 6 x 6 x 11, z from 0 to -1
    type: boxes
    boxes:
      - {lo: [0.0, -1.0, -1.0], hi: [1.0, 0.0, 0.0], counts: [6, 6, 11], index_offset: [0, 0, 0]}
    orientations: {tilt_deg: 30, tilts: 3, spins_deg: [0, 120, 240]}
  voxel_left:
    type: boxes
    boxes:
      - {lo: [0.0, 0.0, -1.0], hi: [1.0, 1.0, 0.0], counts: [6, 6, 11], index_offset: [0, 5, 0]}
    orientations: {tilt_deg: 30, tilts: 3, spins_deg: [0, 120, 240]}
  workspace:                   # both voxels; they share the column y = 0 (merged by the reducer, §7.3.5.4)
    type: boxes
    boxes:
      - {lo: [0.0, -1.0, -1.0], hi: [1.0, 0.0, 0.0], counts: [6, 6, 11], index_offset: [0, 0, 0]}
      - {lo: [0.0, 0.0, -1.0], hi: [1.0, 1.0, 0.0], counts: [6, 6, 11], index_offset: [0, 5, 0]}
    orientations: {tilt_deg: 30, tilts: 3, spins_deg: [0, 120, 240]}

hydra:
  output_subdir: null
  run:
    dir: .
  sweep:                       # -m multirun: Hydra's own bookkeeping only; each sweep still lands in output_root
    dir: ${output_root}/.multirun
    subdir: ${hydra.job.num}
  job:
    chdir: false
