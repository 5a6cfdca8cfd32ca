"""What every ``python -m results.*`` command does with bad input: one line naming the problem, exit code 2."""

from __future__ import annotations

import re

from binpick_core import BinpickError
from binpick_core.log import error


def as_flags(message: str) -> str:
    """The library names its fields (``ranking.phi1_max``, ``planner=...``); on the command line the user typed
    flags (``--phi1-max``, ``--planner``)."""
    message = re.sub(r"^ranking\.(\w+):", lambda m: f"--{m.group(1).replace('_', '-')}:", message)
    return re.sub(r"\((planner|objective|region)=\.\.\.\)", r"(--\1 ...)", message)


def run_checked(run, args):
    """``(run(args), 0)``, or ``(None, 2)`` after printing ``error: <message>`` for a BinpickError or for a file
    that cannot be read or written (a missing folder, no permission, a full disk)."""
    try:
        return run(args), 0
    except BinpickError as e:
        error(as_flags(str(e)))
        return None, 2
    except OSError as e:
        error(f"{e.filename or 'a file'}: {e.strerror or e}")
        return None, 2
