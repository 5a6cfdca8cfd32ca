# @package _global_
sweep:
  planners: [FMT]
