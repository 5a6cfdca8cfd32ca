"""numba's disk cache of the collision kernels, made to prove itself (docs/robustness.md, "Caches prove themselves").

numba trusts what it finds: it keys a cache index by the source file's stamp (mtime, size), so a readable file
from other code or another version swapped in is loaded as is, and a damaged one is a traceback in every worker.
Here the kernels' cache lives in a folder of its own, ``<base>/kernels-<key>``: the key hashes the kernels'
sources and the numba, llvmlite and NumPy versions (and Python's and the machine's), so other code can never
share it. A manifest (``manifest.json``) records the sha256 of every cache file once it is written
(:meth:`KernelCache.seal`); before numba may load anything (:meth:`KernelCache.open`, at the kernels' import)
every file is checked against it. A file that fails (random bytes, truncated, another kernel's file swapped in)
wipes the folder with one warning line, and numba compiles afresh; a file the manifest does not list (its
writer died before sealing) is removed, unproven. Check and seal hold an exclusive lock, as workers share the
folder.

``<base>``: ``NUMBA_CACHE_DIR`` if set, else ``~/.cache/binpick/numba`` (not ``BINPICK_CACHE``: the folder's
key already names everything the kernels depend on, so a run with a fresh cell cache does not recompile them).
"""

from __future__ import annotations

import atexit
import contextlib
import fcntl
import functools
import hashlib
import json
import os
import shutil
import sys
from pathlib import Path

from ..files import source_hash, version_stamp, write_text_atomic
from ..log import warn

MANIFEST = "manifest.json"
CACHE_SUFFIXES = (".nbi", ".nbc")  # numba's index and data files
LIBRARIES = ("numba", "llvmlite", "numpy")


def cache_key(sources) -> str:
    """16 hex digits naming the sources (by their names and contents) and the compiling libraries."""
    import platform
    sources = [Path(p).resolve() for p in sources]
    h = hashlib.sha256(source_hash(sources, root=Path(os.path.commonpath([p.parent for p in sources]))).encode())
    h.update(version_stamp(LIBRARIES).encode())
    h.update(f"{sys.version_info[:2]} {platform.machine()}".encode())
    return h.hexdigest()[:16]


def default_base() -> Path:
    return Path(os.environ.get("NUMBA_CACHE_DIR") or Path.home() / ".cache" / "binpick" / "numba")


class KernelCache:
    """The proven numba cache of the functions defined in ``sources`` (paths of their modules)."""

    def __init__(self, sources, base=None):
        self.sources = [Path(s).resolve() for s in sources]
        self.base = base
        self.seen: dict[str, tuple] = {}  # cache file -> its stat when checked (what this process did not write)
        self.opened = False

    @functools.cached_property
    def dir(self) -> Path:
        """(Hashed when first needed: importing a module that names the cache costs nothing.)"""
        return Path(self.base or default_base()) / f"kernels-{cache_key(self.sources)}"

    def files(self) -> dict[str, os.stat_result]:
        if not self.dir.is_dir():
            return {}
        return {p.relative_to(self.dir).as_posix(): p.stat() for p in self.dir.rglob("*")
                if p.suffix in CACHE_SUFFIXES and p.is_file()}

    @contextlib.contextmanager
    def _locked(self):
        self.dir.mkdir(parents=True, exist_ok=True)
        with open(self.dir.parent / f"{self.dir.name}.lock", "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)

    def _manifest(self) -> dict:
        try:
            listed = json.loads((self.dir / MANIFEST).read_text())["files"]
            return listed if isinstance(listed, dict) else {}
        except (OSError, ValueError, KeyError, TypeError):
            return {}

    def check(self) -> str | None:
        """Why the cache may not be loaded (a listed file missing or not what was written), or None. Removes the
        unlisted files (unproven: numba recompiles them)."""
        listed, present = self._manifest(), self.files()
        for name, digest in listed.items():
            if name not in present:
                return f"{Path(name).name} is missing"
            if _sha256(self.dir / name) != digest:
                return f"{Path(name).name} damaged or replaced"
        for name in set(present) - set(listed):
            (self.dir / name).unlink(missing_ok=True)
        return None

    def open(self) -> None:
        """Check the folder (wipe it with one warning line if it fails), note what is there and seal what this
        process compiles at its exit. Before any kernel is defined."""
        try:
            with self._locked():
                problem = self.check()
                if problem:
                    warn(f"numba kernel cache {self.dir}: {problem}; recompiling")
                    shutil.rmtree(self.dir, ignore_errors=True)
                    self.dir.mkdir(parents=True, exist_ok=True)
                self.seen = {n: _stamp(s) for n, s in self.files().items()}
        except OSError as e:  # an unwritable home: numba then caches nowhere and compiles in every process
            warn(f"numba kernel cache {self.dir}: {e.strerror or e}; compiling the kernels in every process")
            return
        if not self.opened:
            atexit.register(self.seal)
        self.opened = True

    def seal(self) -> None:
        """Record the sha256 of the cache files this process wrote since :meth:`open` (numba writes them after a
        successful compile, each by an atomic rename). Cheap when nothing changed."""
        if not self.opened:
            return
        now = self.files()
        changed = [n for n, s in now.items() if self.seen.get(n) != _stamp(s)]
        if not changed and set(now) == set(self.seen):
            return
        try:
            with self._locked():
                listed = {n: d for n, d in self._manifest().items() if (self.dir / n).is_file()}
                for n in changed:
                    if (self.dir / n).is_file():
                        listed[n] = _sha256(self.dir / n)
                write_text_atomic(self.dir / MANIFEST, json.dumps({"files": listed}, indent=0, sort_keys=True))
                self.seen = {n: _stamp(s) for n, s in self.files().items()}
        except OSError:
            pass  # unsealed files are removed, unproven, by the next check: a recompile, never a wrong load

    def njit(self, **options):
        """``numba.njit(cache=True, **options)`` into this cache (numba fixes a function's cache path when it is
        decorated)."""
        from numba import njit

        def decorate(f):
            with self.numba_dir():
                return njit(cache=True, **options)(f)
        return decorate

    def cfunc(self, signature, **options):
        """``numba.cfunc(signature, cache=True, **options)`` into this cache (compiled or loaded at once)."""
        from numba import cfunc

        def decorate(f):
            with self.numba_dir():
                return cfunc(signature, cache=True, **options)(f)
        return decorate

    @contextlib.contextmanager
    def numba_dir(self):
        """numba's cache folder while the kernels are defined (numba fixes a function's cache path then)."""
        from numba.core import config
        previous = config.CACHE_DIR
        config.CACHE_DIR = str(self.dir) if self.opened else previous
        try:
            yield
        finally:
            config.CACHE_DIR = previous


def _stamp(s: os.stat_result) -> tuple:
    return s.st_ino, s.st_size, s.st_mtime_ns


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


_HERE = Path(__file__).resolve().parent
# the collision kernels: defined in kernels.py and compiled as a C function in state_kernel.py
KERNELS = KernelCache([_HERE / "kernels.py", _HERE / "state_kernel.py"])
