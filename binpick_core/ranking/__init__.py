"""Ranking a detector's grasps with a map: the ranker, grasp io, the goal check, the synthetic detector."""
