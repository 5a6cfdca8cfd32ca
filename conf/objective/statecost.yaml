# @package _global_
sweep:
  objectives: [statecost]
