# @package _global_
# Seed §7.3.4: the middle level of the right voxel (6 x 6 points, z = -0.5) x 27 orientations = 972 test grasps,
# 25 repetitions, LBKPIECE1 + path length, 5 s; the thesis's scene (no bin, no table).
defaults:
  - override /cell: no_bin
sweep:
  planners: [LBKPIECE1]
  objectives: [length]
  regions: [voxel_right]
  repetitions: 25
  chunk_size: 108
  resume: true
  region_overrides:
    voxel_right:
      boxes:
        - {lo: [0.0, -1.0, -0.5], hi: [1.0, 0.0, -0.5], counts: [6, 6, 1], index_offset: [0, 0, 5]}
  time_limit: 5.0
