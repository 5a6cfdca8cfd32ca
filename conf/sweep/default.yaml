# The embedded default: a real, small bin map (7 x 10 points x 27 orientations = 1890 test grasps, 2 repetitions,
# RRTConnect + path length, 2 s per attempt). A few minutes on 2 cores.
planners: [RRTConnect]
objectives: [length]
regions: [bin]
repetitions: 2
chunk_size: 45
resume: true
region_overrides:
  bin: {counts: [7, 10]}
time_limit: 2.0
