"""Signals of the driver: SIGTERM (what cluster schedulers send) and SIGINT raise in the main thread and are
remembered, so every interruption ends as ``terminated (SIGTERM):`` (exit 143) or ``interrupted:`` (exit 130),
whichever code (ours, Ray's, Hydra's) the signal reached first. Light on imports: ``python -m sweep`` installs the
handlers before anything heavy is loaded.
"""

from __future__ import annotations

import signal
import threading


class Terminated(KeyboardInterrupt):
    """SIGTERM (what cluster schedulers send): the same path as Ctrl-C, exit 143."""


_SIGNALS = {"installed": False, "received": None}


def install_sigterm() -> None:
    """Make SIGTERM raise :class:`Terminated` in the main thread, and remember which signal came (``ray.init``
    replaces the handlers: call again after it)."""
    if threading.current_thread() is not threading.main_thread():
        return
    signal.signal(signal.SIGTERM, raise_signal_exception)
    signal.signal(signal.SIGINT, raise_signal_exception)
    _SIGNALS["installed"] = True


def raise_signal_exception(signum, frame=None):
    """The handler: remember the signal, raise :class:`Terminated` (SIGTERM) or ``KeyboardInterrupt``."""
    _SIGNALS["received"] = signum
    raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


def terminated(e: BaseException) -> bool:
    """Whether an interruption is SIGTERM's: Ray's code may turn the signal into its own plain
    ``KeyboardInterrupt`` (inside ``ray.wait``), so the signal that came decides, not the exception's type."""
    return isinstance(e, Terminated) or _SIGNALS["received"] == signal.SIGTERM


def interrupt_if_signalled() -> None:
    """A signal can reach Ray's own code first (``ray.wait``/``ray.get`` cancelling the tasks): the error Ray then
    raises is the interruption, not a failed chunk."""
    if _SIGNALS["received"] is not None:
        raise (Terminated if _SIGNALS["received"] == signal.SIGTERM else KeyboardInterrupt)() from None


def signalled() -> bool:
    """Whether SIGINT or SIGTERM arrived (whatever became of the exception it raised)."""
    return _SIGNALS["received"] is not None


def signals_installed() -> bool:
    return _SIGNALS["installed"]
