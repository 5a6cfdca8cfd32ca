"""The project's one voice on the console: warnings, errors and progress notes go through :mod:`logging` under the
``binpick`` logger, in one format — ``warning: <what>; <what to do>``, ``error: <field or file>: <cause and fix>``,
notes as they are — to standard error. Results (the map's summary, paths) go to standard output; the progress
bar is tqdm's.

The handler writes to the ``sys.stderr`` of the moment (a test's capture, a notebook's cell) rather than to the
stream of the interpreter's start, and is installed on import, so a library user sees the same lines as the
command line. ``logging.getLogger("binpick").setLevel(logging.WARNING)`` silences the notes."""

from __future__ import annotations

import logging
import sys

PREFIX = {logging.WARNING: "warning: ", logging.ERROR: "error: "}


class _Stderr(logging.Handler):
    def emit(self, record: logging.LogRecord) -> None:
        try:
            sys.stderr.write(PREFIX.get(record.levelno, "") + record.getMessage() + "\n")
            sys.stderr.flush()
        except Exception:  # noqa: BLE001 - logging must never raise (a closed stream at exit)
            self.handleError(record)


log = logging.getLogger("binpick")
if not any(isinstance(h, _Stderr) for h in log.handlers):
    log.addHandler(_Stderr())
    log.setLevel(logging.INFO)
    log.propagate = False  # the root logger's handlers (Ray's, Hydra's) would print it twice


def warn(message: str) -> None:
    """A warning line: something the user should know and can fix; the work goes on."""
    log.warning(message)


def note(message: str) -> None:
    """A progress note: what is being done and why it takes time."""
    log.info(message)


def error(message: str) -> None:
    """The one line a command ends with when it refuses (exit 2) or fails."""
    log.error(message)
