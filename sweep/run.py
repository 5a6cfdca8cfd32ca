"""Driver: validate → check the storage and take the sweep's lock → expand the grid into chunks → reuse the shards
that are this sweep's and whole → Ray tasks with back-pressure and a progress bar; the driver writes every
returned shard → reduce into the map and figures.

Workers only plan and return Arrow tables: they need no shared file system and no storage credentials, and a
failed write (full disk, no permission) happens once, on the driver, instead of being re-planned by Ray's
retries. Every failure ends in one :class:`BinpickError` line that says where the complete shards are.
"""

from __future__ import annotations

import fcntl
import json
import os
import signal
import socket
import sys
import threading
import time
from pathlib import Path

from binpick_core import BinpickError
from binpick_core.files import Storage, is_deterministic_os_error
from tasks.shards import ACM_KEY, SHARD_DIR, run_chunk, scan_shards, store_shard, summary
from tasks.spec import SweepSpec

PROJECT_ROOT = Path(__file__).resolve().parents[1]
CONNECT_TIMEOUT = 30.0  # s, default of ray.connect_timeout (conf/ray/*.yaml set it too)
LOCK_NAME = ".lock"


class Terminated(KeyboardInterrupt):
    """SIGTERM (what cluster schedulers send): the same path as Ctrl-C, exit 143."""


_SIGTERM = {"installed": False}


def install_sigterm() -> None:
    """Make SIGTERM raise :class:`Terminated` in the main thread (``ray.init`` replaces the handler: call again
    after it)."""
    if threading.current_thread() is not threading.main_thread():
        return

    def handler(signum, frame):
        raise Terminated()

    signal.signal(signal.SIGTERM, handler)
    _SIGTERM["installed"] = True


def _probe_address(address: str, timeout: float) -> None:
    """An unreachable cluster is one line within ``timeout`` (``ray.init`` would wait without end)."""
    if address == "auto":
        return  # found through the local session file; ray.init fails fast without one
    hostport = address.removeprefix("ray://")
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise BinpickError(f'ray.address: give "auto", "host:6379" or "ray://host:10001", got {address!r}')
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as e:
        raise BinpickError(f"ray.address: cannot reach {address} within {timeout:g} s ({e.strerror or e}); start "
                           f"the cluster (`ray start --head`) or fix ray.address / ray.connect_timeout") from None


_OWN_RAY: dict = {}  # the ray.* settings of the Ray this driver started (a multirun's later jobs may differ)


def _init_ray(ray_cfg: dict):
    import ray
    wanted = (ray_cfg.get("address"), ray_cfg.get("num_cpus"))
    if ray.is_initialized():
        if _OWN_RAY.get("settings", wanted) == wanted:
            return ray  # ours with these settings, or one the caller started (tests, notebooks): use it
        ray.shutdown()  # ours, started for another job of a multirun with other ray.* settings
    _OWN_RAY["settings"] = wanted
    address = ray_cfg.get("address")
    kwargs = dict(include_dashboard=False, log_to_driver=True, configure_logging=False)
    try:
        if address:
            _probe_address(address, float(ray_cfg.get("connect_timeout") or CONNECT_TIMEOUT))
            # Ship our code to the cluster's workers (they may not have this checkout).
            kwargs["runtime_env"] = {"py_modules": [str(PROJECT_ROOT / m) for m in ("binpick_core", "sweep", "tasks")]}
            ray.init(address=address, **kwargs)
        else:
            # "local": a Ray of our own even when another one runs on this machine (ray.init() would join it)
            ray.init(address="local", num_cpus=ray_cfg.get("num_cpus") or os.cpu_count(), **kwargs)
    except BinpickError:
        raise
    except Exception as e:  # ConnectionError, RuntimeError, ...: no cluster there
        raise BinpickError(f"ray.address: cannot connect to {address or 'a local Ray'}: "
                           f"{(str(e).strip() or type(e).__name__).splitlines()[0]}") from None
    if _SIGTERM["installed"]:
        install_sigterm()
    return ray


