# @package _global_
sweep:
  regions: [voxel_left]
