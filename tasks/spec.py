"""The resolved sweep as typed data: validation, sweep id, grid expansion into chunks.

:class:`SweepSpec` is what the driver builds once from the composed config and what every worker receives: the
typed sections (run settings, cell, planner settings, the sweep's regions) and the provenance fields (sweep id,
command). :class:`SweepRecord` is what is *recorded* of it (``config.json``, the map's ``config`` metadata,
which ``binpick_core.reachability.map`` and the ranking read back) and the one reader of such a record.

The sweep id is the provenance of every shard: it covers the resolved config (minus where and how it runs),
the cell's content (URDF/SRDF bytes included), every source file of ``binpick_core`` and ``tasks`` and the
versions of the libraries that compute an attempt (``tasks.provenance``).

No Hydra here (``tasks/config.py`` composes the config into a plain dict first), so Ray workers and tests can
import it cheaply.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import json
import os
from dataclasses import dataclass, replace

from binpick_core import BinpickError
from binpick_core.cell.build import CellSpec, joint_table
from binpick_core.files import STORAGE_TIMEOUT, join_root, normalize_root
from binpick_core.reachability.grasps import GraspSet, Region, make_grasp_set, region_from_dict
from binpick_core.planning.planner import PlanSettings
from binpick_core.typed import fail, from_dict, to_dict
from tasks.provenance import code_hash, planning_versions
from tasks.settings import RunSettings
from tasks.shard_layout import SCHEMA_VERSION, partition_path

# Never part of the sweep id: where and how it runs, and the reducer's cost weights (re-weighting re-reduces the
# shards; it does not re-plan them).
RUNTIME_ONLY = ("ray", "output_root", "storage_timeout", "report", "weights", "reduce")
RUNTIME_SWEEP_KEYS = ("resume", "max_attempts", "max_memory_gb", "dry_run")  # sweep.* keys of the same kind
# The grid of a sweep (sweep.*): which chunks it holds, not what one of them plans (SweepSpec.chunk_key)
GRID_KEYS = ("planners", "objectives", "regions", "repetitions", "chunk_size", "resume", "region_overrides")


@dataclass(frozen=True)
class Chunk:
    planner: str
    objective: str
    region: str
    rep: int
    index: int
    start: int  # grasp ids [start, stop)
    stop: int

    @property
    def relpath(self) -> str:
        return partition_path(self.planner, self.objective, self.region, self.rep, self.index)

    def __len__(self) -> int:
        return self.stop - self.start


def _resolve_regions(cfg: dict, sw: dict) -> dict:
    """The sweep's regions as recorded: plain, ``sweep.region_overrides`` applied (one level deep, as documented)."""
    regions = cfg.get("regions") or {}
    overrides = sw.get("region_overrides") or {}
    for name in overrides:
        if name not in regions:
            fail(f"sweep.region_overrides.{name}", f"no such region; regions are {sorted(regions)}")
    resolved = {}
    for name in sw["regions"]:
        if name not in regions:
            fail("sweep.regions", f"unknown region {name!r}; define it under regions: or pick one of "
                 f"{sorted(regions)}")
        r = {**copy.deepcopy(regions[name]), **copy.deepcopy(overrides.get(name) or {})}
        # null means "not given" (a bin region's center/yaw/inner: the cell's bin); the record leaves such keys out,
        # as readers of a map's config (binpick_core.reachability.map.bin_spec) take a present key as a value
        resolved[name] = {k: v for k, v in r.items() if v is not None}
    return resolved


