# @package _global_
sweep:
  planners: [InformedRRTstar]
