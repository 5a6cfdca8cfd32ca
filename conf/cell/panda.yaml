# A Franka Panda picking from a bin on its own table. Stand-alone (no `defaults:`): it inherits nothing from the
# thesis cell. The hand (URDF meshes) is the tool; only the arm group is planned, the fingers stay open. Every
# field is spelled out, so that any of them can be overridden on the command line without `+`.
name: panda_cell
robot:
  urdf: package://example-robot-data/robots/panda_description/urdf/panda.urdf
  srdf: package://example-robot-data/robots/panda_description/srdf/panda.srdf  # groups, states, disable_collisions
  base_frame: panda_link0
  tip_frame: panda_hand_tcp    # between the fingertips (the URDF's TCP frame)
  ik: numeric                  # no analytic solver for a 7-joint arm: damped least squares from many seeds
  package_dirs: []
  moveit_config: null          # or a MoveIt config package: its URDF/xacro, SRDF, joint_limits.yaml
  xacro_args: {}
  joint_limits: null
  ik_seeds: 24
  group: arm                   # the SRDF's 7-joint arm group (panda_joint1..7)
  joints: null
  chain: null
  locked: {panda_finger_joint1: 0.04, panda_finger_joint2: 0.04}  # fingers open [m]
  locked_state: null
  projection: null             # KPIECE/SBL: panda_joint1, panda_joint2
  limits:
    velocity: null             # the URDF's: 2.175 rad/s (joints 1-4), 2.61 (5-7)
    acceleration: 1.0          # MoveIt's default when joint_limits.yaml gives none
    velocity_scaling: 1.0
    acceleration_scaling: 1.0
    joints: {}
tool:
  parts:                       # a wrist camera (mesh) on the hand; the TCP is the tip frame itself
    - {name: hand_camera, type: mesh, file: conf/cell/meshes/hand_camera.stl, link: panda_hand,
       xyz: [0.0, 0.075, 0.03]}
  tcp: {xyz: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, 0.0]}
obstacles:
  - {name: table, type: box, size: [1.2, 1.2, 0.04], xyz: [0.3, 0.0, -0.021]}
  - {name: pillar, type: mesh, file: conf/cell/meshes/pillar.stl, xyz: [-0.35, 0.35, 0.45]}  # a mesh obstacle
scene: null
bin:
  enabled: true
  center: [0.5, 0.0, 0.01]     # on the table, in front of the robot
  yaw: 0.0
  inner: [0.26, 0.36]
  wall_height: 0.10
  wall_thickness: 0.01
  floor_thickness: 0.01
  rests_on: null               # the body the bin stands on, if it may overlap it (e.g. table)
scan_configurations:
  ready: default               # the SRDF group state "default": hand down, ~0.49 m over the table
acm: {samples: 2000, seed: 0}
