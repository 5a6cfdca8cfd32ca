# @package _global_
sweep:
  planners: [BITstar]