class SweepLock:
    """One driver per sweep: an exclusive ``flock`` on ``<root>/.lock`` (local and NFS file systems). A second
    driver refuses at once instead of waiting: it would only reuse what the first computes, and a scheduler slot
    blocked on a lock for hours is worse than a clear line. The kernel drops the lock when the process dies, so
    a killed driver never leaves a stale lock. Object stores have no lock primitive: there the lock is not
    enforced (docs/robustness.md)."""

    def __init__(self, storage: Storage, sweep_id: str):
        self.fd = None
        if not storage.local:
            return
        path = storage.path(LOCK_NAME)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise BinpickError(f"sweep {sweep_id} in {storage.label()} is being run by another driver ({holder}); "
                               f"wait for it to finish or stop it, then rerun (nothing was changed)") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()} since "
                      f"{time.strftime('%H:%M:%S', time.gmtime())} UTC".encode(), 0)
        self.fd = fd

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def pending_chunks(spec: SweepSpec, resume: bool, storage: Storage | None = None, extra: list | None = None):
    """(all chunks, chunks to compute: those without a valid shard of their own). Files under shards/ that are
    no shard of this sweep are appended to ``extra`` when given."""
    chunks = spec.chunks()
    if not resume:
        return chunks, chunks
    good, _bad, other, _tmp = scan_shards(storage or Storage(spec.root), spec, chunks)
    if extra is not None:
        extra += other
    return chunks, [c for c in chunks if c not in good]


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


def _kept(storage: Storage, n: int) -> str:
    return f"the {n} complete shards are kept in {storage.label(SHARD_DIR)}; rerun the same command to resume"


def _first_line(e: BaseException) -> str:
    return (str(e).strip() or type(e).__name__).splitlines()[0]


def execute(spec: SweepSpec, todo, progress: bool = True, on_chunk=None, storage: Storage | None = None,
            reused: int = 0) -> list[dict]:
    """Run the chunks on Ray; the driver writes each returned shard. Returns the summaries (chunk, rows,
    success, node). ``on_chunk(done)`` is called after every written chunk."""
    from tqdm import tqdm
    storage = storage or Storage(spec.root)
    ray_cfg = spec.raw.get("ray") or {}
    ray = _init_ray(ray_cfg)
    retries = int(ray_cfg.get("max_retries", 3))
    # Ray retries crashed workers; an exception of the planning code is deterministic (same seed, same input),
    # so it is not retried.
    remote = ray.remote(run_chunk).options(max_retries=retries, retry_exceptions=False, num_cpus=1)
    cpus = int(ray.cluster_resources().get("CPU", 1))
    max_in_flight = int(ray_cfg.get("max_in_flight") or 2 * cpus)
    raw_ref = ray.put(spec.raw)
    queue, pending, chunk_of, done = list(todo), [], {}, []
    bar = tqdm(total=sum(len(c) for c in todo), unit="plan", disable=not progress, smoothing=0.05,
               desc=f"sweep {spec.sweep_id} on {cpus} CPUs", file=sys.stderr, dynamic_ncols=True)
    try:
        while queue or pending:
            while queue and len(pending) < max_in_flight:
                c = queue.pop(0)
                ref = remote.remote(raw_ref, c)
                chunk_of[ref] = c
                pending.append(ref)
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                c = chunk_of.pop(ref)
                try:
                    table = ray.get(ref)
                except ray.exceptions.RayTaskError as e:
                    cause = e.cause if getattr(e, "cause", None) is not None else e
                    raise BinpickError(f"chunk {c.relpath} failed on a worker ({type(cause).__name__}: "
                                       f"{_first_line(cause)}); {_kept(storage, reused + len(done))}") from None
                except ray.exceptions.RayError as e:  # worker or node died, retries exhausted
                    raise BinpickError(f"chunk {c.relpath}: its worker died {retries + 1} time(s) "
                                       f"({type(e).__name__}; ray.max_retries={retries}); "
                                       f"{_kept(storage, reused + len(done))}") from None
                try:
                    store_shard(storage, c, table)
                except OSError as e:
                    hint = "free space or fix the permissions, then rerun" if is_deterministic_os_error(e) else "rerun"
                    raise BinpickError(f"cannot write shard {storage.label(SHARD_DIR, c.relpath)} "
                                       f"({_first_line(e)}); {_kept(storage, reused + len(done))} ({hint})") from None
                r = summary(c, table)
                done.append(r)
                bar.update(r["rows"])
                bar.set_postfix(success=f"{sum(d['success'] for d in done) / max(1, sum(d['rows'] for d in done)):.0%}")
                if on_chunk is not None:
                    try:
                        on_chunk(done)
                    except OSError as e:
                        raise BinpickError(f"cannot write {storage.label('run.json')} ({_first_line(e)}); "
                                           f"{_kept(storage, reused + len(done))}") from None
    finally:
        bar.close()
        for ref in pending:  # interrupted or failed: cancel the rest; written shards stay valid for a rerun
            try:
                ray.cancel(ref, force=True)
            except Exception:
                pass
    return done


