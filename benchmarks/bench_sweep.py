"""Sweep throughput with 2 Ray workers vs 1 on this machine, and peak memory of the whole default sweep.

    python benchmarks/bench_sweep.py            # scaling on a 4×5-point bin (1080 attempts), then the full default
    python benchmarks/bench_sweep.py --no-full  # scaling only

Throughput counts attempts per second of the Ray execution (worker start-up and cell build included, Ray's
own start excluded). Memory is the peak over time of the summed PSS (proportional set size: shared pages
split between processes) of the driver and every Ray process, sampled every 0.2 s from /proc.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))


def _pss_kib(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def _ray_pids() -> list[int]:
    out = [os.getpid()]
    for p in os.listdir("/proc"):
        if not p.isdigit():
            continue
        try:
            with open(f"/proc/{p}/cmdline", "rb") as f:
                cmd = f.read().replace(b"\0", b" ")
        except OSError:
            continue
        if b"ray" in cmd and (b"ray::" in cmd or b"raylet" in cmd or b"gcs_server" in cmd or b"default_worker" in cmd
                              or b"dashboard" in cmd or b"log_monitor" in cmd or b"runtime_env" in cmd):
            out.append(int(p))
    return out


class PeakMemory:
    def __init__(self, period=0.2):
        self.period, self.peak, self._stop = period, 0, threading.Event()

    def __enter__(self):
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()
        return self

    def _run(self):
        while not self._stop.is_set():
            self.peak = max(self.peak, sum(_pss_kib(p) for p in _ray_pids()))
            time.sleep(self.period)

    def __exit__(self, *a):
        self._stop.set()
        self._t.join()


def timed_run(overrides, cpus: int):
    import ray

    from binpick_core.cell.build import build_cell
    from tasks.config import load_spec
    from sweep.run import execute, pending_chunks
    spec = load_spec([*overrides, f"output_root={tempfile.mkdtemp(prefix='bench_')}"])
    build_cell(spec.cell_spec())
    _, todo = pending_chunks(spec, resume=False)
    ray.shutdown()
    ray.init(num_cpus=cpus, include_dashboard=False, configure_logging=False)
    t = time.perf_counter()
    done = execute(spec, todo, progress=False)
    dt = time.perf_counter() - t
    ray.shutdown()
    n = sum(d["rows"] for d in done)
    return n, dt


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-full", action="store_true", help="skip the full default sweep (memory)")
    args = ap.parse_args()
    small = ["sweep=default", "sweep.region_overrides.bin.counts=[4,5]"]
    n1, t1 = timed_run(small, 1)
    n2, t2 = timed_run(small, 2)
    r1, r2 = n1 / t1, n2 / t2
    rows = [("1 worker  [attempts/s]", f"{r1:.1f}", ""), ("2 workers [attempts/s]", f"{r2:.1f}", ""),
            ("speed-up 2 vs 1", f"{r2 / r1:.2f}x", "≥ 1.8x", "PASS" if r2 / r1 >= 1.8 else "MISS")]
    if not args.no_full:
        import ray

        from tasks.config import load_spec
        from sweep.run import run_sweep
        spec = load_spec([f"output_root={tempfile.mkdtemp(prefix='bench_full_')}"])
        with PeakMemory() as pm:
            t = time.perf_counter()
            out = run_sweep(spec, progress=False)
            wall = time.perf_counter() - t
        ray.shutdown()
        rows += [("default sweep wall time [s]", f"{wall:.1f}", f"{out['attempts']} attempts"),
                 ("default sweep peak PSS [GiB]", f"{pm.peak / 2**20:.2f}", "driver + all Ray processes")]
    print(f"\nsweep benchmark on {os.cpu_count()} cores ({n1} attempts per scaling run)")
    for r in rows:
        print("  " + "  ".join(f"{c:<30}" if i == 0 else f"{c:<12}" for i, c in enumerate(r)))


if __name__ == "__main__":
    main()
