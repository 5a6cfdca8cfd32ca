"""The one atomic writer: a file is either whole under its final name or absent — on any file system.

Local files are written to a temporary name in the target folder, flushed to disk, then renamed (``os.replace``
is atomic on POSIX), so a crash, Ctrl-C or full disk never leaves a half-written shard, map, cache or log under
the real name. The file follows the umask like any other (``mkstemp`` alone would make it 0600).

Other file systems (``s3://``, ``gs://``, whatever ``pyarrow.fs.FileSystem.from_uri`` accepts) have no atomic
rename: the content is built in memory and uploaded in one go, and an object store makes an object visible only
when its upload completes (write-once). Readers still check completeness from the content's own metadata.
:class:`Storage` is a folder on either kind.
"""

from __future__ import annotations

import errno
import hashlib
import io
import os
import re
import tempfile
from pathlib import Path
from typing import IO, Callable, Iterable

from . import BinpickError

TMP_PREFIX = ".part-"  # temporary files of the local writer: ``.part-XXXX.tmp``
_URI = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")
_SYSTEM_DIRS = ("/proc", "/sys", "/dev")
# OS errors that a retry cannot fix: the same write fails again
# s: the longest a check of an object-store output_root may take (a GCS client without credentials retried for
# 10 min with SIGTERM ignored; an endpoint that accepts and never answers waits for ever)
STORAGE_TIMEOUT = 30.0
OBJECT_STORES = ("s3", "gs", "gcs")  # schemes whose URI must name a bucket
DETERMINISTIC_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOTDIR,
                        errno.EISDIR, errno.EEXIST}


CORE = Path(__file__).resolve().parent  # binpick_core/


def core_sources(*wings: str, core: Path = CORE) -> list[Path]:
    """The core's base modules (its top-level files) and the named wings (sub-packages): what a piece of code
    that imports only those depends on."""
    return sorted(core.glob("*.py")) + [core / w for w in wings]


SOURCE_SUFFIXES = (".py", ".cpp")  # the compiled state check's C++ counts the work budget's checks


def source_hash(paths: Iterable[str | os.PathLike], digits: int = 16, root: Path = CORE.parent) -> str:
    """sha256 over the source files (``SOURCE_SUFFIXES``) at ``paths`` (files, or package folders with their sub-packages), each
    named by its path relative to ``root`` (the folder holding the packages), in sorted order: a cache key that
    follows the code wherever it moves inside those packages."""
    files = set()
    for p in map(Path, paths):
        files |= {p} if p.is_file() else {f for f in p.rglob("*") if f.suffix in SOURCE_SUFFIXES
                                          and "__pycache__" not in f.parts}
    h = hashlib.sha256()
    for f in sorted(files):
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:digits]


def version_stamp(packages: Iterable[str]) -> str:
    """``name=version`` of each installed package (``name=absent`` if not): the libraries part of a cache key."""
    from importlib import metadata
    out = []
    for pkg in packages:
        try:
            out.append(f"{pkg}={metadata.version(pkg)}")
        except metadata.PackageNotFoundError:
            out.append(f"{pkg}=absent")
    return " ".join(out)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: str | os.PathLike, write: Callable[[IO], None], *, text: bool = False) -> str:
    """Call ``write(f)`` on a temporary file beside ``path`` and rename it to ``path``; returns ``path``."""
    path = os.fspath(path)
    folder = os.path.dirname(path) or "."
    os.makedirs(folder, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=TMP_PREFIX, suffix=".tmp")
    except OSError as e:  # (it names its temporary file: name the file asked for)
        raise OSError(e.errno, e.strerror, path) from None
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "w" if text else "wb", **({"encoding": "utf-8"} if text else {})) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(e, OSError) and e.filename == tmp:  # name the file asked for, not the temporary one
            raise OSError(e.errno, e.strerror, path) from None
        raise
    return path


def write_text_atomic(path: str | os.PathLike, text: str) -> str:
    return write_atomic(path, lambda f: f.write(text), text=True)


def is_uri(root: str) -> bool:
    return bool(_URI.match(str(root)))


def normalize_root(root) -> str:
    """A local path made absolute (workers and later commands must not depend on the driver's working
    directory); ``file://`` becomes a local path; other URIs are kept as given."""
    root = os.fspath(root)
    if root.startswith("file://"):
        root = root[len("file://"):]
    if is_uri(root):
        scheme, _, rest = root.partition("://")
        if scheme.lower() in OBJECT_STORES and not rest.partition("?")[0].partition("/")[0]:
            # (without one, joining the sweep id made "s3:/<id>", a local folder, and pyarrow asked AWS)
            raise BinpickError(f"output_root: {root.partition('?')[0]} names no bucket; give "
                               f"{scheme}://<bucket>/<prefix>")
        return root
    return os.path.abspath(os.path.expanduser(root))


