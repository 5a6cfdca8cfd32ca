"""What every ``python -m results.*`` command does with bad input: one line naming the problem, exit code 2."""

from __future__ import annotations

import sys

from binpick_core import BinpickError


def run_checked(run, args):
    """``(run(args), 0)``, or ``(None, 2)`` after printing ``error: <message>`` for a BinpickError."""
    try:
        return run(args), 0
    except BinpickError as e:
        print(f"error: {e}", file=sys.stderr)
        return None, 2
