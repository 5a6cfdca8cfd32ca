"""Collision: the exact checker, the allowed-collision matrix, the exact filter (sphere covers, compiled kernels,
joint-grid tables) and the continuous path certificate."""
