# @package _global_
sweep:
  planners: [SBL]
