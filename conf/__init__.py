"""binpick's Hydra config tree, shipped inside the installed package and found as ``pkg://conf``."""
