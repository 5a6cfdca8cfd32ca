# @package _global_
sweep:
  regions: [workspace]
