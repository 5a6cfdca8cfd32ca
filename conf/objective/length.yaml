# @package _global_
sweep:
  objectives: [length]
