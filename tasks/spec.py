"""The resolved sweep as plain data: validation, sweep id, grid expansion into chunks, attempt seeds.

The sweep id is the provenance of every shard: it covers the resolved config (minus where and how it runs),
the cell's content (URDF/SRDF bytes included), every source file of ``binpick_core`` and ``tasks`` (the planning
code and this file's seed function) and the versions of the libraries that compute an attempt.

No Hydra here (``sweep/__main__.py`` converts the DictConfig to a plain dict first), so Ray workers and
tests can import it cheaply.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
from dataclasses import dataclass
from importlib import metadata

from binpick_core import BinpickError, checked_number
from binpick_core.cell import CellSpec, joint_table
from binpick_core.files import join_root, normalize_root
from binpick_core.grasps import make_grasp_set
from binpick_core.planning import PlanSettings
from binpick_core.typed import from_dict
from tasks.settings import RunSettings

# Never part of the sweep id: where and how it runs, and the reducer's cost weights (re-weighting re-reduces the
# shards; it does not re-plan them).
RUNTIME_ONLY = ("ray", "output_root", "report", "weights", "reduce")
SCHEMA_VERSION = 4  # 4: n_checks column
# The libraries whose numbers an attempt depends on: an upgrade re-plans instead of reusing old shards.
PLANNING_PACKAGES = ("ompl", "pin", "coal", "numpy", "ur-analytic-ik")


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
        return (f"planner={self.planner}/objective={self.objective}/region={self.region}/rep={self.rep}/"
                f"part-{self.index:05d}.arrow")

    def __len__(self) -> int:
        return self.stop - self.start


def _fail(field: str, msg: str):
    raise BinpickError(f"{field}: {msg}")


def _check_region_heights(regions: dict) -> None:
    """A bin region's grasp points are ``height`` above the inner bottom: below it they are inside the floor."""
    for name, r in regions.items():
        if isinstance(r, dict) and r.get("type") == "bin" and r.get("height") is not None:
            checked_number(r["height"], f"regions.{name}.height", minimum=0)