def join_root(root: str, *parts: str) -> str:
    """``root/part/...`` for a local path or a URI (a URI's ``?query`` stays at the end)."""
    base, q, query = root.partition("?")
    return "/".join([base.rstrip("/"), *parts]) + (q + query)


def split_file(path: str, default: str) -> tuple[str, str]:
    """(folder, file name) of a file's path or URI (a URI's ``?query`` stays with the folder); a path not ending
    in ``.<ext>`` of ``default`` is the folder, ``default`` the name."""
    base, q, query = os.fspath(path).partition("?")
    if not base.endswith(os.path.splitext(default)[1]):
        return path, default
    folder, _, name = base.rstrip("/").rpartition("/")
    return folder + (q + query), name


class Storage:
    """A folder on a local disk or any ``pyarrow.fs`` file system; paths below it are ``/``-separated."""

    def __init__(self, root: str):
        import pyarrow.fs as pafs
        self.root = normalize_root(root)
        if is_uri(self.root):
            try:
                self.fs, self.base = pafs.FileSystem.from_uri(self.root)
            except (OSError, ValueError) as e:
                raise BinpickError(f"output_root: cannot open {self.label()}: {_first_line(e)}") from None
        else:
            self.fs, self.base = pafs.LocalFileSystem(), self.root
        self.local = isinstance(self.fs, pafs.LocalFileSystem)

    @staticmethod
    def open_checked(root: str, timeout: float = STORAGE_TIMEOUT) -> "Storage":
        """The folder, created and probed with a write (:meth:`check_writable`) within ``timeout`` s: an object
        store that does not answer (no credentials, an endpoint that never replies) is one line naming the URI
        and what is missing, instead of a hang. The probe runs in a daemon thread, so the main thread stays
        responsive to Ctrl-C and SIGTERM while it waits."""
        import threading
        if not is_uri(normalize_root(root)):
            storage = Storage(root)
            storage.check_writable()
            return storage
        box: dict = {}

        def probe():
            try:
                storage = Storage(root)
                storage.check_writable()
                box["storage"] = storage
            except BaseException as e:  # handed to the main thread
                box["error"] = e
        t = threading.Thread(target=probe, daemon=True, name="storage-check")
        t.start()
        t.join(timeout)
        if "error" in box:
            raise box["error"]
        if "storage" not in box:
            label = root.partition("?")[0]
            raise BinpickError(f"output_root: {label} did not answer within {timeout:g} s ({missing_access(root)})")
        return box["storage"]

    def label(self, *parts: str) -> str:
        """Where something is, for messages (a URI without its query, which may hold endpoints or keys)."""
        return join_root(self.root, *parts).partition("?")[0]

    def path(self, *parts: str) -> str:
        return "/".join([self.base.rstrip("/"), *parts]) if parts else self.base

    def child(self, *parts: str) -> "Storage":
        return Storage(join_root(self.root, *parts))

    # ---- checks ----------------------------------------------------------------------------------------
    def check_writable(self) -> None:
        """Create the folder and write a probe file: a bad ``output_root`` is one line before any work."""
        import pyarrow.fs as pafs
        where = self.label()
        if self.local:
            real = os.path.realpath(self.base)
            if any(real == d or real.startswith(d + "/") for d in _SYSTEM_DIRS):
                raise BinpickError(f"output_root: {where} is inside a system folder ({real.split('/')[1]}); "
                                   f"give a folder on a disk")
            p = real
            while p != "/" and not os.path.exists(p):
                p = os.path.dirname(p)
            if os.path.exists(p) and not os.path.isdir(p):
                raise BinpickError(f"output_root: {p} is a file, not a folder; give a folder path")
        try:
            info = self.fs.get_file_info(self.base)
            if info.type == pafs.FileType.File:
                raise BinpickError(f"output_root: {where} is a file, not a folder; give a folder path")
            self.fs.create_dir(self.base, recursive=True)
            self.write_bytes(".write-probe", b"ok")
            self.delete(".write-probe")
        except BinpickError:
            raise
        except Exception as e:  # OSError, pyarrow's errors of remote file systems
            raise BinpickError(f"output_root: cannot write to {where} ({_first_line(e)}); give a writable "
                               f"folder or URI") from None

    # ---- files -----------------------------------------------------------------------------------------
    def write(self, rel: str, write: Callable[[IO], None], *, text: bool = False) -> str:
        """Atomically write ``rel`` (see the module doc); returns its label."""
        if self.local:
            write_atomic(self.path(rel), write, text=text)
        else:
            buf = io.StringIO() if text else io.BytesIO()
            write(buf)
            data = buf.getvalue().encode("utf-8") if text else buf.getvalue()
            parent = self.path(rel).rsplit("/", 1)[0]
            self.fs.create_dir(parent, recursive=True)
            with self.fs.open_output_stream(self.path(rel)) as f:
                f.write(data)
        return self.label(rel)

    def write_bytes(self, rel: str, data: bytes) -> str:
        return self.write(rel, lambda f: f.write(data))

    def write_text(self, rel: str, text: str) -> str:
        return self.write(rel, lambda f: f.write(text), text=True)

    def read_bytes(self, rel: str) -> bytes | None:
        """The content of ``rel``, or None if it does not exist."""
        try:
            with self.fs.open_input_stream(self.path(rel)) as f:
                return f.read()
        except FileNotFoundError:
            return None

    def open_input(self, rel: str):
        """A random-access file (raises FileNotFoundError / OSError)."""
        return self.fs.open_input_file(self.path(rel))

    def exists(self, rel: str) -> bool:
        import pyarrow.fs as pafs
        return self.fs.get_file_info(self.path(rel)).type != pafs.FileType.NotFound

    def delete(self, rel: str) -> None:
        try:
            self.fs.delete_file(self.path(rel))
        except FileNotFoundError:
            pass

    def list_files(self, rel: str = "") -> list[str]:
        """Every file below ``rel``, as paths relative to this folder, sorted."""
        import pyarrow.fs as pafs
        top = self.path(rel) if rel else self.base
        sel = pafs.FileSelector(top, recursive=True, allow_not_found=True)
        base = self.base.rstrip("/") + "/"
        return sorted(i.path[len(base):] if i.path.startswith(base) else i.path
                      for i in self.fs.get_file_info(sel) if i.type == pafs.FileType.File)


