"""The report's figures and tables, kept for the map they were drawn from: a rerun with no work left rebuilds
the same map, and redrawing it was most of the rerun (16.3 of 19.8 s on `sweep=tiny`, docs/performance.md).

An entry is what one ``_Report.run`` call made: its artifact, the HTML it added and the asset files it wrote.
Entries live in ``<assets>/.cache/<key>/``; the key hashes everything they are a function of — the map's bytes,
config.json, the sweep root, the report's options, the code of ``binpick_core``, ``tasks`` and ``results`` and
the plotting libraries' versions — so a new map, config or code is a new folder (the old one is removed). Each
entry records the sha256 of its own pickle (in ``index.json``) and of every file it names: an entry or file that
fails either is made afresh, never trusted.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import shutil
from pathlib import Path

from binpick_core.files import CORE, source_hash, version_stamp, write_atomic, write_text_atomic

INDEX = "index.json"
LIBRARIES = ("matplotlib", "numpy", "pyarrow", "meshcat")


def report_key(root: str, options: dict) -> str:
    """16 hex digits naming what the report of the sweep in ``root`` is a function of (module doc)."""
    h = hashlib.sha256()
    for name in ("map.parquet", "config.json"):
        p = os.path.join(root, name)
        h.update(name.encode() + b"\0" + (_sha256(p).encode() if os.path.isfile(p) else b"absent"))
    h.update(json.dumps([os.path.abspath(root), options], sort_keys=True, default=str).encode())
    here = Path(__file__).resolve().parent
    h.update(source_hash([CORE, CORE.parent / "tasks", here]).encode())
    h.update(version_stamp(LIBRARIES).encode())
    return h.hexdigest()[:16]


class ReportCache:
    def __init__(self, assets: str, key: str):
        self.assets = Path(assets)
        self.dir = self.assets / ".cache" / key
        for old in (self.assets / ".cache").glob("*"):  # another map's, config's or code's: never read again
            if old != self.dir:
                shutil.rmtree(old, ignore_errors=True)
        try:
            self.index = json.loads((self.dir / INDEX).read_text())
        except (OSError, ValueError):
            self.index = {}
        if not isinstance(self.index, dict):
            self.index = {}

    def files(self) -> dict[str, int]:
        """The asset files (path in the assets -> mtime): what a run call wrote is what changed."""
        return {p.relative_to(self.assets).as_posix(): p.stat().st_mtime_ns for p in self.assets.rglob("*")
                if p.is_file() and ".cache" not in p.relative_to(self.assets).parts}

    def get(self, title: str):
        """(artifact, HTML parts) made for ``title`` with this key, or None if absent or unproven."""
        e = self.index.get(title)
        try:
            blob = (self.dir / e["entry"]).read_bytes()
            if hashlib.sha256(blob).hexdigest() != e["sha256"]:
                return None
            if any(_sha256(self.assets / n) != d for n, d in e["files"].items()):
                return None
            artifact, parts = pickle.loads(blob)
        except Exception:  # noqa: BLE001 - absent, damaged or of other code: made afresh
            return None
        return artifact, parts

    def put(self, title: str, artifact, parts: list, before: dict[str, int]) -> None:
        """Keep what a run call made (``before``: :meth:`files` before the call)."""
        try:
            blob = pickle.dumps((artifact, parts))
            name = hashlib.sha256(title.encode()).hexdigest()[:16] + ".pkl"
            write_atomic(self.dir / name, lambda f: f.write(blob))
            wrote = [n for n, t in self.files().items() if before.get(n) != t and n != "report.json"]
            self.index[title] = {"entry": name, "sha256": hashlib.sha256(blob).hexdigest(),
                                 "files": {n: _sha256(self.assets / n) for n in wrote}}
            write_text_atomic(self.dir / INDEX, json.dumps(self.index, indent=1, sort_keys=True))
        except Exception:  # noqa: BLE001 - an artifact that does not pickle, a full disk: not kept, drawn next time
            pass


def _sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
