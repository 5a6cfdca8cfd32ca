"""The size of a sweep, from its config alone (nothing is built): attempts, chunks, grasp points, an estimate of
the driver's memory and of the CPU time, and the limits a sweep must stay under (``sweep.max_attempts``,
``sweep.max_memory_gb``).

The driver computes it first, so a grid of 10⁹ points is one line in a second instead of a kernel kill after
minutes of growing lists (docs/robustness.md, "Size before work").
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from binpick_core import BinpickError
from binpick_core.log import note

# Measured CPU time per attempt: the reduced thesis_bin (56,700 attempts of the 12 planner × objective pairs, the
# default checker) took 1874.4 s wall on 2 cores at 28534c1 (docs/performance.md, "thesis_bin: measured end to
# end"): 66 ms CPU per attempt. These machines' speed varies by up to ~1.9×; other cells and planners differ too.
CPU_S_PER_ATTEMPT = 1874.4 * 2 / 56_700
# Driver memory, measured with tracemalloc: a Chunk of the chunk list 240 B; a grasp point of a built grasp set
# 88 B, an orientation 312 B (while built); an attempt's shard row 196 B in Arrow, held by the reducer with about
# two working copies: 600 B. Plus the interpreter with the cell, Ray and pyarrow loaded (~1 GB, measured RSS).
BYTES_PER_CHUNK = 240
BYTES_PER_POINT = 88
BYTES_PER_ORIENTATION = 312
BYTES_PER_ATTEMPT = 600
BASE_BYTES = 1 << 30


def machine_memory() -> int:
    """This machine's physical memory [bytes]."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 8 << 30


def machine_cpus() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


@dataclass(frozen=True)
class SweepSize:
    attempts: int
    chunks: int
    grasps: int  # test grasps over the sweep's regions (points × orientations of each)
    points: int  # grasp points over the sweep's regions
    orientations: int  # over the sweep's regions
    repetitions: int
    pairs: int  # planners × objectives
    memory: int  # bytes, the driver's estimate
    cpu_s: float  # expected CPU time, at CPU_S_PER_ATTEMPT
    worst_cpu_s: float  # every planning attempt using its whole time limit
    cpus: int | None  # the local Ray's workers (None: a cluster, not known before joining it)

    def text(self) -> str:
        """One line for the terminal."""
        wall = (f"wall ~{_duration(self.cpu_s / self.cpus)} on {self.cpus} CPUs (at most "
                f"{_duration(self.worst_cpu_s / self.cpus)} if every attempt uses its time limit)" if self.cpus else
                f"wall: that / the cluster's CPUs (at most {_duration(self.worst_cpu_s)} of CPU)")
        return (f"size: {self.attempts:,} attempts = {self.grasps:,} test grasps ({self.points:,} points, "
                f"{self.orientations:,} orientations) × {self.repetitions} repetitions × {self.pairs} planner-objective "
                f"pairs, in {self.chunks:,} chunks; driver memory ~{_gb(self.memory)}; CPU ~{_duration(self.cpu_s)} "
                f"at {CPU_S_PER_ATTEMPT * 1000:.0f} ms per attempt (measured, thesis_bin); {wall}")


def _gb(n: float) -> str:
    return f"{n / 2**30:.1f} GB" if n < 2**40 else f"{n / 2**40:.3g} TB"


def _duration(s: float) -> str:
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.0f} min"
    if s < 3 * 86400:
        return f"{s / 3600:.1f} h"
    return f"{s / 86400:,.0f} days"


def sweep_size(spec) -> SweepSize:
    """The size of ``spec`` (a ``tasks.spec.SweepSpec``) by arithmetic on its config."""
    sw = spec.sweep
    pairs = len(sw.planners) * len(sw.objectives)
    attempts = chunks = grasps = points = orientations = 0
    for name in sw.regions:
        r = spec.region(name)
        n = spec.n_grasps(name)
        grasps += n
        points += r.n_points
        orientations += len(r.orientations)
        attempts += pairs * sw.repetitions * n
        chunks += pairs * sw.repetitions * math.ceil(n / sw.chunk_size)
    memory = (BASE_BYTES + chunks * BYTES_PER_CHUNK + points * BYTES_PER_POINT
              + orientations * BYTES_PER_ORIENTATION + attempts * BYTES_PER_ATTEMPT)
    planning = attempts * sum(p != "IK" for p in sw.planners) // len(sw.planners)  # IK plans no path
    ray = spec.settings.ray
    cpus = None if ray.address else (ray.num_cpus or machine_cpus())
    return SweepSize(attempts, chunks, grasps, points, orientations, sw.repetitions, pairs, memory,
                     attempts * CPU_S_PER_ATTEMPT, planning * sw.time_limit + attempts * CPU_S_PER_ATTEMPT, cpus)


def check_size(spec, size: SweepSize) -> None:
    """Refuse a sweep above its limits, with one line that says how to raise them."""
    sw = spec.sweep
    if size.attempts > sw.max_attempts:
        raise BinpickError(f"sweep: {size.attempts:,} attempts exceed sweep.max_attempts={sw.max_attempts:,}; make "
                           f"the grid smaller or raise sweep.max_attempts (--dry-run prints the size)")
    limit = (sw.max_memory_gb * 2**30) if sw.max_memory_gb else machine_memory() / 2
    if size.memory > limit:
        raise BinpickError(f"sweep: ~{_gb(size.memory)} of driver memory ({size.chunks:,} chunks) exceeds "
                           f"sweep.max_memory_gb={limit / 2**30:.1f}{'' if sw.max_memory_gb else ' (half the RAM)'}"
                           f"; use fewer or larger chunks or raise sweep.max_memory_gb")


def check_cpus(spec) -> None:
    """A local Ray of more workers than cores plans slower and reaches less within a wall-clock time limit, under
    the same sweep id: refused unless ``ray.force_num_cpus``."""
    ray = spec.settings.ray
    have = machine_cpus()
    if not ray.address and ray.num_cpus and ray.num_cpus > have and not ray.force_num_cpus:
        raise BinpickError(f"ray.num_cpus: {ray.num_cpus} workers on {have} cores plan slower and reach less "
                           f"within the time limit; give at most {have} or set ray.force_num_cpus=true")


def preflight(spec) -> SweepSize:
    """The driver's first act: print the size (stdout for a dry run, with the sweep id; else stderr) and refuse a
    sweep above its limits. Light on imports, so a dry run or a refusal loads nothing the work needs."""
    size = sweep_size(spec)
    if spec.sweep.dry_run:
        print(f"sweep {spec.sweep_id} -> {spec.root.partition('?')[0]}\n{size.text()}")
    else:
        note(size.text())
    check_size(spec, size)
    check_cpus(spec)
    return size
