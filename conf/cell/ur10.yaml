# A UR10 in the thesis cell: same pedestal, Kinect mount, table, bin, camera housing and gripper; the robot,
# its limits and the scan configuration change. Starts from the thesis cell (Hydra composition: mappings merge
# key by key, a list given here replaces the inherited list).
defaults:
  - sintef_ur5
  - _self_
name: ur10_cell
robot:
  urdf: package://example-robot-data/robots/ur_description/urdf/ur10_joint_limited_robot.urdf
  limits:
    velocity: null             # the URDF's: base and shoulder 2.16 rad/s, elbow 3.15, wrists 3.2
    acceleration: 3.14159265   # rad/s², as the thesis cell (the URDF has none)
scan_configurations:           # tool0 where the thesis cell's north puts it (0.55 m over the bin centre, looking
  north: [-0.3029, -1.8321, 1.9656, -1.7044, -1.5708, -0.3029]  # down): the UR10's analytic IK branch nearest it

