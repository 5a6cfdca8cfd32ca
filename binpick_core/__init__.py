"""binpick_core: the domain library (cell, collision, IK, planning, metrics, grasps, map, ranking).

Pure Python on numpy / pinocchio (coal) / OMPL. It imports no Ray, Hydra or OmegaConf:
configs are turned into plain dicts/dataclasses at the edge (``sweep/``).
"""

import math
import numbers


class BinpickError(ValueError):
    """Bad input: the message names the offending field and how to fix it."""


def checked_number(value, field: str, *, integer: bool = False, minimum=None, above=None, maximum=None):
    """``value`` as a finite float (an int with ``integer``), ≥ ``minimum``, > ``above`` and ≤ ``maximum`` when
    given; anything else is one :class:`BinpickError` naming ``field``. Booleans are refused: YAML reads ``yes`` as
    True."""
    ok = (isinstance(value, numbers.Integral if integer else numbers.Real) and not isinstance(value, bool)
          and math.isfinite(value) and (minimum is None or value >= minimum) and (above is None or value > above)
          and (maximum is None or value <= maximum))
    if not ok:
        bound = " and".join(f" {op} {b}" for op, b in (("≥", minimum), (">", above), ("≤", maximum))
                            if b is not None)
        raise BinpickError(f"{field}: must be {'an integer' if integer else 'a number'}{bound}, got {value!r}")
    return int(value) if integer else float(value)


__all__ = ["BinpickError", "checked_number"]
