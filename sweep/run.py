"""Driver: validate → check the storage and take the sweep's lock → expand the grid into chunks → reuse the shards
that are this sweep's and whole → Ray tasks with back-pressure and a progress bar; the driver writes every
returned shard → reduce into the map and figures.

Workers only plan and return Arrow tables: they need no shared file system and no storage credentials, and a
failed write (full disk, no permission) happens once, on the driver, instead of being re-planned by Ray's
retries. Every failure ends in one :class:`BinpickError` line that says where the complete shards are.

Its parts live below it: Ray's start (``tasks.ray_cluster``), the sweep lock (``binpick_core.storage_lock``),
``run.json`` (``tasks.run_log``), the shard layout (``tasks.shard_layout``), signals (``tasks.signals``).
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time

from binpick_core import BinpickError
from binpick_core.files import Storage, is_deterministic_os_error, is_uri
from binpick_core.log import note
from binpick_core.storage_lock import SweepLock
from tasks.ray_cluster import init_ray, probe_address
from tasks.run_log import RunLog
from tasks.shard_layout import SHARD_DIR
from tasks.shards import reuse_chunks, run_chunk, scan_shards, store_computed, summary
from tasks.shipment import Shipment
from tasks.signals import interrupt_if_signalled
from tasks.size import preflight
from tasks.spec import SweepSpec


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
    cluster = spec.settings.ray
    ray = init_ray(cluster.address, cluster.num_cpus, cluster.connect_timeout)
    retries = cluster.max_retries
    # Ray retries crashed workers; an exception of the planning code is deterministic (same seed, same input),
    # so it is not retried.
    remote = ray.remote(run_chunk).options(max_retries=retries, retry_exceptions=False, num_cpus=1)
    cpus = int(ray.cluster_resources().get("CPU", 1))
    max_in_flight = cluster.max_in_flight or 2 * cpus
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
                    store_computed(storage, spec, c, table)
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
        # Interrupted or failed: the pending tasks are left to Ray's shutdown (a local Ray's processes end with
        # it, a cluster ends the tasks of a driver that left). ray.cancel races with a reply in flight and aborts
        # the driver (Ray's "Tried to complete task that was not pending", once in CI; ray-project/ray#54798).
        # Only the driver writes shards, so none is half-written; written ones stay valid for a rerun.
        bar.close()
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


def run_sweep(spec: SweepSpec, progress: bool = True, snapshot: dict | None = None, size_checked: bool = False) -> dict:
    """Plan what is missing, reduce, report. ``snapshot``: files for ``<root>/.hydra/`` (the CLI passes Hydra's
    composed config and the overrides, as a Hydra app keeps them next to its outputs). ``size_checked``: the caller
    has run :func:`tasks.size.preflight` (the CLI, before it imports this module)."""
    t0 = time.time()
    if not size_checked:
        preflight(spec)  # before anything big is built: a refused size costs a second, not the machine
    if spec.sweep.dry_run:
        return {"dry_run": True}
    from binpick_core.cell.build import build_cell, check_reach
    from binpick_core.collision.exact_filter import prepare
    from results.reduce import reduce_sweep, warn_extra

    resume = spec.sweep.resume
    cluster = spec.settings.ray
    if cluster.address:  # an unreachable or ambiguous cluster fails before anything is written
        probe_address(cluster.address, cluster.connect_timeout)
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
    prepare(cell, sum(map(len, spec.chunks())), spec.plan_settings().checker)
    shipment = Shipment.collect(cell)  # the cell's files and caches, the workers' only source of the cell
    for name in spec.sweep.regions:  # a region beyond the arm's reach is refused, partly beyond it warned of
        check_reach(cell, spec.grasp_set(name).points.xyz, f"regions.{name}")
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
        note(f"sweep {spec.sweep_id}: {len(chunks)} chunks, {n_all} attempts; {len(chunks) - len(todo)} chunks "
             f"reused ({len(earlier)} from earlier sweeps in this output root), {len(todo)} to compute -> "
             f"{storage.label()}")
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
