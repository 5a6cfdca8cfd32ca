# @package _global_
sweep:
  planners: [BKPIECE1]
