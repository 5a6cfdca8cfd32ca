"""Driver: validate → expand the grid into chunks → skip complete shards → Ray tasks with back-pressure and a
progress bar → reduce into the map and figures."""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from binpick_core.files import write_text_atomic
from tasks.spec import SweepSpec
from tasks.shards import run_chunk, shard_complete

PROJECT_ROOT = Path(__file__).resolve().parents[1]


def _init_ray(ray_cfg: dict):
    import ray
    if ray.is_initialized():
        return ray
    address = ray_cfg.get("address")
    kwargs = dict(include_dashboard=False, log_to_driver=True, configure_logging=False)
    if address:
        # Ship our code to the cluster's workers (they may not have this checkout).
        kwargs["runtime_env"] = {"py_modules": [str(PROJECT_ROOT / m) for m in ("binpick_core", "sweep", "tasks")]}
        ray.init(address=address, **kwargs)
    else:
        ray.init(num_cpus=ray_cfg.get("num_cpus") or os.cpu_count(), **kwargs)
    return ray


def pending_chunks(spec: SweepSpec, resume: bool):
    chunks = spec.chunks()
    shard_dir = os.path.join(spec.root, "shards")
    todo = [c for c in chunks if not (resume and shard_complete(os.path.join(shard_dir, c.relpath), spec, c))]
    return chunks, todo


class RunLog:
    """``<root>/run.json``: this invocation's numbers at the top level, plus every invocation of the sweep (the
    segments of a resumed sweep) and their total. Rewritten atomically after every chunk, so a killed run still
    leaves the time it spent."""

    def __init__(self, root: str, attempts: int, reused: int, t0: float):
        self.path = os.path.join(root, "run.json")
        try:
            with open(self.path) as f:
                self.earlier = list(json.load(f).get("invocations") or [])
        except (OSError, ValueError, AttributeError):
            self.earlier = []
        self.t0 = t0
        self.entry = {"started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(self.t0)), "wall_time_s": 0.0,
                      "attempts": attempts, "computed_chunks": 0, "reused_chunks": reused, "nodes": []}

    def update(self, **fields) -> None:
        self.entry.update(fields, wall_time_s=round(time.time() - self.t0, 3))
        data = {**self.entry, "invocations": self.earlier + [self.entry], "total_wall_time_s": round(self.total, 3)}
        write_text_atomic(self.path, json.dumps(data, indent=2))

    @property
    def total(self) -> float:
        return sum(r["wall_time_s"] for r in self.earlier + [self.entry])


def execute(spec: SweepSpec, todo, progress: bool = True, on_chunk=None) -> list[dict]:
    """Run the chunks on Ray; returns the workers' summaries (chunk, rows, success, node). ``on_chunk(done)``
    is called after every finished chunk."""
    from tqdm import tqdm
    ray_cfg = spec.raw.get("ray") or {}
    ray = _init_ray(ray_cfg)
    remote = ray.remote(run_chunk).options(max_retries=int(ray_cfg.get("max_retries", 3)), retry_exceptions=True,
                                           num_cpus=1)
    cpus = int(ray.cluster_resources().get("CPU", 1))
    max_in_flight = int(ray_cfg.get("max_in_flight") or 2 * cpus)
    raw_ref = ray.put(spec.raw)
    queue, pending, done = list(todo), [], []
    bar = tqdm(total=sum(len(c) for c in todo), unit="plan", disable=not progress, smoothing=0.05,
               desc=f"sweep {spec.sweep_id} on {cpus} CPUs", file=sys.stderr, dynamic_ncols=True)
    try:
        while queue or pending:
            while queue and len(pending) < max_in_flight:
                pending.append(remote.remote(raw_ref, queue.pop(0)))
            ready, pending = ray.wait(pending, num_returns=1)
            for r in ray.get(ready):
                done.append(r)
                bar.update(r["rows"])
                bar.set_postfix(success=f"{sum(d['success'] for d in done) / max(1, sum(d['rows'] for d in done)):.0%}")
                if on_chunk is not None:
                    on_chunk(done)
    finally:
        bar.close()
        for ref in pending:  # interrupted: cancel the rest; written shards stay valid for a rerun
            ray.cancel(ref, force=True)
    return done


def run_sweep(spec: SweepSpec, progress: bool = True) -> dict:
    from binpick_core.cell import build_cell
    from results.reduce import reduce_sweep

    t0 = time.time()
    resume = bool(spec.sweep.get("resume", True))
    build_cell(spec.cell_spec())  # fail on a bad cell before any work; warms this machine's ACM cache (local workers)
    os.makedirs(spec.root, exist_ok=True)
    write_text_atomic(os.path.join(spec.root, "config.json"), json.dumps(spec.raw, indent=2, sort_keys=True, default=str))
    chunks, todo = pending_chunks(spec, resume)
    n_all = sum(len(c) for c in chunks)
    print(f"sweep {spec.sweep_id}: {len(chunks)} chunks, {n_all} attempts; {len(chunks) - len(todo)} chunks "
          f"reused, {len(todo)} to compute -> {spec.root}", file=sys.stderr)
    log = RunLog(spec.root, n_all, len(chunks) - len(todo), t0)
    log.update()

    def nodes(done):
        return sorted({d["node"] for d in done})

    done = execute(spec, todo, progress, lambda d: log.update(computed_chunks=len(d), nodes=nodes(d))) if todo else []
    t_plan = time.time() - t0
    out = reduce_sweep(spec)
    out.update(computed=[d["chunk"] for d in done], nodes=nodes(done), wall_time=time.time() - t0,
               planning_wall_time=t_plan, attempts=n_all)
    log.update(computed_chunks=len(done), nodes=out["nodes"])
    out.update(total_wall_time=log.total, invocations=len(log.earlier) + 1)
    if spec.raw.get("report", True):
        from results.report import build_report
        out["report"] = build_report(spec.root)
    return out
