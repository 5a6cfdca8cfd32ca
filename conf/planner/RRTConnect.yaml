# @package _global_
sweep:
  planners: [RRTConnect]
