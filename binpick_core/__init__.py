"""binpick_core: the domain library (cell, collision, IK, planning, metrics, grasps, map, ranking).

Pure Python on numpy / pinocchio (coal) / OMPL. It imports no Ray, Hydra or OmegaConf:
configs are turned into plain dicts/dataclasses at the edge (``sweep/``).
"""


class BinpickError(ValueError):
    """Bad input: the message names the offending field and how to fix it."""


__all__ = ["BinpickError"]
