# A Franka Panda picking from a bin on its own table. Stand-alone: it inherits nothing from the thesis cell and
# states what differs from the schema's defaults (`_schema`, binpick_core/cell/schema.py, registered by
# tasks/config.py; `--cfg job` shows every field, and any of them overrides without `+`). The hand (URDF meshes)
# is the tool; only the arm group is planned, the fingers stay open.
defaults:
  - _schema
  - _self_
name: panda_cell
robot:
  urdf: package://example-robot-data/robots/panda_description/urdf/panda.urdf
  srdf: package://example-robot-data/robots/panda_description/srdf/panda.srdf  # groups, states, disable_collisions
  base_frame: panda_link0
  tip_frame: panda_hand_tcp    # between the fingertips (the URDF's TCP frame)
  ik: numeric                  # no analytic solver for a 7-joint arm: damped least squares from many seeds
  ik_seeds: 24
  group: arm                   # the SRDF's 7-joint arm group (panda_joint1..7)
  locked: {panda_finger_joint1: 0.04, panda_finger_joint2: 0.04}  # fingers open [m]
  limits:
    velocity_scaling: 1.0
    acceleration_scaling: 1.0
tool:
  parts:                       # a wrist camera (mesh) on the hand; the TCP is the tip frame itself
    - {name: hand_camera, type: mesh, file: conf/cell/meshes/hand_camera.stl, link: panda_hand,
       xyz: [0.0, 0.075, 0.03]}
obstacles:
  - {name: table, type: box, size: [1.2, 1.2, 0.04], xyz: [0.3, 0.0, -0.021]}
  - {name: pillar, type: mesh, file: conf/cell/meshes/pillar.stl, xyz: [-0.35, 0.35, 0.45]}  # a mesh obstacle
bin:
  enabled: true
  center: [0.5, 0.0, 0.01]     # on the table, in front of the robot
scan_configurations:
  ready: default               # the SRDF group state "default": hand down, ~0.49 m over the table
acm: {samples: 2000, seed: 0}
