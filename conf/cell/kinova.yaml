# A Kinova Jaco2 (three continuous joints) from a MoveIt config package: its xacro URDF (expanded by the xacro
# package), SRDF and joint_limits.yaml. Stand-alone (no `defaults:`); every field is spelled out.
name: kinova_cell
robot:
  urdf: null                   # the config package's (its .setup_assistant: config/kinova_jaco2.urdf.xacro)
  srdf: null                   # the config package's config/kinova_jaco2.srdf
  package_dirs: []
  moveit_config: conf/robots/kinova_jaco2_moveit_config
  xacro_args: {}               # over the .setup_assistant's mount_height:=0.0
  joint_limits: null           # the config package's config/joint_limits.yaml
  base_frame: base
  tip_frame: j2s6s200_end_effector
  ik: numeric
  ik_seeds: 24
  group: arm                   # the SRDF's chain base -> j2s6s200_end_effector
  joints: null
  chain: null
  locked: {}
  locked_state: null
  projection: null
  limits:
    velocity: null             # joint_limits.yaml's
    acceleration: 1.0          # MoveIt's default, for joint 6 (joint_limits.yaml gives it none)
    velocity_scaling: null     # joint_limits.yaml's default_velocity_scaling_factor (0.5)
    acceleration_scaling: null # joint_limits.yaml's default_acceleration_scaling_factor (0.8)
    joints: {}
tool:
  parts: []
  tcp: {xyz: [0.0, 0.0, 0.08], rpy: [0.0, 0.0, 0.0]}  # 3 cm beyond the fingertips, along the approach
obstacles:
  - {name: table, type: box, size: [1.2, 1.2, 0.04], xyz: [0.3, 0.0, -0.021]}
scene: null
bin:
  enabled: true
  center: [0.45, 0.0, 0.01]    # on the table, in front of the robot
  yaw: 0.0
  inner: [0.26, 0.36]
  wall_height: 0.10
  wall_thickness: 0.01
  floor_thickness: 0.01
  rests_on: null               # the body the bin stands on, if it may overlap it (e.g. table)
scan_configurations:
  ready: ready                 # the SRDF group state: TCP 0.36 m over the bin centre, pointing down
acm: {samples: 2000, seed: 0}
