# @package _global_
sweep:
  planners: [RRTstar]
