"""Signals of the driver: SIGTERM (what cluster schedulers send) and SIGINT raise in the main thread and are
remembered, so every interruption ends as ``terminated (SIGTERM):`` (exit 143) or ``interrupted:`` (exit 130),
whichever code (ours, Ray's, Hydra's) the signal reached first. Light on imports: ``python -m sweep`` installs the
handlers before anything heavy is loaded.
"""

from __future__ import annotations

import os
import signal
import sys
import threading

from binpick_core.log import warn


class Terminated(KeyboardInterrupt):
    """SIGTERM (what cluster schedulers send): the same path as Ctrl-C, exit 143."""


_SIGNALS = {"installed": False, "received": None, "reported": False}
# s: after the first signal, the longest the way out (cancelling Ray's tasks, ray.shutdown, the interpreter's exit
# handlers) may take before the process leaves anyway with its code (1 Ctrl-C run in 80 hung in Ray's shutdown)
EXIT_GRACE_S = 20.0


def install_sigterm() -> None:
    """Make SIGTERM raise :class:`Terminated` in the main thread, and remember which signal came (``ray.init``
    replaces the handlers: call again after it)."""
    if threading.current_thread() is not threading.main_thread():
        return
    signal.signal(signal.SIGTERM, raise_signal_exception)
    signal.signal(signal.SIGINT, raise_signal_exception)
    _SIGNALS["installed"] = True


def raise_signal_exception(signum, frame=None):
    """The handler: remember the signal, bound the way out (:func:`exit_watchdog`), raise :class:`Terminated`
    (SIGTERM) or ``KeyboardInterrupt``."""
    if _SIGNALS["received"] is None:
        exit_watchdog(signum)
    _SIGNALS["received"] = signum
    raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


def exit_code(signum: int) -> int:
    return 143 if signum == signal.SIGTERM else 130


def interrupted_line(term: bool, root: str | None = None) -> str:
    """The one line of an interrupted run (``root``: its output root, never the URI's query)."""
    where = root.partition("?")[0] if root else "the output root"
    what = "terminated (SIGTERM)" if term else "interrupted"
    return f"{what}: complete shards are kept in {where}; rerun the same command to resume"


def report(line: str) -> None:
    """Print the interruption's line (once: the watchdog does not repeat it)."""
    print(f"\n{line}", file=sys.stderr, flush=True)
    _SIGNALS["reported"] = True


def exit_watchdog(signum: int, seconds: float | None = None) -> threading.Timer:
    """A daemon timer: if the process is still alive ``seconds`` after the signal, it leaves with the signal's
    exit code (and its line, if not yet printed). Under ``python -X faulthandler`` it first prints every thread's
    stack: where the way out hung."""
    seconds = EXIT_GRACE_S if seconds is None else seconds

    def leave():
        import faulthandler
        if faulthandler.is_enabled():
            faulthandler.dump_traceback(all_threads=True)
        if not _SIGNALS["reported"]:
            report(interrupted_line(signum == signal.SIGTERM))
        warn(f"shutdown did not finish within {seconds:g} s of the signal; left without it")
        sys.stdout.flush()
        os._exit(exit_code(signum))
    timer = threading.Timer(seconds, leave)
    timer.daemon = True
    timer.start()
    return timer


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
