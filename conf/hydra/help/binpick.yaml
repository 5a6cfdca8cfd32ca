# `python -m sweep --help`: what binpick is and how to drive it (Hydra's own flags follow at the end).
app_name: binpick
header: |
  binpick: path-reachability maps for bin picking under end-effector geometric constraints.
  For every test grasp of the chosen regions: IK, a collision-free OMPL path from the scan configuration,
  its length and execution time; repeated, OR-saturated and averaged into <output_root>/<sweep id>/map.parquet.
footer: |
  Examples:
    python -m sweep                                     # the default bin map (~2 min on 2 cores)
    python -m sweep sweep=tiny planner=RRTConnect objective=clearance
    python -m sweep sweep=thesis_bin ray.address=auto  # on a Ray cluster
    python -m sweep --cfg job                           # print the resolved configuration, run nothing
  Reference: docs/configuration.md. Results: python -m results.report <sweep dir>.
template: |
  ${hydra.help.header}
  Usage: python -m sweep [group=option ...] [key=value ...]

  Config groups (pick one option each):
  $APP_CONFIG_GROUPS
  Hydra flags:
  $FLAGS_HELP
  ${hydra.help.footer}
