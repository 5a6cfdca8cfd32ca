"""Reachability: test grasps, the pure reducer, the map, reachability levels and bin placement."""
