"""Driver: validate → check the storage and take the sweep's lock → expand the grid into chunks → reuse the shards
that are this sweep's and whole → Ray tasks with back-pressure and a progress bar; the driver writes every
returned shard → reduce into the map and figures.

Workers only plan and return Arrow tables: they need no shared file system and no storage credentials, and a
failed write (full disk, no permission) happens once, on the driver, instead of being re-planned by Ray's
retries. Every failure ends in one :class:`BinpickError` line that says where the complete shards are.
"""

from __future__ import annotations

import contextlib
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
from binpick_core.files import Storage, is_deterministic_os_error, is_uri
from binpick_core.typed import to_dict
from sweep.signals import install_sigterm, interrupt_if_signalled, raise_signal_exception, signals_installed
from tasks.shards import SHARD_DIR, index_chunk, reuse_chunks, run_chunk, scan_shards, store_shard, summary
from tasks.shipment import Shipment
from tasks.size import check_cpus, check_size, sweep_size
from tasks.spec import SweepSpec

PROJECT_ROOT = Path(__file__).resolve().parents[1]
CONNECT_TIMEOUT = 30.0  # s, default of ray.connect_timeout (conf/ray/*.yaml set it too)
LOCK_NAME = ".lock"


def _probe_address(address: str, timeout: float) -> None:
    """An unreachable cluster is one line within ``timeout`` (``ray.init`` would wait without end)."""
    if address == "auto":  # Ray picks the latest of this machine's instances, whoever started it: refuse a choice
        found = local_ray_instances()
        if len(found) > 1:
            shown = ", ".join(f"{a} ({user})" for a, user in found[:4]) + (", ..." if len(found) > 4 else "")
            raise BinpickError(f"ray.address: auto is ambiguous, {len(found)} Ray instances run on this machine "
                               f"({shown}); give one as ray.address=<host:port>")
        return  # one (or none: ray.init fails fast)
    hostport = address.removeprefix("ray://")
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise BinpickError(f'ray.address: give "auto", "host:6379" or "ray://host:10001", got {address!r}')
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as e:
        raise BinpickError(f"ray.address: cannot reach {address} within {timeout:g} s ({e.strerror or e}); start "
                           f"the cluster (`ray start --head`) or fix ray.address / ray.connect_timeout") from None


