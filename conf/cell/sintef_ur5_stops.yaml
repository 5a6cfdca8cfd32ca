# The thesis cell with two posts on the robot's stand that the shoulder cannot pass (docs/ranking.md, "A cell
# where part of the bin is closed off"): 5 cm posts 0.20 m from the base axis, up to 0.20 m above the mounting
# flange, one in front of the base (at 0°) and one behind its left side (at 110°). The shoulder's lift-joint
# housing sweeps ~0.2 m from the axis at flange height, so each post blocks a band of the base joint for every
# posture of the arm (measured: q1 in [-2.0, -1.1] and [-0.05, 0.8] rad), as mechanical axis-1 stops do; with
# the joint's ±π limits, the scan configuration (q1 = -0.2) can only turn within (-1.1, -0.05). A grasp in the
# bin's left part (y > ~0) has its shoulder-in-front IK branches (q1 > -0.05) on the left post, and its
# shoulder-behind branches (q1 < -2.0) beyond the front post: collision-free goals that no path from the scan
# configuration reaches. Reachability there is a property of the pose, not the planner's luck.
defaults:
  - sintef_ur5
  - _self_
name: sintef_ur5_stops
obstacles:                     # the thesis cell's list and the two posts (a list replaces the inherited one)
  - {name: pedestal, type: cylinder, radius: 0.11, length: 0.80, xyz: [0.0, 0.0, -0.4001]}
  - {name: kinect_post, type: box, size: [0.08, 0.08, 1.80], xyz: [-0.45, 0.55, 0.10]}
  - {name: kinect_arm, type: box, size: [0.50, 0.06, 0.06], xyz: [-0.20, 0.55, 0.97],
     touches: [kinect_post]}  # its end is fastened inside the post
  - {name: table, type: box, size: [0.80, 1.20, 0.04], xyz: [0.65, 0.0, -0.065]}
  - {name: front_stop, type: box, size: [0.05, 0.05, 1.00], xyz: [0.20, 0.0, -0.30]}      # from the floor (z = -0.8)
  - {name: left_stop, type: box, size: [0.05, 0.05, 1.00], xyz: [-0.068, 0.188, -0.30]}   # 0.20 m at 110°
