# @package _global_
sweep:
  planners: [KPIECE1]