@dataclass(frozen=True)
class SweepSpec:
    settings: RunSettings  # the run-level sections (sweep, ray, weights, reduce, seed, scan, ...)
    cell: CellSpec
    planning: PlanSettings  # its time_limit and keep_path are sweep.time_limit and store_waypoints
    regions: dict  # name -> Region (binpick_core.reachability.grasps): the sweep's regions, overrides applied
    output_root: str  # absolute on the driver, or a URI
    sweep_id: str  # stamped by the driver: every worker writes under the same id
    command: str | None  # the command line that made the sweep (the reducer's hint to rerun it)
    resolved_cell: dict  # the cell's spec, its files' paths and hashes, the joint table (CellSpec.resolved)

    # ---- construction & validation --------------------------------------------------------------------
    @staticmethod
    def from_dict(cfg: dict, sweep_id: str | None = None, command: str | None = None,
                  resolved_cell: dict | None = None) -> "SweepSpec":
        """Check the composed config by the one rule (errors name the field) and resolve it. ``sweep_id`` and
        ``resolved_cell``: those a record was made under (:meth:`SweepRecord.from_json`); None computes them."""
        cfg = copy.deepcopy({k: v for k, v in cfg.items() if k != "hydra"})
        settings = from_dict(RunSettings, cfg, "")
        plain = _resolve_regions(cfg, cfg["sweep"])
        regions = {}
        for name, r in plain.items():
            try:
                regions[name] = region_from_dict(r, f"regions.{name}")
            except BinpickError as e:
                if name not in settings.sweep.region_overrides:
                    raise
                fail(e.field, f"{e.cause} (as set by sweep.region_overrides.{name})")
        cell = CellSpec.from_dict(cfg.get("cell"))  # errors name cell.<field>
        if settings.scan is not None and settings.scan not in cell.scan_configurations:
            fail("scan", f"unknown scan configuration {settings.scan!r}; the cell has "
                 f"{list(cell.scan_configurations)}")
        # the resolved cell, with its files' paths and hashes, once (a record keeps its own: its files may be
        # elsewhere now, the sweep folder keeps copies, tasks.shipment)
        if resolved_cell is None:
            resolved_cell = {**cell.resolved(), "joints": joint_table(cell)}
        spec = SweepSpec(settings, cell, settings.planning, regions, normalize_root(settings.output_root), "",
                         command, resolved_cell)
        return replace(spec, sweep_id=sweep_id or spec.identity_hash())

    @staticmethod
    def from_record(cfg: dict) -> "SweepSpec":
        """The spec of a recorded sweep (``config.json``, a map's ``config`` metadata), under the id it was made
        with (the code may have changed since)."""
        return SweepRecord.from_json(cfg).spec

    def record(self) -> "SweepRecord":
        """What config.json and the map's metadata record of this sweep."""
        return SweepRecord(self, planning_versions())

    # ---- views ----------------------------------------------------------------------------------------
    @property
    def sweep(self):
        """The grid section (``tasks.settings.SweepSection``)."""
        return self.settings.sweep

    def cell_spec(self) -> CellSpec:
        return self.cell

    def plan_settings(self) -> PlanSettings:
        return self.planning

    def region(self, name: str) -> Region:
        return self.regions[name]

    def grasp_set(self, region: str) -> GraspSet:
        """The region's test grasps, built once per spec (the driver builds them before the spec ships)."""
        if region not in self._grasp_sets:
            self._grasp_sets[region] = make_grasp_set(self.regions[region], self.cell)
        return self._grasp_sets[region]

    @functools.cached_property
    def _grasp_sets(self) -> dict:
        return {}

    def n_grasps(self, region: str) -> int:
        """The region's number of test grasps, without building them."""
        r = self.regions[region]
        return r.n_points * len(r.orientations)

    def identity(self) -> dict:
        """What the results depend on (not where they are written or which machines compute them): the recorded
        config minus the runtime sections and provenance keys, plus the cell's content, the code and the
        planning libraries' versions."""
        ident = {k: v for k, v in to_dict(self.settings).items() if k not in RUNTIME_ONLY}
        for k in RUNTIME_SWEEP_KEYS + ("region_overrides",):  # (the regions below are resolved)
            ident["sweep"].pop(k, None)
        ident["regions"] = {name: plain_region(r) for name, r in self.regions.items()}
        # the cell by what it is, not where its files are: its description and content hash (every file's sha256)
        ident["cell"] = self.cell.description()
        ident["cell_hash"] = self.resolved_cell["hash"]  # the cell's content hash (from_dict)
        ident["schema_version"] = SCHEMA_VERSION
        ident["code"] = code_hash()  # results depend on the planning code: a change invalidates old shards
        ident["versions"] = planning_versions()
        return ident

    def chunk_key(self, chunk: Chunk) -> str:
        """What a chunk plans (16 hex digits): the sweep's identity (:meth:`identity`: the cell's content, the
        planning settings as a whole, the seed, the scan configuration, the code and the libraries' versions)
        without the grid (which planners, objectives, regions, repetitions, chunk size), plus the chunk's
        planner, objective, region (its resolved definition), repetition and grasp range. Two sweeps in one output
        root share a chunk's shard when its key is equal (``tasks.shards.reuse_chunks``)."""
        ident = copy.deepcopy(self._work_identity)
        ident["regions"] = {chunk.region: ident["regions"].get(chunk.region)}
        ident["chunk"] = {k: v for k, v in chunk.__dict__.items() if k != "index"}
        return hashlib.sha256(json.dumps(ident, sort_keys=True, default=str).encode()).hexdigest()[:16]

    @functools.cached_property
    def _work_identity(self) -> dict:
        ident = self.identity()
        ident["sweep"] = {k: v for k, v in ident["sweep"].items() if k not in GRID_KEYS}
        for k in ("planner", "objective", "region"):  # the command line's picks of the grid
            ident.pop(k, None)
        return ident

    def identity_hash(self) -> str:
        return hashlib.sha256(json.dumps(self.identity(), sort_keys=True, default=str).encode()).hexdigest()[:12]

    @property
    def root(self) -> str:
        """The sweep's folder: a local path or a URI (``binpick_core.files.Storage`` opens either)."""
        return join_root(self.output_root, self.sweep_id)

    def chunks(self) -> list[Chunk]:
        return list(self._chunks)

    @functools.cached_property
    def _chunks(self) -> tuple:
        """Every chunk of the grid, once per process (the driver's list ships with the spec)."""
        out = []
        sw = self.sweep
        sizes = {r: self.n_grasps(r) for r in sw.regions}
        for p in sw.planners:
            for o in sw.objectives:
                for r in sw.regions:
                    for rep in range(sw.repetitions):
                        n = sizes[r]
                        for k, s in enumerate(range(0, n, sw.chunk_size)):
                            out.append(Chunk(p, o, r, rep, k, s, min(s + sw.chunk_size, n)))
        return tuple(out)


