# A Kinova Jaco2 (three continuous joints) from a MoveIt config package: its xacro URDF (expanded by the xacro
# package), SRDF and joint_limits.yaml (URDF, SRDF and limits: the config package's; its default velocity and
# acceleration scaling 0.5 and 0.8). Stand-alone: it states what differs from the schema's defaults (`_schema`,
# binpick_core/cell/schema.py, registered by tasks/config.py), which `--cfg job` shows in full.
defaults:
  - _schema
  - _self_
name: kinova_cell
robot:
  moveit_config: conf/robots/kinova_jaco2_moveit_config
  base_frame: base
  tip_frame: j2s6s200_end_effector
  ik: numeric
  ik_seeds: 24
  group: arm                   # the SRDF's chain base -> j2s6s200_end_effector
tool:
  tcp: {xyz: [0.0, 0.0, 0.08], rpy: [0.0, 0.0, 0.0]}  # 3 cm beyond the fingertips, along the approach
obstacles:
  - {name: table, type: box, size: [1.2, 1.2, 0.04], xyz: [0.3, 0.0, -0.021]}
bin:
  enabled: true
  center: [0.45, 0.0, 0.01]    # on the table, in front of the robot
scan_configurations:
  ready: ready                 # the SRDF group state: TCP 0.36 m over the bin centre, pointing down
acm: {samples: 2000, seed: 0}
