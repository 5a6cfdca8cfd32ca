"""Planning one attempt: the planner table and settings, IK, objectives, path metrics, SBL."""
