"""The run-level sections of the config as typed sections (``binpick_core.typed``): what a sweep is (``sweep``),
where and how it runs (``ray``, ``output_root``, ``report``), how it is reduced (``weights``, ``reduce``).

The values of these sections live once, in ``conf/`` (``config.yaml`` and the group files, which ``--cfg job``
prints), so no field has a default here; these classes hold the type, the meaning and the checks of every field,
so validation has one rule and the configuration reference (``docs/configuration.md``) is generated from here
together with the composed default values (``python -m tasks.config``).
The planner's section (``binpick_core.planning.planner.PlanSettings``) and the regions (``binpick_core.reachability.grasps``) are the
domain's own, with their defaults in Python (the library uses them without a config); ``tasks/config.py`` gives
Hydra those defaults as its ``planning`` and ``regions`` nodes. The cell's sections are
``binpick_core.cell.schema`` (their reference: docs/bring-your-own-cell.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from binpick_core import BinpickError
from binpick_core.columns import PHI4_MODES
from binpick_core.reachability.grasps import Region
from binpick_core.planning.planner import MAX_TIME_LIMIT, PlanSettings, check_objective, check_planner
from binpick_core.typed import fail, option


def _unique(values, path: str, check=None) -> None:
    if not values:
        fail(path, "give a non-empty list")
    if len(set(values)) != len(values):
        fail(path, f"has duplicates: {list(values)}")
    for v in values:
        if check is not None:
            try:
                check(v)
            except BinpickError as e:
                fail(path, str(e).split(": ", 1)[1])


@dataclass(frozen=True)
class SweepSection:
    """The grid: every planner × objective × region × repetition, in chunks of test grasps (one Ray task and one
    Arrow shard each). Presets: ``conf/sweep/`` (``sweep=tiny|default|thesis_bin|...``)."""
    planners: tuple[str, ...] = option(doc="OMPL planner names (``planner=`` picks one); ``IK``: IK only, no paths")
    objectives: tuple[str, ...] = option(doc="length, clearance, work, statecost (``objective=`` picks one)")
    regions: tuple[str, ...] = option(doc="names under ``regions:`` (``region=`` picks one)")
    repetitions: int = option(doc="runs per test grasp, OR-saturated by the reducer (Alg. 4)", minimum=1,
                              maximum=1000)
    chunk_size: int = option(doc="test grasps per task and shard", minimum=1, maximum=100_000)
    time_limit: float = option(doc="planning budget per solve [s]: OMPL's wall clock (planning.budget=time) or "
                                   "the reference machine's seconds of work (planning.budget=checks, the "
                                   "default; docs/determinism.md); at most a day (OMPL's deadline overflows past "
                                   "~9.2e9 s)", above=0, maximum=MAX_TIME_LIMIT)
    resume: bool = option(doc="reuse the complete shards of an earlier run of the same sweep")
    max_attempts: int = option(doc="the driver refuses a larger sweep before building anything (tasks/size.py); "
                                   "raise it for a bigger run", minimum=1)
    max_memory_gb: float | None = option(doc="the driver refuses a sweep whose estimated driver memory is larger "
                                             "(null: half of this machine's RAM)", above=0)
    dry_run: bool = option(doc="print the sweep's size and time estimate and exit (``--dry-run``)")
    region_overrides: dict[str, Any] = option(factory=dict, doc="per region: keys that replace the region's own "
                                                                "(e.g. a smaller grid for a smoke run)")

    def validate(self, path: str) -> None:
        _unique(self.planners, f"{path}.planners", check_planner)
        _unique(self.objectives, f"{path}.objectives", check_objective)
        _unique(self.regions, f"{path}.regions")


@dataclass(frozen=True)
class RaySection:
    """Where the tasks run (``ray=local|cluster``)."""
    address: str | None = option(doc="null: start a local Ray here; ``auto`` or ``ray://host:10001``: join a "
                                       "running cluster")
    num_cpus: int | None = option(doc="local Ray's worker count (null: all cores; at most this machine's cores "
                                        "unless ``force_num_cpus``)", minimum=1, maximum=1_000_000)
    force_num_cpus: bool = option(doc="accept a ``num_cpus`` above this machine's cores (oversubscribed workers "
                                      "plan slower and reach less within a wall-clock time limit)")
    max_retries: int = option(doc="a task whose worker died is retried this often", minimum=0, maximum=100)
    max_in_flight: int | None = option(doc="tasks queued at once (null: 2 × the cluster's CPUs)", minimum=1,
                                       maximum=1_000_000)
    connect_timeout: float | None = option(doc="seconds to reach ``address`` before failing with one line",
                                           above=0, maximum=3600)


@dataclass(frozen=True)
class WeightsSection:
    """The cost J = α·φ3 + β·φ4 + δ·φ5 of a reachable test grasp (Eq 8.5's log-min-max normalized metrics).
    Not part of the sweep id: re-weighting re-reduces the shards, it does not re-plan them."""
    alpha: float = option(doc="weight of φ3, the path length", minimum=0)
    beta: float = option(doc="weight of φ4, the planning effort", minimum=0)
    delta: float = option(doc="weight of φ5, the execution time", minimum=0)
    phi4: str = option(doc="what φ4 measures: ``checks`` (collision checks: deterministic, the same seed gives "
                                 "the same cost and ranking) or ``time`` (OMPL's wall-clock planning time, the "
                                 "thesis's; varies run to run)", choices=tuple(sorted(PHI4_MODES)))


@dataclass(frozen=True)
class ReduceSection:
    """How shards become the map."""
    allow_partial: bool = option(doc="reduce a sweep with missing shards anyway; the map is labelled partial")


@dataclass(frozen=True, kw_only=True)
class RunSettings:
    """The top level of the config. ``cell`` is checked by its own schema (``binpick_core.cell.schema``)."""
    seed: int = option(doc="every attempt's OMPL seed is derived from this and the attempt's keys", minimum=0,
                       maximum=2**63 - 1)
    output_root: str = option(doc="the sweep lands in <output_root>/<sweep id>/: a folder (made absolute on "
                                         "the driver) or a pyarrow.fs URI (s3://bucket/prefix, gs://...)")
    storage_timeout: float = option(doc="seconds an object-store output_root may take to answer its first write "
                                        "before the run stops with one line (no credentials, a silent endpoint)",
                                    above=0, maximum=3600)
    scan: str | None = option(doc="the cell's scan configuration to plan from (null: its first)")
    store_waypoints: bool = option(doc="keep every path's waypoints in the shards (replay, drawing, re-checks)")
    report: bool = option(doc="build <sweep>/report.html at the end")
    sweep: SweepSection = option(doc="the grid")
    ray: RaySection = option(doc="where the tasks run")
    weights: WeightsSection = option(doc="the reducer's cost weights")
    reduce: ReduceSection = option(doc="the reducer's completeness rule")
    cell: Any = option(doc="the cell (``binpick_core.cell.schema``, docs/bring-your-own-cell.md)")
    planning: PlanSettings = option(doc="the planner's settings")
    regions: dict[str, Region] = option(doc="named test-grasp regions, ``sweep.regions`` picks among them; the "
                                            "thesis's ``bin``, ``voxel_right``, ``voxel_left``, ``workspace`` "
                                            "(``binpick_core.reachability.grasps.THESIS_REGIONS``) or your own")
