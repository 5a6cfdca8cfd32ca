# CI / smoke test: 2 x 3 bin points x 18 orientations = 108 test grasps, 2 repetitions, 2 s per attempt.
planners: [RRTConnect]
objectives: [length]
regions: [bin]
repetitions: 2
chunk_size: 12
resume: true
region_overrides:
  bin: {counts: [2, 3], orientations: {tilt_deg: 30, tilts: 3, spins_deg: [0, 180]}}
time_limit: 2.0
