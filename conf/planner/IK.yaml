# @package _global_
# IK-only map (seed Alg. 2): success iff a collision-free IK branch exists; no path planning.
sweep:
  planners: [IK]
  objectives: [length]
  repetitions: 1
