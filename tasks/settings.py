"""The run-level sections of the config as pydantic sections (``binpick_core.typed``): what a sweep is (``sweep``),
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

from typing import Annotated, Any, Literal

from pydantic import Field, model_validator

from binpick_core import BinpickError
from binpick_core.reachability.grasps import Region
from binpick_core.planning.planner import MAX_TIME_LIMIT, PlanSettings, check_objective, check_planner
from binpick_core.columns import PHI4_MODES
from binpick_core.typed import Bool, Float, Int, Text, fail, section


def _unique(values, path: str, check=None) -> None:
    if len(set(values)) != len(values):
        fail(path, f"has duplicates: {list(values)}")
    for v in values:
        if check is not None:
            try:
                check(v)
            except BinpickError as e:
                fail(path, e.cause if hasattr(e, "cause") else str(e).split(": ", 1)[1])


Names = Annotated[tuple[Text, ...], Field(min_length=1)]
Seconds = Annotated[Float, Field(gt=0, le=3600)]


@section(path="sweep")
class SweepSection:
    """The grid: every planner × objective × region × repetition, in chunks of test grasps (one Ray task and one
    Arrow shard each). Presets: ``conf/sweep/`` (``sweep=tiny|default|thesis_bin|...``)."""
    planners: Names = Field(description="OMPL planner names (``planner=`` picks one); ``IK``: IK only, no paths")
    objectives: Names = Field(description="length, clearance, work, statecost (``objective=`` picks one)")
    regions: Names = Field(description="names under ``regions:`` (``region=`` picks one)")
    repetitions: Int = Field(ge=1, le=1000, description="runs per test grasp, OR-saturated by the reducer (Alg. 4)")
    chunk_size: Int = Field(ge=1, le=100_000, description="test grasps per task and shard")
    time_limit: Annotated[Float, Field(gt=0, le=MAX_TIME_LIMIT)] = Field(
        description="planning budget per solve [s]: OMPL's wall clock (planning.budget=time) or the reference "
                    "machine's seconds of work (planning.budget=checks, the default; docs/determinism.md); at most "
                    "a day (OMPL's deadline overflows past ~9.2e9 s); ``planning.time_limit`` is this value")
    resume: Bool = Field(description="reuse the complete shards of an earlier run of the same sweep")
    max_attempts: Int = Field(ge=1, description="the driver refuses a larger sweep before building anything "
                                                "(tasks/size.py); raise it for a bigger run")
    max_memory_gb: Annotated[Float, Field(gt=0)] | None = Field(
        description="the driver refuses a sweep whose estimated driver memory is larger (null: half of this "
                    "machine's RAM)")
    dry_run: Bool = Field(description="print the sweep's size and time estimate and exit (``--dry-run``)")
    region_overrides: dict[str, dict[str, Any]] = Field(
        description="per region: keys that replace the region's own (e.g. a smaller grid "
                                          "for a smoke run)")

    @model_validator(mode="after")
    def _names(self):
        _unique(self.planners, "planners", check_planner)
        _unique(self.objectives, "objectives", check_objective)
        _unique(self.regions, "regions")
        return self


@section(path="ray")
class RaySection:
    """Where the tasks run (``ray=local|cluster``)."""
    address: Text | None = Field(description="null: start a local Ray here; ``auto`` or ``ray://host:10001``: "
                                             "join a running cluster")
    num_cpus: Annotated[Int, Field(ge=1, le=1_000_000)] | None = Field(
        description="local Ray's worker count (null: all cores; at most this machine's cores unless "
                    "``force_num_cpus``)")
    force_num_cpus: Bool = Field(description="accept a ``num_cpus`` above this machine's cores (oversubscribed "
                                             "workers plan slower and reach less within a wall-clock time limit)")
    max_retries: Int = Field(ge=0, le=100, description="a task whose worker died is retried this often")
    max_in_flight: Annotated[Int, Field(ge=1, le=1_000_000)] | None = Field(
        description="tasks queued at once (null: 2 × the cluster's CPUs)")
    connect_timeout: Seconds = Field(description="seconds to reach ``address`` before failing with one line")


Weight = Annotated[Float, Field(ge=0)]


@section(path="weights")
class WeightsSection:
    """The cost J = α·φ3 + β·φ4 + δ·φ5 of a reachable test grasp (Eq 8.5's log-min-max normalized metrics).
    Not part of the sweep id: re-weighting re-reduces the shards, it does not re-plan them."""
    alpha: Weight = Field(description="weight of φ3, the path length")
    beta: Weight = Field(description="weight of φ4, the planning effort")
    delta: Weight = Field(description="weight of φ5, the execution time")
    phi4: Literal[tuple(sorted(PHI4_MODES))] = Field(
        description="what φ4 measures: ``checks`` (collision checks: deterministic, the same seed gives the same "
                    "cost and ranking) or ``time`` (OMPL's wall-clock planning time, the thesis's; varies run to "
                    "run)")


@section(path="reduce")
class ReduceSection:
    """How shards become the map."""
    allow_partial: Bool = Field(description="reduce a sweep with missing shards anyway; the map is labelled "
                                            "partial")


@section(path="")
class RunSettings:
    """The top level of the config. ``cell`` is checked by its own schema (``binpick_core.cell.schema``)."""
    seed: Annotated[Int, Field(ge=0, le=2**63 - 1)] = Field(description="every attempt's OMPL seed is derived "
                                                                        "from this and the attempt's keys")
    output_root: Text = Field(description="the sweep lands in <output_root>/<sweep id>/: a folder (made absolute "
                                          "on the driver) or a pyarrow.fs URI (s3://bucket/prefix, gs://...)")
    storage_timeout: Seconds = Field(description="seconds an object-store output_root may take to answer its "
                                                 "first write before the run stops with one line (no "
                                                 "credentials, a silent endpoint)")
    scan: Text | None = Field(description="the cell's scan configuration to plan from (null: its first)")
    store_waypoints: Bool = Field(description="keep every path's waypoints in the shards (replay, drawing, "
                                              "re-checks); ``planning.keep_path`` is this value")
    report: Bool = Field(description="build <sweep>/report.html at the end")
    sweep: SweepSection = Field(description="the grid")
    ray: RaySection = Field(description="where the tasks run")
    weights: WeightsSection = Field(description="the reducer's cost weights")
    reduce: ReduceSection = Field(description="the reducer's completeness rule")
    cell: Any = Field(description="the cell (``binpick_core.cell.schema``, docs/bring-your-own-cell.md)")
    planning: PlanSettings = Field(description="the planner's settings")
    regions: dict[str, Region] = Field(description="named test-grasp regions, ``sweep.regions`` picks among "
                                                   "them; the thesis's ``bin``, ``voxel_right``, ``voxel_left``, "
                                                   "``workspace`` (``binpick_core.reachability.grasps."
                                                   "THESIS_REGIONS``) or your own")

    @model_validator(mode="after")
    def _one_place(self):
        """``planning.time_limit`` and ``planning.keep_path`` are interpolations of ``sweep.time_limit`` and
        ``store_waypoints`` (tasks/config.py): a value of their own would be a second place to set them."""
        for name, source, value in (("time_limit", "sweep.time_limit", self.sweep.time_limit),
                                    ("keep_path", "store_waypoints", self.store_waypoints)):
            if getattr(self.planning, name) != value:
                fail(f"planning.{name}", f"is set by {source}, not here")
        return self
