"""The one atomic writer: a file is either whole under its final name or absent.

Written to a temporary name in the target folder, flushed to disk, then renamed (``os.replace`` is atomic on
POSIX), so a crash, Ctrl-C or full disk never leaves a half-written shard, map, cache or log under the real name.
The file follows the umask like any other (``mkstemp`` alone would make it 0600).
"""

from __future__ import annotations

import os
import tempfile
from typing import Callable, IO


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: str | os.PathLike, write: Callable[[IO], None], *, text: bool = False) -> str:
    """Call ``write(f)`` on a temporary file beside ``path`` and rename it to ``path``; returns ``path``."""
    path = os.fspath(path)
    folder = os.path.dirname(path) or "."
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".part-", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "w" if text else "wb", **({"encoding": "utf-8"} if text else {})) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_text_atomic(path: str | os.PathLike, text: str) -> str:
    return write_atomic(path, lambda f: f.write(text), text=True)
