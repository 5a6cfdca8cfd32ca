# The thesis's planning scene: no bin and no table (it left them out and named that as future work).
defaults:
  - sintef_ur5
  - _self_
name: sintef_ur5_no_bin
bin: {enabled: false}
obstacles:                     # the thesis cell's list without the table (a list replaces the inherited one)
  - {name: pedestal, type: cylinder, radius: 0.11, length: 0.80, xyz: [0.0, 0.0, -0.4001]}
  - {name: kinect_post, type: box, size: [0.08, 0.08, 1.80], xyz: [-0.45, 0.55, 0.10]}
  - {name: kinect_arm, type: box, size: [0.50, 0.06, 0.06], xyz: [-0.20, 0.55, 0.97],
     touches: [kinect_post]}  # its end is fastened inside the post
