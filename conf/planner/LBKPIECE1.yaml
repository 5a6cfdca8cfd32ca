# @package _global_
sweep:
  planners: [LBKPIECE1]
