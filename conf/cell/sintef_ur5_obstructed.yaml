# The thesis cell with the Kinect's post and arm moved over the bin's near edge (docs/ranking.md, "A cell where
# the goal check is not enough"): the arm, a 6 cm beam 0.47-0.53 m above the base, crosses the bin's near edge
# (x = 0.38 m) between the scan configuration's forearm (~0.6 m there) and the bin. Grasps whose every free IK
# branch puts the forearm under the beam have a collision-free goal the planner cannot reach from the scan
# configuration (the forearm must pass the beam's free end): there the goal check says reachable and the map knows
# better. Measured: of 120 held-out poses 67 have a free goal, 27 of those were reached in 2 s.
defaults:
  - sintef_ur5
  - _self_
name: sintef_ur5_obstructed
obstacles:                     # the thesis cell's list with the Kinect post and arm moved (a list replaces the inherited one)
  - {name: pedestal, type: cylinder, radius: 0.11, length: 0.80, xyz: [0.0, 0.0, -0.4001]}
  - {name: kinect_post, type: box, size: [0.08, 0.08, 1.00], xyz: [0.38, 0.36, 0.40],
     touches: [table]}  # it stands through the table top, clamped to it
  - {name: kinect_arm, type: box, size: [0.06, 0.66, 0.06], xyz: [0.38, 0.05, 0.50],
     touches: [kinect_post]}  # its end is fastened inside the post
  - {name: table, type: box, size: [0.80, 1.20, 0.04], xyz: [0.65, 0.0, -0.065]}