def plain_region(region) -> dict:
    """A region as recorded: plain, null keys left out (a bin region's center/yaw/inner null means the cell's bin;
    readers of a map's config, ``binpick_core.reachability.map.bin_spec``, take a present key as a value)."""
    return {k: v for k, v in to_dict(region).items() if v is not None}


@dataclass(frozen=True)
class SweepRecord:
    """What a sweep was, written once (``config.json``, the map's ``config`` metadata) and read back everywhere
    (report, validate, goal check, evaluation, export, place): the typed sections, the resolved cell, the sweep
    id, the command and the planning libraries' versions. :meth:`to_json` is its one written form: the config's
    sections (the sweep's regions resolved) with ``_cell``, ``_sweep_id``, ``_command``, ``_versions``;
    :meth:`from_json` its one reader, which also fills what older records lack."""
    spec: SweepSpec  # (its sweep_id, command and resolved_cell are the record's)
    versions: dict

    @property
    def settings(self) -> RunSettings:
        return self.spec.settings

    @property
    def cell(self) -> CellSpec:
        return self.spec.cell

    @property
    def regions(self) -> dict:
        """name -> Region: the sweep's regions, overrides applied."""
        return self.spec.regions

    def to_json(self) -> dict:
        s = self.spec
        d = to_dict(s.settings)
        d["output_root"] = s.output_root
        d["regions"] = {name: plain_region(r) for name, r in s.regions.items()}
        d["sweep"]["region_overrides"] = {}  # applied: the regions above are resolved
        d.update(_cell=s.resolved_cell, _sweep_id=s.sweep_id, _command=s.command, _versions=self.versions)
        return d

    @staticmethod
    def from_json(d: dict) -> "SweepRecord":
        """The record of ``d`` (a ``to_json``), under the id it was made with."""
        if not isinstance(d, dict):
            fail("config", f"a sweep record is a mapping, got {type(d).__name__}")
        cfg = copy.deepcopy({k: v for k, v in d.items() if not k.startswith("_")})
        # what a record may predate (issue 23, issue 24): its run had none; none of them changes a result or the id
        cfg.setdefault("storage_timeout", STORAGE_TIMEOUT)
        for section, keys in (("sweep", {"max_attempts": 2**62, "max_memory_gb": None, "dry_run": False,
                                         "region_overrides": {}}),
                              ("ray", {"force_num_cpus": False})):
            if isinstance(cfg.get(section), dict):
                for k, v in keys.items():
                    cfg[section].setdefault(k, v)
        if isinstance(cfg.get("planning"), dict) and isinstance(cfg.get("sweep"), dict):  # before the interpolation
            cfg["planning"].setdefault("time_limit", cfg["sweep"].get("time_limit"))
            cfg["planning"].setdefault("keep_path", cfg.get("store_waypoints"))
            cfg["planning"].setdefault("budget", "time")  # sweeps recorded before planning.budget ran on the clock
        cell = d.get("_cell") if isinstance(d.get("_cell"), dict) and "hash" in d["_cell"] else None
        spec = SweepSpec.from_dict(cfg, sweep_id=d.get("_sweep_id"), command=d.get("_command"), resolved_cell=cell)
        return SweepRecord(spec, d.get("_versions") or {})

    @staticmethod
    def read(root: str, or_map: bool = True) -> "SweepRecord | None":
        """The record of a sweep folder (local or a URI): its ``config.json``, else (``or_map``) its map's
        ``config`` metadata; None for a hand-built folder with neither."""
        from binpick_core.files import Storage
        storage = Storage(root)
        data = storage.read_bytes("config.json")
        if data is None and not or_map:
            return None
        if data is None:
            import pyarrow.parquet as pq
            path = os.path.join(root, "map.parquet")
            if "://" in root or not os.path.isfile(path):
                return None
            data = (pq.read_schema(path).metadata or {}).get(b"config")
            if data is None:
                return None
        try:
            d = json.loads(data)
        except ValueError:  # (BinpickError is a ValueError: only the parse is guarded here)
            raise BinpickError(f"root: {storage.label('config.json')} is not valid JSON; rerun the sweep") from None
        return SweepRecord.from_json(d)

    @staticmethod
    def of_map(source) -> "SweepRecord | None":
        """The record a map (a ``ReachabilityMap`` or a map table) carries in its ``config`` metadata (None: a map
        without one)."""
        from binpick_core.reachability.map import table_config
        d = source.config if hasattr(source, "config") else table_config(source)
        return SweepRecord.from_json(d) if d else None
