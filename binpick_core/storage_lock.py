"""One driver per sweep folder, on a local disk (``flock``) or an object store (a lock object with a
heartbeat): :class:`SweepLock`, beside :class:`binpick_core.files.Storage` that it locks."""

from __future__ import annotations

import fcntl
import json
import os
import socket
import threading
import time

from binpick_core import BinpickError
from binpick_core.files import Storage
from binpick_core.log import warn

LOCK_NAME = ".lock"
LOCK_OBJECT = ".lock.json"  # the advisory lock of a sweep on an object store
HEARTBEAT_S = 30.0  # its holder rewrites it this often
STALE_S = 120.0  # a lock not rewritten for this long is a dead driver's: taken over
SETTLE_S = 1.0  # between writing the lock object and reading it back (see SweepLock)


class SweepLock:
    """One driver per sweep. A second driver refuses at once instead of waiting: it would only reuse what the
    first computes, and a scheduler slot blocked on a lock for hours is worse than a clear line.

    Local and NFS folders: an exclusive ``flock`` on ``<root>/.lock``; the kernel drops it when the process dies, so
    a killed driver never leaves a stale lock.

    Object stores (``s3://``, ``gs://``, ...) have no lock primitive: an advisory lock object ``<root>/.lock.json``
    (token, owner, host, pid, start, heartbeat) that the holder rewrites every ``heartbeat`` s. A driver that finds
    one whose heartbeat is younger than ``stale`` s refuses; an older one is a dead driver's and is taken over with
    a warning line. After writing its own, a driver waits ``settle`` s and reads it back: if another driver's
    token is there, the other one was last and this one refuses. Both go on only if one driver's read and write
    of the lock are more than ``settle`` apart while the other's fall in between (normally one round trip, ms,
    against 1 s) — or if the clocks of the two hosts differ by more than ``stale``. That race is accepted: shards
    are deterministic, written whole and identity-checked, so its worst case is duplicated work (and one
    invocation missing in run.json), never a wrong map."""

    def __init__(self, storage: Storage, sweep_id: str, heartbeat: float = HEARTBEAT_S, stale: float = STALE_S,
                 settle: float = SETTLE_S):
        self.fd, self.storage, self.sweep_id = None, storage, sweep_id
        self._stop, self._thread = threading.Event(), None
        if storage.local:
            self._flock()
        else:
            self._take_object(heartbeat, stale, settle)

    def _refuse(self, holder: str):
        raise BinpickError(f"sweep {self.sweep_id} in {self.storage.label()} is being run by another driver "
                           f"({holder}); wait for it to finish or stop it, then rerun (nothing was changed)")

    def _flock(self) -> None:
        fd = os.open(self.storage.path(LOCK_NAME), os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            self._refuse(holder)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()} since "
                      f"{time.strftime('%H:%M:%S', time.gmtime())} UTC".encode(), 0)
        self.fd = fd

    # ---- object stores ----------------------------------------------------------------------------------
    def _read_object(self) -> dict | None:
        try:
            info = json.loads(self.storage.read_bytes(LOCK_OBJECT) or b"null")
        except ValueError:
            return None  # a damaged lock object locks nothing
        return info if isinstance(info, dict) and "token" in info else None

    @staticmethod
    def _holder(info: dict) -> str:
        age = time.time() - float(info.get("heartbeat", 0))
        return (f"pid {info.get('pid')} of {info.get('owner')} on {info.get('host')} since {info.get('started')}, "
                f"last heartbeat {age:.0f} s ago")

    def _take_object(self, heartbeat: float, stale: float, settle: float) -> None:
        import getpass
        import uuid
        other = self._read_object()
        if other is not None:
            if time.time() - float(other.get("heartbeat", 0)) < stale:
                self._refuse(f"{self._holder(other)}; a lock object not renewed for {stale:g} s is taken over")
            warn(f"taking over the stale lock of sweep {self.sweep_id} ({self._holder(other)})")
        self.info = {"token": uuid.uuid4().hex, "owner": getpass.getuser(), "host": socket.gethostname(),
                     "pid": os.getpid(), "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
        self._write_object()
        try:
            time.sleep(settle)
            back = self._read_object()
        except BaseException:  # Ctrl-C, SIGTERM: leave no lock behind
            self._delete_own()
            raise
        if back is None or back["token"] != self.info["token"]:
            self._refuse(self._holder(back) if back else "it removed the lock object just now")
        self._thread = threading.Thread(target=self._beat, args=(heartbeat,), daemon=True, name="sweep-lock")
        self._thread.start()

    def _write_object(self) -> None:
        self.storage.write_text(LOCK_OBJECT, json.dumps({**self.info, "heartbeat": time.time()}))

    def _beat(self, heartbeat: float) -> None:
        while not self._stop.wait(heartbeat):
            try:
                now = self._read_object()
                if now is not None and now["token"] != self.info["token"]:
                    warn(f"another driver took over the lock of sweep {self.sweep_id} ({self._holder(now)}); both "
                         f"compute chunks now (the shards stay valid)")
                    return
                self._write_object()
            except Exception:  # a failed heartbeat is retried at the next one; the sweep goes on
                pass

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self._thread = None
            self._delete_own()

    def _delete_own(self) -> None:
        try:
            now = self._read_object()
            if now is not None and now["token"] == self.info["token"]:
                self.storage.delete(LOCK_OBJECT)
        except Exception:
            pass  # left behind, it goes stale
