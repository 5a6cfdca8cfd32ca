# The thesis cell (seed = the 2019 NTNU thesis, ch. 7): our estimate of the SINTEF bin-picking cell. It states
# what differs from the schema's defaults (`_schema`: binpick_core/cell/schema.py, docs/bring-your-own-cell.md;
# no SRDF, so the ACM is sampled; all six joints planned; ik auto: analytic for the UR5; no .scene file) and the
# thesis bin, every number cited. Other cells start from this one with `defaults: [sintef_ur5, _self_]` (Hydra
# composition; a list you give replaces the whole list).
# Poses: obstacles and bin in the robot's base frame (base_link, z up); tool parts and TCP in tool0.
defaults:
  - _schema
  - _self_
name: sintef_ur5
robot:
  # The cell's UR5 (seed §1, Fig 7.1), example-robot-data's joint-limited model (±π; our choice, see README Design).
  urdf: package://example-robot-data/robots/ur_description/urdf/ur5_joint_limited_robot.urdf
  limits:
    velocity: 3.14159265       # rad/s, every joint: UR5 data sheet 180°/s (the thesis gives no value)
    acceleration: 3.14159265   # rad/s², UR5 default joint acceleration (teach pendant: 80°/s² .. 2500)
tool:
  # tool0: z out of the flange. The camera housing hangs below the flange; the L-shaped suction gripper comes
  # out of the housing's far edge and turns back towards the flange axis (seed Fig 7.3, 7.4).
  parts:
    - {name: camera_housing, type: box, size: [0.12, 0.26, 0.11], xyz: [0.0, 0.0, 0.06]}
    - {name: gripper_arm, type: box, size: [0.03, 0.03, 0.16], xyz: [0.0, 0.10, 0.195]}
    - {name: gripper_foot, type: box, size: [0.03, 0.07, 0.03], xyz: [0.0, 0.08, 0.29]}
    - {name: suction_cup, type: cylinder, radius: 0.012, length: 0.02, xyz: [0.0, 0.06, 0.315]}
  tcp: {xyz: [0.0, 0.06, 0.325], rpy: [0.0, 0.0, 0.0]}  # suction cup tip (seed Fig 7.4)
obstacles:
  # the pedestal (seed Fig 7.1 (1)), the Kinect's fastening post and arm (Fig 7.9a), the table under the bin
  # (seed §7.1.4, Fig 7.4); sizes and positions are our estimates from the photos
  - {name: pedestal, type: cylinder, radius: 0.11, length: 0.80, xyz: [0.0, 0.0, -0.4001]}
  - {name: kinect_post, type: box, size: [0.08, 0.08, 1.80], xyz: [-0.45, 0.55, 0.10]}
  - {name: kinect_arm, type: box, size: [0.50, 0.06, 0.06], xyz: [-0.20, 0.55, 0.97],
     touches: [kinect_post]}  # its end is fastened inside the post
  - {name: table, type: box, size: [0.80, 1.20, 0.04], xyz: [0.65, 0.0, -0.065]}
bin:
  enabled: true
  center: [0.55, 0.0, -0.035]  # centre of the inner bottom, base frame
  yaw: 0.0                     # about base z; bin x = short side, bin y = long side
  inner: [0.26, 0.36]          # inner bottom, short x long [m] (seed Fig 7.25)
  wall_height: 0.10
  wall_thickness: 0.01
  floor_thickness: 0.01
  rests_on: null               # the body the bin stands on, if it may overlap it (e.g. table)
scan_configurations:
  # camera ~0.55 m above the bin, looking down (seed §7.1.1: Zivid optimal range 50-60 cm)
  north: [-0.2, -1.4, 1.077, -1.248, -1.5708, -0.2]
