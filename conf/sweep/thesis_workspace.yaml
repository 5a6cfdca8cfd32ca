# @package _global_
# Seed §7.3: both 1 m voxels (6 x 6 x 11 points each, sharing the column y = 0) x 27 orientations, in the thesis's
# planning scene (no bin, no table). The IK-only map (Alg. 2) and path reachability with LBKPIECE1 + path length,
# 5 repetitions, 5 s per attempt (Alg. 3), in one grid.
defaults:
  - override /cell: no_bin
sweep:
  planners: [IK, LBKPIECE1]
  objectives: [length]
  regions: [workspace]
  repetitions: 5
  chunk_size: 99
  resume: true
  time_limit: 5.0
