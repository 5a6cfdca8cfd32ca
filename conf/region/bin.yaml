# @package _global_
sweep:
  regions: [bin]
