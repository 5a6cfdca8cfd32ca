"""Reduce a sweep: read its shards, build the map (``binpick_core.reduce``), write ``map.parquet`` and the
level figures."""

from __future__ import annotations

import json
import os

import numpy as np
import pyarrow as pa
import pyarrow.dataset as pads
import pyarrow.parquet as pq

from binpick_core.files import write_atomic
from binpick_core.reduce import build_map
from tasks.shards import PARTITIONING
from tasks.spec import package_versions

def load_attempts(root: str, exclude=("path", "goal")) -> pa.Table:
    """Every attempt row of a sweep (hive partitions become columns); bulky list columns left out."""
    ds = pads.dataset(os.path.join(root, "shards"), format="arrow",
                      partitioning=pads.partitioning(PARTITIONING, flavor="hive"))
    return ds.to_table(columns=[c for c in ds.schema.names if c not in exclude])


def write_parquet_atomic(table: pa.Table, path: str) -> None:
    write_atomic(path, lambda f: pq.write_table(table, f))


def summarize(m: pa.Table) -> str:
    """Reachability % per (planner, objective, region) and per z level."""
    cols = {c: m[c].to_numpy(zero_copy_only=False) for c in ("planner", "objective", "region", "iz", "z",
                                                              "reachable", "ik_exists")}
    lines = [f"{'planner':<12} {'objective':<10} {'region':<12} {'grasps':>7} {'IK %':>6} {'path %':>7}   per z level"]
    keys = sorted(set(zip(cols["planner"], cols["objective"], cols["region"])))
    for k in keys:
        sel = (cols["planner"] == k[0]) & (cols["objective"] == k[1]) & (cols["region"] == k[2])
        levels = []
        for iz in sorted(set(cols["iz"][sel])):
            s = sel & (cols["iz"] == iz)
            levels.append(f"z={np.mean(cols['z'][s]):+.2f}:{100 * cols['reachable'][s].mean():.1f}")
        lines.append(f"{k[0]:<12} {k[1]:<10} {k[2]:<12} {sel.sum():>7} {100 * cols['ik_exists'][sel].mean():>6.1f} "
                     f"{100 * cols['reachable'][sel].mean():>7.1f}   {' '.join(levels) if len(levels) > 1 else ''}")
    return "\n".join(lines)


def reduce_sweep(spec, figures: bool = True) -> dict:
    """Reduce a sweep's shards into ``<root>/map.parquet`` (+ figures); returns paths and the summary."""
    attempts = load_attempts(spec.root)
    m = build_map(attempts, spec.raw.get("weights") or {})
    meta = {"sweep_id": spec.sweep_id, "cell_hash": spec.cell_spec().content_hash(),
            "weights": json.dumps(spec.raw.get("weights") or {}), "versions": json.dumps(package_versions()),
            "config": json.dumps(spec.raw, default=str, sort_keys=True)}
    m = m.replace_schema_metadata(meta)
    path = os.path.join(spec.root, "map.parquet")
    write_parquet_atomic(m, path)
    out = {"root": spec.root, "map": path, "summary": summarize(m), "figures": []}
    if figures:
        from results.figures import level_heatmaps
        out["figures"] = level_heatmaps(m, os.path.join(spec.root, "figures"))
    return out