@dataclass(frozen=True)
class SweepSpec:
    raw: dict  # the resolved plain config

    # ---- construction & validation --------------------------------------------------------------------
    @staticmethod
    def from_dict(cfg: dict) -> "SweepSpec":
        cfg = copy.deepcopy(cfg)
        # every run-level field's type, range and spelling, by the one rule of binpick_core.typed
        from_dict(RunSettings, {k: v for k, v in cfg.items() if not k.startswith("_") and k != "hydra"}, "")
        sw = cfg["sweep"]
        cfg["output_root"] = normalize_root(cfg.get("output_root") or "outputs")  # absolute, on the driver
        regions = cfg.get("regions") or {}
        overrides = sw.get("region_overrides") or {}
        for name in list(overrides):
            if name not in regions:
                _fail(f"sweep.region_overrides.{name}", f"no such region; regions are {sorted(regions)}")
        resolved = {}
        for name in sw["regions"]:
            if name not in regions:
                _fail("sweep.regions", f"unknown region {name!r}; define it under regions: or pick one of "
                      f"{sorted(regions)}")
            r = copy.deepcopy(regions[name])
            r.update(overrides.get(name) or {})
            resolved[name] = r
        cfg["regions"] = resolved
        _check_region_heights(resolved)
        sw.pop("region_overrides", None)
        spec = SweepSpec(cfg)
        spec.plan_settings()  # validates planning.*
        cell_spec = spec.cell_spec()  # validates cell.*
        if cfg.get("scan") is not None and cfg["scan"] not in cell_spec.scan_configurations:
            _fail("scan", f"unknown scan configuration {cfg['scan']!r}; the cell has "
                  f"{list(cell_spec.scan_configurations)}")
        for name, r in resolved.items():
            try:
                make_grasp_set(r, cell_spec)
            except BinpickError as e:  # "region.counts: ..." -> "regions.bin.counts: ..."
                where = f" (as set by sweep.region_overrides.{name})" if overrides.get(name) else ""
                field, msg = str(e).split(": ", 1)
                _fail(f"regions.{name}{field.removeprefix('region')}", msg + where)
        # the resolved cell, with its files' paths and hashes: config.json and the map's metadata record it
        spec.raw["_cell"] = {**cell_spec.resolved(), "joints": joint_table(cell_spec)}
        spec.raw["_sweep_id"] = spec.sweep_id
        return spec

    # ---- views ----------------------------------------------------------------------------------------
    @property
    def sweep(self) -> dict:
        return self.raw["sweep"]

    def cell_spec(self) -> CellSpec:
        """The typed cell (``binpick_core.cell_schema``; errors name ``cell.<field>``)."""
        return CellSpec.from_dict(self.raw.get("cell"))

    def plan_settings(self) -> PlanSettings:
        p = dict(self.raw.get("planning") or {})
        p["time_limit"] = float(self.sweep["time_limit"])
        p["keep_path"] = bool(self.raw.get("store_waypoints", False))
        known = set(PlanSettings.__dataclass_fields__)
        for k in p:
            if k not in known:
                _fail(f"planning.{k}", f"unknown setting; known are {sorted(known - {'time_limit', 'keep_path'})}")
        try:
            return PlanSettings(**p)
        except BinpickError as e:
            msg = str(e)
            raise BinpickError(msg.replace("planning.time_limit", "sweep.time_limit")) from None

    def grasp_set(self, region: str):
        return make_grasp_set(self.raw["regions"][region], self.cell_spec())

    @property
    def output_root(self) -> str:
        return normalize_root(self.raw.get("output_root") or "outputs")

    def identity(self) -> dict:
        """What the results depend on (not where they are written or which machines compute them)."""
        ident = {k: v for k, v in self.raw.items() if k not in RUNTIME_ONLY and k != "hydra" and not k.startswith("_")}
        ident = copy.deepcopy(ident)
        ident["sweep"].pop("resume", None)
        ident["cell_hash"] = self.cell_spec().content_hash()
        ident["schema_version"] = SCHEMA_VERSION
        ident["code"] = code_hash()  # results depend on the planning code: a change invalidates old shards
        ident["versions"] = planning_versions()
        return ident

    @property
    def sweep_id(self) -> str:
        """Stamped by the driver (``from_dict``) so that every worker writes under the same id."""
        if "_sweep_id" in self.raw:
            return self.raw["_sweep_id"]
        return hashlib.sha256(json.dumps(self.identity(), sort_keys=True, default=str).encode()).hexdigest()[:12]

    @property
    def root(self) -> str:
        """The sweep's folder: a local path or a URI (``binpick_core.files.Storage`` opens either)."""
        return join_root(self.output_root, self.sweep_id)

    def chunks(self) -> list[Chunk]:
        out = []
        cs = self.sweep["chunk_size"]
        sizes = {r: len(self.grasp_set(r)) for r in self.sweep["regions"]}
        for p in self.sweep["planners"]:
            for o in self.sweep["objectives"]:
                for r in self.sweep["regions"]:
                    for rep in range(self.sweep["repetitions"]):
                        n = sizes[r]
                        for k, s in enumerate(range(0, n, cs)):
                            out.append(Chunk(p, o, r, rep, k, s, min(s + cs, n)))
        return out


def code_hash() -> str:
    """Hash of every source file that computes an attempt: all of ``binpick_core`` and ``tasks`` (sub-packages
    too; ``tasks/spec.py`` holds the attempt-seed function)."""
    import binpick_core
    import tasks
    h = hashlib.sha256()
    for pkg in (binpick_core, tasks):
        top = os.path.dirname(os.path.abspath(pkg.__file__))
        for d, dirs, files in os.walk(top):
            dirs[:] = sorted(x for x in dirs if x != "__pycache__")
            for name in sorted(files):
                if name.endswith(".py"):
                    rel = os.path.relpath(os.path.join(d, name), os.path.dirname(top))
                    with open(os.path.join(d, name), "rb") as f:
                        h.update(rel.encode() + b"\0" + f.read())
    return h.hexdigest()[:16]


def planning_versions() -> dict:
    """Versions of the libraries that compute an attempt (part of the sweep id)."""
    v = package_versions(PLANNING_PACKAGES)
    return {name: v.get(name, "absent") for name in PLANNING_PACKAGES}


def attempt_seed(seed: int, planner: str, objective: str, region: str, rep: int, grasp_id: int) -> int:
    """Deterministic per-attempt seed: the same attempt gets the same seed wherever and whenever it runs."""
    h = hashlib.blake2b(f"{seed}|{planner}|{objective}|{region}|{rep}|{grasp_id}".encode(), digest_size=4)
    return int.from_bytes(h.digest(), "big")


def package_versions(names=("ompl", "pin", "coal", "numpy", "pyarrow", "ray", "hydra-core", "ur-analytic-ik",
                            "python-fcl")) -> dict:
    out = {}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out