def _clean_storage(storage: Storage) -> None:
    """Under the lock: temporary files of crashed writers go; the map of an earlier reduction goes too (it is
    rebuilt at the end, so a map beside this config.json is always this config's)."""
    from binpick_core.files import TMP_PREFIX
    for rel in storage.list_files():
        if rel.rsplit("/", 1)[-1].startswith(TMP_PREFIX):
            storage.delete(rel)
    storage.delete("map.parquet")


def _point_latest(spec: SweepSpec) -> None:
    """``<output_root>/LATEST`` names the last sweep run there (and a ``latest`` symlink on a local disk)."""
    parent = Storage(spec.output_root)
    parent.write_text("LATEST", spec.sweep_id + "\n")
    if parent.local:
        link = os.path.join(spec.output_root, "latest")
        try:
            tmp = f"{link}.{os.getpid()}.tmp"
            os.symlink(spec.sweep_id, tmp)
            os.replace(tmp, link)
        except OSError:
            pass  # a file system without symlinks still has LATEST


def run_sweep(spec: SweepSpec, progress: bool = True, snapshot: dict | None = None) -> dict:
    """Plan what is missing, reduce, report. ``snapshot``: files for ``<root>/.hydra/`` (the CLI passes Hydra's
    composed config and the overrides, as a Hydra app keeps them next to its outputs)."""
    from binpick_core.cell import build_cell
    from binpick_core.exact_filter import prepare
    from results.reduce import reduce_sweep, warn_extra

    t0 = time.time()
    resume = bool(spec.sweep.get("resume", True))
    cell = build_cell(spec.cell_spec())  # fail on a bad cell before any work; computes the collision matrix once,
    spec.raw[ACM_KEY] = cell.acm.to_srdf(cell.spec.name)  # here; the workers get it with the config (install_acm)
    prepare(cell, sum(map(len, spec.chunks())), spec.plan_settings().checker)  # certificate tables, where they pay
    ray_cfg = spec.raw.get("ray") or {}
    if ray_cfg.get("address"):  # an unreachable cluster fails before anything is written
        _probe_address(ray_cfg["address"], float(ray_cfg.get("connect_timeout") or CONNECT_TIMEOUT))
    storage = Storage(spec.root)
    storage.check_writable()
    lock = SweepLock(storage, spec.sweep_id)
    try:
        try:
            _clean_storage(storage)
            storage.write_text("config.json", json.dumps(spec.raw, indent=2, sort_keys=True, default=str))
            for name, text in (snapshot or {}).items():
                storage.write_text(f".hydra/{name}", text)
            _point_latest(spec)
        except OSError as e:
            raise BinpickError(f"output_root: cannot write to {storage.label()} ({_first_line(e)})") from None
        extra = []
        chunks, todo = pending_chunks(spec, resume, storage, extra)
        warn_extra(storage, extra)
        n_all = sum(len(c) for c in chunks)
        print(f"sweep {spec.sweep_id}: {len(chunks)} chunks, {n_all} attempts; {len(chunks) - len(todo)} chunks "
              f"reused, {len(todo)} to compute -> {storage.label()}", file=sys.stderr)
        log = RunLog(spec.root, n_all, len(chunks) - len(todo), t0)
        log.update()

        def nodes(done):
            return sorted({d["node"] for d in done})

        done = []

        def on_chunk(d):
            done[:] = d
            log.update(computed_chunks=len(d), nodes=nodes(d))

        try:
            if todo:
                execute(spec, todo, progress, on_chunk, storage, len(chunks) - len(todo))
        except BaseException as e:
            status = "interrupted" if isinstance(e, KeyboardInterrupt) else "failed"
            try:
                log.update(computed_chunks=len(done), nodes=nodes(done), status=status)
            except Exception:
                pass
            raise
        t_plan = time.time() - t0
        out = reduce_sweep(spec, warn_extra_files=not resume)  # on resume the scan above named them
        out.update(computed=[d["chunk"] for d in done], nodes=nodes(done), wall_time=time.time() - t0,
                   planning_wall_time=t_plan, attempts=n_all)
        log.update(computed_chunks=len(done), nodes=out["nodes"], status="partial" if out["partial"] else "done")
        out.update(total_wall_time=log.total, invocations=len(log.earlier) + 1)
        if spec.raw.get("report", True) and storage.local:
            from results.report import build_report
            out["report"] = build_report(spec.root)
        return out
    finally:
        lock.release()
