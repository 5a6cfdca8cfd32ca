"""The evaluation's planning side: Ray actors that plan test poses with a map's cell and planner, and the cache
of planned attempts (``results.evaluate`` stages use both; ``results.validate`` the pool)."""

from __future__ import annotations

import json
import math
import os
import time

import numpy as np

from binpick_core.cell.build import build_cell
from binpick_core.files import write_text_atomic
from binpick_core.log import note
from binpick_core.planning.planner import PathPlanner
from tasks.ray_cluster import init_ray
from tasks.spec import SweepSpec


def log(msg):
    note(f"[evaluate {time.strftime('%H:%M:%S')}] {msg}")


def cached_json(path: str, compute, fresh: bool = False, what: str = "result"):
    """``compute()``'s JSON-able result, reused from ``path`` when it is there (and readable) unless ``fresh``;
    written atomically, so an interrupted run leaves no half-written cache behind."""
    if os.path.isfile(path) and not fresh:
        try:
            with open(path) as f:
                out = json.load(f)
            log(f"{what}: reusing {path}")
            return out
        except (OSError, ValueError):
            log(f"{what}: {path} is unreadable, recomputing")
    out = compute()
    write_text_atomic(path, json.dumps(out))
    return out


class PlanWorker:
    """Plans test poses with the map's cell, planner and objective (built once per actor)."""

    def __init__(self, spec: SweepSpec, planner: str, objective: str):
        cell = build_cell(spec.cell)
        self.planner, self.names = PathPlanner(cell, spec.planning), (planner, objective)
        self.start = cell.scan(spec.settings.scan)

    def plan(self, T, seed) -> dict:
        t0 = time.perf_counter()
        a = self.planner.plan(np.asarray(T, float), *self.names, seed=int(seed), start=self.start)
        wall = time.perf_counter() - t0
        f = lambda x: None if x is None or not math.isfinite(x) else float(x)  # noqa: E731
        return {"outcome": a.outcome, "wall": wall, "planning_time": f(a.planning_time),
                "simplify_time": f(a.simplify_time), "execution_time": f(a.execution_time),
                "path_length": f(a.path_length), "n_checks": int(a.n_checks), "seed": int(seed),
                "goal": None if a.goal is None else [float(x) for x in a.goal]}  # the IK branch the path ends in

    def episode(self, task) -> dict:
        """Plan down both orders of one (scene, quadrant) until a success; each grasp planned once."""
        key, poses, seeds, orders, max_tries = task
        cache, tried = {}, {}
        for name, order in orders.items():
            seq = []
            for k in order[:max_tries]:
                if k not in cache:
                    cache[k] = self.plan(poses[k], seeds[k])
                seq.append(k)
                if cache[k]["outcome"] == "success":
                    break
            tried[name] = seq
        return {"key": key, "attempts": {str(k): v for k, v in cache.items()}, "tried": tried}

    def plan_batch(self, task) -> list:
        return [(i, self.plan(T, s)) for i, T, s in task]


class PlanPool:
    """``workers`` PlanWorker actors on Ray (the project's one parallel back end), started on first use; Ray is
    started here (and stopped at the end) only when the caller has not started it."""

    def __init__(self, spec: SweepSpec | dict, planner: str, objective: str, workers: int):
        if isinstance(spec, dict):  # a recorded config (a map's metadata): its spec, built once on the driver
            spec = SweepSpec.from_record(spec)
        self.args, self.workers, self.pool, self.started = (spec, planner, objective), workers, None, False

    def imap_unordered(self, method: str, tasks):
        import ray
        from ray.util import ActorPool
        if self.pool is None:
            if not ray.is_initialized():  # the project's one start path: a Ray of our own, as the sweep's
                init_ray(num_cpus=self.workers, log_to_driver=False)
                self.started = True
            actor = ray.remote(num_cpus=1)(PlanWorker)
            self.pool = ActorPool([actor.remote(*self.args) for _ in range(self.workers)])
        return self.pool.map_unordered(lambda a, t: getattr(a, method).remote(t), list(tasks))

    def close(self):
        if self.started:
            import ray
            ray.shutdown()
