"""``<root>/run.json``, the record of a sweep's invocations (wall time, chunks computed and reused, nodes)."""

from __future__ import annotations

import json
import os
import socket
import time

from binpick_core.files import Storage


class RunLog:
    """``<root>/run.json``: this invocation's numbers at the top level, plus every invocation of the sweep (the
    segments of a resumed sweep) and their total. Rewritten atomically after every chunk, so a killed run still
    leaves the time it spent; the sweep lock keeps two drivers from dropping each other's entries."""

    def __init__(self, root: str, attempts: int, reused: int, t0: float):
        self.storage = Storage(root)
        try:
            self.earlier = list(json.loads(self.storage.read_bytes("run.json") or b"{}").get("invocations") or [])
        except (OSError, ValueError, AttributeError):
            self.earlier = []
        self.t0 = t0
        self.entry = {"started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(self.t0)), "wall_time_s": 0.0,
                      "attempts": attempts, "computed_chunks": 0, "reused_chunks": reused, "nodes": [],
                      "pid": os.getpid(), "host": socket.gethostname(), "status": "running"}

    def update(self, **fields) -> None:
        self.entry.update(fields, wall_time_s=round(time.time() - self.t0, 3))
        data = {**self.entry, "invocations": self.earlier + [self.entry], "total_wall_time_s": round(self.total, 3)}
        self.storage.write_text("run.json", json.dumps(data, indent=2))

    @property
    def total(self) -> float:
        return sum(r["wall_time_s"] for r in self.earlier + [self.entry])
