# @package _global_
sweep:
  planners: [RRT]