def missing_access(root: str) -> str:
    """What an object-store URI may lack, for the message of a check that got no answer: the credentials the
    environment does not provide, else the endpoint."""
    scheme, _, rest = root.partition("://")
    query = rest.partition("?")[2]
    home = os.path.expanduser("~")
    if "endpoint_override" in query:
        return "check its endpoint_override"
    if scheme in ("gs", "gcs"):
        if not (os.environ.get("GOOGLE_APPLICATION_CREDENTIALS") or "anonymous" in query or os.path.isfile(
                os.path.join(home, ".config/gcloud/application_default_credentials.json"))):
            return "no credentials: set GOOGLE_APPLICATION_CREDENTIALS or log in with gcloud"
        return "check the network and the bucket"
    if scheme == "s3":
        if not (any(os.environ.get(v) for v in ("AWS_ACCESS_KEY_ID", "AWS_PROFILE", "AWS_WEB_IDENTITY_TOKEN_FILE",
                                                "AWS_CONTAINER_CREDENTIALS_FULL_URI",
                                                "AWS_CONTAINER_CREDENTIALS_RELATIVE_URI"))
                or "anonymous" in query or os.path.isfile(os.path.join(home, ".aws/credentials"))):
            return "no credentials: set AWS_ACCESS_KEY_ID or AWS_PROFILE, or write ~/.aws/credentials"
        return "check the network and the bucket"
    return "no answer"


def read_text_file(path, what: str) -> str:
    """A user's text file as str: UTF-8 with or without a BOM (Excel's "CSV UTF-8" writes one); anything else is
    one error line naming ``what`` and the file (a UTF-16 file, latin-1, binary garbage)."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise BinpickError(f"{what}: cannot read {path}: {e.strerror or e}") from None
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise BinpickError(f"{what}: {path} is UTF-16 text; save it as UTF-8")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        raise BinpickError(f"{what}: {path} is not UTF-8 text (byte 0x{data[e.start]:02x} on line {line}); save "
                           f"it as UTF-8") from None


def read_yaml(path, what: str):
    """A user's YAML file, parsed; a syntax error is one line with the file, line and column."""
    import yaml  # PyYAML comes with hydra-core / omegaconf
    text = read_text_file(path, what)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1} column {mark.column + 1}" if mark is not None else ""
        problem = " ".join(str(getattr(e, "problem", None) or e).split())[:120]
        context = getattr(e, "context", None)
        raise BinpickError(f"{what}: {path}{where}: {problem}" + (f" ({context})" if context else "")) from None


def is_deterministic_os_error(e: BaseException) -> bool:
    """No space, no permission, read-only: the same write fails again, so it is not retried."""
    if isinstance(e, OSError) and e.errno in DETERMINISTIC_ERRNOS:
        return True
    msg = str(e).lower()
    return any(s in msg for s in ("no space left", "permission denied", "read-only file system", "access denied",
                                  "disk quota"))


def _first_line(e: BaseException) -> str:
    s = str(e).strip() or type(e).__name__
    return s.splitlines()[0]


__all__ = ["write_atomic", "write_text_atomic", "Storage", "normalize_root", "join_root", "is_uri", "missing_access",
           "read_text_file", "read_yaml",
           "is_deterministic_os_error", "TMP_PREFIX"]