def local_ray_instances() -> list[tuple[str, str]]:
    """(GCS address, user) of every Ray instance running on this machine: its ``gcs_server`` processes, their
    node address and the port their session folder records (``gcs_server_port_<node id>``)."""
    import glob
    import pwd
    found = []
    for proc in glob.glob("/proc/[0-9]*"):
        try:
            with open(f"{proc}/cmdline", "rb") as f:
                args = f.read().decode(errors="replace").split("\0")
            if not args[0].endswith("gcs_server"):
                continue
            opts = dict(a[2:].partition("=")[::2] for a in args[1:] if a.startswith("--"))
            port = opts.get("gcs_server_port", "0")
            if port == "0":  # a dynamic port: the session folder holds it
                ports = glob.glob(os.path.join(os.path.dirname(opts.get("log_dir", "").rstrip("/")),
                                               "gcs_server_port_*"))
                port = open(ports[0]).read().strip() if ports else "?"
            try:
                user = pwd.getpwuid(os.stat(proc).st_uid).pw_name
            except KeyError:
                user = str(os.stat(proc).st_uid)
            found.append((f"{opts.get('node-ip-address', '?')}:{port}", user))
        except OSError:  # ended meanwhile, or not ours to read
            continue
    return sorted(found)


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
        timeout = float(ray_cfg.get("connect_timeout") or CONNECT_TIMEOUT)
        if address:
            _probe_address(address, timeout)
            # Ship our code to the cluster's workers (they may not have this checkout).
            kwargs["runtime_env"] = {"py_modules": [str(PROJECT_ROOT / m) for m in ("binpick_core", "sweep", "tasks")]}
            ray.init(address=address, **kwargs)
        else:
            # "local": a Ray of our own even when another one runs on this machine (ray.init() would join it)
            ray.init(address="local", num_cpus=ray_cfg.get("num_cpus") or os.cpu_count(), **kwargs)
        if signals_installed():  # ray.init installed its own SIGTERM handler (sys.exit(15)): ours again
            install_sigterm()
    except SystemExit as e:  # Ray's handler, for a SIGTERM that came while ray.init ran
        if signals_installed() and e.code in (signal.SIGTERM, signal.SIGINT):
            raise_signal_exception(e.code)
        raise
    except BinpickError:
        raise
    except Exception as e:  # ConnectionError, RuntimeError, ...: no cluster there
        raise BinpickError(f"ray.address: cannot connect to {address or 'a local Ray'}"
                           f"{f' (ray.connect_timeout={timeout:g} s)' if address else ''}: "
                           f"{(str(e).strip() or type(e).__name__).splitlines()[0][:120]}") from None
    return ray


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
            print(f"warning: taking over the stale lock of sweep {self.sweep_id} ({self._holder(other)})",
                  file=sys.stderr)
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
                    print(f"warning: another driver took over the lock of sweep {self.sweep_id} "
                          f"({self._holder(now)}); both compute chunks now (the shards stay valid)", file=sys.stderr)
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
            reused: int = 0, shipment: Shipment | None = None) -> list[dict]:
    """Run the chunks on Ray; the driver writes each returned shard. Returns the summaries (chunk, rows,
    success, node). ``on_chunk(done)`` is called after every written chunk. ``shipment``: the cell's files and
    caches for the workers (default: collected from the spec's cell here)."""
    from tqdm import tqdm
    storage = storage or Storage(spec.root)
    ray_cfg = to_dict(spec.settings.ray)
    ray = _init_ray(ray_cfg)
    retries = int(ray_cfg.get("max_retries", 3))
    # Ray retries crashed workers; an exception of the planning code is deterministic (same seed, same input),
    # so it is not retried.
    remote = ray.remote(run_chunk).options(max_retries=retries, retry_exceptions=False, num_cpus=1)
    cpus = int(ray.cluster_resources().get("CPU", 1))
    max_in_flight = int(ray_cfg.get("max_in_flight") or 2 * cpus)
    spec_ref = ray.put(spec)  # the typed spec, once per sweep
    if shipment is None:
        from binpick_core.cell.build import build_cell
        shipment = Shipment.collect(build_cell(spec.cell_spec()))
    ship_ref = ray.put(shipment)  # once: a node fetches it once, a worker installs it once per sweep
    queue, pending, chunk_of, done = list(todo), [], {}, []
    bar = tqdm(total=sum(len(c) for c in todo), unit="plan", disable=not progress, smoothing=0.05,
               desc=f"sweep {spec.sweep_id} on {cpus} CPUs", file=sys.stderr, dynamic_ncols=True)
    try:
        while queue or pending:
            while queue and len(pending) < max_in_flight:
                c = queue.pop(0)
                ref = remote.remote(spec_ref, ship_ref, c)
                chunk_of[ref] = c
                pending.append(ref)
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                c = chunk_of.pop(ref)
                try:
                    table = ray.get(ref)
                except ray.exceptions.RayTaskError as e:
                    interrupt_if_signalled()
                    cause = e.cause if getattr(e, "cause", None) is not None else e
                    raise BinpickError(f"chunk {c.relpath} failed on a worker ({type(cause).__name__}: "
                                       f"{_first_line(cause)}); {_kept(storage, reused + len(done))}") from None
                except ray.exceptions.RayError as e:  # worker or node died, retries exhausted
                    interrupt_if_signalled()
                    raise BinpickError(f"chunk {c.relpath}: its worker died {retries + 1} time(s) "
                                       f"({type(e).__name__}; ray.max_retries={retries}); "
                                       f"{_kept(storage, reused + len(done))}") from None
                try:
                    store_shard(storage, c, table)
                    index_chunk(spec, c)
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
    from binpick_core.cell.build import build_cell, check_reach
    from binpick_core.collision.exact_filter import prepare
    from results.reduce import reduce_sweep, warn_extra

    t0 = time.time()
    size = sweep_size(spec)  # before anything big is built: a refused size costs a second, not the machine
    print(f"sweep {spec.sweep_id} -> {spec.root.partition('?')[0]}\n{size.text()}" if spec.sweep.dry_run
          else size.text(), file=sys.stdout if spec.sweep.dry_run else sys.stderr)
    check_size(spec, size)
    check_cpus(spec)
    if spec.sweep.dry_run:
        return {"dry_run": True}
    resume = spec.sweep.resume
    ray_cfg = to_dict(spec.settings.ray)
    if ray_cfg.get("address"):  # an unreachable or ambiguous cluster fails before anything is written
        _probe_address(ray_cfg["address"], float(ray_cfg.get("connect_timeout") or CONNECT_TIMEOUT))
    # the output root answers, within a bounded time, before any work (an object store without credentials hung)
    made = [] if is_uri(spec.root) else [p for p in (spec.root, spec.output_root) if not os.path.exists(p)]
    storage = Storage.open_checked(spec.root, spec.settings.storage_timeout)
    try:
        cell = build_cell(spec.cell_spec())  # fail on a bad cell before any work; the ACM is computed here
    except BaseException:
        for folder in made:  # a refused cell leaves nothing behind: the folders the probe made, if still empty
            with contextlib.suppress(OSError):
                os.rmdir(folder)
        raise
    # the exact filter's certificate tables, where the sweep is long enough to pay for them (cached by cell hash)
    prepare(cell, sum(map(len, spec.chunks())), spec.plan_settings().checker,
            note=lambda text: print(text, file=sys.stderr))
    shipment = Shipment.collect(cell)  # the cell's files and caches, the workers' only source of the cell
    for name in spec.sweep.regions:  # a region beyond the arm's reach is refused, partly beyond it warned of
        warning = check_reach(cell, spec.grasp_set(name).points.xyz, f"regions.{name}")
        if warning:
            print(warning, file=sys.stderr)
    lock = SweepLock(storage, spec.sweep_id)
    try:
        try:
            _clean_storage(storage)
            storage.write_text("config.json", json.dumps(spec.record().to_json(), indent=2, sort_keys=True,
                                                         default=str))
            shipment.save(storage)  # the cell's files travel with the sweep folder (tasks.shipment.recorded_cell)
            for name, text in (snapshot or {}).items():
                storage.write_text(f".hydra/{name}", text)
            _point_latest(spec)
        except OSError as e:
            raise BinpickError(f"output_root: cannot write to {storage.label()} ({_first_line(e)})") from None
        extra = []
        chunks, todo = pending_chunks(spec, resume, storage, extra)
        warn_extra(storage, extra)
        earlier, todo = reuse_chunks(spec, storage, todo) if resume else ([], todo)
        n_all = sum(len(c) for c in chunks)
        print(f"sweep {spec.sweep_id}: {len(chunks)} chunks, {n_all} attempts; {len(chunks) - len(todo)} chunks "
              f"reused ({len(earlier)} from earlier sweeps in this output root), {len(todo)} to compute -> "
              f"{storage.label()}", file=sys.stderr)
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
                execute(spec, todo, progress, on_chunk, storage, len(chunks) - len(todo), shipment)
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
        if spec.settings.report and storage.local:
            from results.report import build_report
            t_report = time.time()
            out["report"] = build_report(spec.root)
            out["report_time"] = time.time() - t_report
        return out
    finally:
        lock.release()
