# @package _global_
sweep:
  objectives: [work]
