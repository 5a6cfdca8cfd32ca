"""Reduce a sweep: read the shards its chunk list names, build the map (``binpick_core.reachability.reduce``), write
``map.parquet`` and the level figures.

Complete or labelled: a sweep with missing or invalid shards is refused with one line (what is missing and the
command that completes it) unless a partial map is asked for (``reduce.allow_partial=true`` /
``--allow-partial``); such a map says ``partial=true`` and how many chunks it lacks in its metadata. Files under
``shards/`` that are no shard of this sweep are ignored with one warning line each.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from binpick_core import BinpickError
from binpick_core.files import TMP_PREFIX, Storage
from binpick_core.log import warn
from binpick_core.reachability.reduce import build_map
from binpick_core.typed import to_dict
from tasks.shard_layout import PARTITIONING, SHARD_DIR, SHARD_SCHEMA, parse_shard_path
from tasks.shards import read_table, scan_shards
from tasks.provenance import package_versions
from tasks.spec import Chunk, SweepRecord, SweepSpec

MAX_WARNINGS = 10


def warn_extra(storage: Storage, extra) -> None:
    for rel in extra[:MAX_WARNINGS]:
        warn(f"ignoring {storage.label(rel)}: not a shard of this sweep (remove it to silence this)")
    if len(extra) > MAX_WARNINGS:
        warn(f"ignoring {len(extra) - MAX_WARNINGS} more such files under {storage.label(SHARD_DIR)}")


def local_sweep(root: str) -> str:
    """A local folder holding the sweep at ``root``: ``root`` itself, or for a URI (``s3://...``) a copy of its
    files (config, run log, map, shards, the cell's files) in ``<cache>/sweeps/<hash of the URI>/``, fetched
    where they differ: the presentation commands read local files; their default outputs land in the copy."""
    import hashlib
    import os

    from binpick_core.collision.acm import cache_root
    from binpick_core.files import is_uri
    if not is_uri(root):
        return root
    storage = Storage(root)
    files = storage.list_files("")
    if not files:
        raise BinpickError(f"root: {storage.label()} holds no files; give a sweep folder (<output_root>/<sweep id>)")
    dest = cache_root() / "sweeps" / hashlib.sha256(root.partition("?")[0].encode()).hexdigest()[:16]
    for rel in files:
        if rel.rsplit("/", 1)[-1].startswith(TMP_PREFIX):
            continue
        data, path = storage.read_bytes(rel), dest / rel
        if data is not None and not (path.is_file() and path.read_bytes() == data):
            Storage(str(path.parent)).write_bytes(path.name, data)
    return os.fspath(dest)


def sweep_spec(storage: Storage) -> SweepSpec | None:
    """The sweep written in ``config.json`` (None for a hand-built folder without one)."""
    record = SweepRecord.read(storage.root, or_map=False)
    return record.spec if record is not None else None


def missing_message(spec: SweepSpec, bad: dict, n_chunks: int, where: str) -> str:
    """One line: how many chunks of which planner/objective/region/rep are missing, and the fix."""
    per = Counter((c.planner, c.objective, c.region, c.rep) for c in bad)
    parts = [f"{p}/{o}/{r} rep {rep}: {n}" for (p, o, r, rep), n in sorted(per.items())]
    shown = ", ".join(parts[:6]) + (f", ... ({len(parts) - 6} more groups)" if len(parts) > 6 else "")
    why = Counter(v if v in ("missing", "wrong schema", "wrong rows") else v.split(" (")[0] for v in bad.values())
    cmd = spec.command or "the same `python -m sweep ...` command"
    return (f"sweep {spec.sweep_id} in {where} is incomplete: {len(bad)} of {n_chunks} chunks missing or invalid "
            f"({shown}; {', '.join(f'{n} {w}' for w, n in why.items())}); complete it with {cmd} (computes only "
            f"these), or reduce what is there with reduce.allow_partial=true / --allow-partial")


def with_partitions(t: pa.Table, c: Chunk) -> pa.Table:
    n = t.num_rows
    t = t.replace_schema_metadata(None)
    for f, v in zip(PARTITIONING, (c.planner, c.objective, c.region, c.rep)):
        t = t.append_column(f.name, pa.array([v] * n, f.type))
    return t


def _hand_built(storage: Storage) -> list[pa.Table]:
    out, extra = [], []
    for rel in storage.list_files(SHARD_DIR):
        if rel.rsplit("/", 1)[-1].startswith(TMP_PREFIX):
            continue
        named = parse_shard_path(rel)  # a hand-built folder (no chunk list): only files named as a chunk maps them
        t = None
        if named:
            try:
                t = read_table(storage, rel)
            except (OSError, pa.ArrowException):
                t = None
        if t is None or not t.schema.remove_metadata().equals(SHARD_SCHEMA):
            extra.append(rel)
            continue
        out.append(with_partitions(t, Chunk(*named, 0, 0)))
    warn_extra(storage, extra)
    return out


def read_attempts(root: str, allow_partial: bool = False, spec: SweepSpec | None = None,
                  warn_extra_files: bool = True) -> tuple[pa.Table, dict]:
    """Every attempt row of a sweep and ``{"partial": bool, "missing_chunks": n, "chunks": n}``. The shards read
    are those of the sweep's chunk list (``config.json``); see the module doc for what is refused."""
    storage = Storage(root)
    spec = spec or sweep_spec(storage)
    if spec is None:
        tables = _hand_built(storage)
        info = {"partial": False, "missing_chunks": 0, "chunks": len(tables)}
    else:
        chunks = spec.chunks()
        good, bad, extra, _tmp = scan_shards(storage, spec, chunks)
        if warn_extra_files:
            warn_extra(storage, extra)
        if bad and not allow_partial:
            raise BinpickError(missing_message(spec, bad, len(chunks), storage.label()))
        if bad:
            warn(f"partial map: {len(bad)} of {len(chunks)} chunks are missing; the map says partial=true")
        tables = [with_partitions(good[c], c) for c in chunks if c in good]
        info = {"partial": bool(bad), "missing_chunks": len(bad), "chunks": len(chunks)}
    if not tables:
        raise BinpickError(f"root: {storage.label(SHARD_DIR)} holds no shard of this sweep; run the sweep first")
    return pa.concat_tables(tables), info


def load_attempts(root: str, exclude=("path", "goal"), allow_partial: bool = False) -> pa.Table:
    """Every attempt row of a sweep (chunk keys become columns); bulky list columns left out."""
    t, _ = read_attempts(root, allow_partial)
    return t.select([c for c in t.column_names if c not in exclude])


def write_parquet_atomic(table: pa.Table, path: str) -> None:
    folder, _, name = path.rpartition("/")
    Storage(folder or ".").write(name, lambda f: pq.write_table(table, f))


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


def reduce_sweep(spec: SweepSpec, figures: bool = True, allow_partial: bool | None = None,
                 root: str | None = None, warn_extra_files: bool = True) -> dict:
    """Reduce a sweep's shards into ``<root>/map.parquet`` (+ figures on a local root); returns paths and the
    summary. ``allow_partial`` defaults to the config's ``reduce.allow_partial``; ``root`` to the spec's."""
    if allow_partial is None:
        allow_partial = spec.settings.reduce.allow_partial
    root = root or spec.root
    storage = Storage(root)
    attempts, info = read_attempts(root, allow_partial, spec, warn_extra_files)
    attempts = attempts.select([c for c in attempts.column_names if c != "path"])  # (goals: the map's rep_goal)
    m = build_map(attempts, to_dict(spec.settings.weights))
    meta = {"sweep_id": spec.sweep_id, "cell_hash": spec.resolved_cell["hash"],
            "weights": json.dumps(to_dict(spec.settings.weights)), "versions": json.dumps(package_versions()),
            "config": json.dumps(spec.record().to_json(), default=str, sort_keys=True),  # tasks.spec.SweepRecord
            "partial": json.dumps(info["partial"]), "missing_chunks": str(info["missing_chunks"]),
            "chunks": str(info["chunks"])}
    m = m.replace_schema_metadata(meta)
    path = storage.write("map.parquet", lambda f: pq.write_table(m, f))
    capped = attempts["wall_capped"] if "wall_capped" in attempts.column_names else None
    out = {"root": root, "map": path, "summary": summarize(m), "figures": [], "partial": info["partial"],
           "missing_chunks": info["missing_chunks"],
           "wall_capped": int(np.sum(capped.to_numpy(zero_copy_only=False))) if capped is not None else 0}
    if figures and storage.local:
        from results.figures import level_heatmaps
        out["figures"] = level_heatmaps(m, storage.path("figures"))
    return out


def read_map(root: str) -> pa.Table:
    """``<root>/map.parquet`` from a local path or URI."""
    storage = Storage(root)
    with storage.open_input("map.parquet") as f:
        return pq.read_table(f)


def main(argv=None) -> int:
    """``python -m results.reduce <sweep root> [--allow-partial]``: rebuild the map from the shards."""
    from results.cli import run_checked
    ap = argparse.ArgumentParser(prog="python -m results.reduce", description=main.__doc__.split(": ", 1)[1])
    ap.add_argument("root", help="sweep folder or URI (<output_root>/<sweep id>)")
    ap.add_argument("--allow-partial", action="store_true", help="reduce a sweep with missing shards (labelled)")
    ap.add_argument("--no-figures", action="store_true")
    a = ap.parse_args(argv)

    def run(a):
        spec = sweep_spec(Storage(a.root))
        if spec is None:
            raise BinpickError(f"root: {a.root} has no config.json; give a sweep folder (<output_root>/<sweep id>)")
        return reduce_sweep(spec, not a.no_figures, a.allow_partial, a.root)

    out, code = run_checked(run, a)
    if out:
        print(out["summary"])
        print(("PARTIAL " if out["partial"] else "") + f"map: {out['map']}")
    return code


if __name__ == "__main__":
    sys.exit(main())
