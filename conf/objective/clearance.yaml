# @package _global_
sweep:
  objectives: [clearance]
