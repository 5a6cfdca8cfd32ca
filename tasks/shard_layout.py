"""The shard layout, in one place: the Arrow schema of a shard's rows (units, frames and meanings per column from
``binpick_core.columns``) and its version, where a chunk's shard lives under a sweep (hive partitions, then the
chunk's index), and the output root's chunk index. The reducer reads back what this module writes."""

from __future__ import annotations

SCHEMA_VERSION = 5  # part of the sweep id. 4: n_checks column; 5: wall_capped
SHARD_DIR = "shards"
PARTITION_KEYS = ("planner", "objective", "region", "rep")  # the hive partitions of a shard's path, read back as columns


def _schemas() -> dict:
    import pyarrow as pa

    from binpick_core.columns import with_field_metadata
    shard = pa.schema([
        ("grasp_id", pa.int64()), ("point_id", pa.int64()), ("orientation_id", pa.int32()),
        ("ix", pa.int32()), ("iy", pa.int32()), ("iz", pa.int32()), ("box", pa.int32()),
        ("x", pa.float64()), ("y", pa.float64()), ("z", pa.float64()),
        ("qx", pa.float64()), ("qy", pa.float64()), ("qz", pa.float64()), ("qw", pa.float64()),
        ("outcome", pa.string()), ("n_branches", pa.int32()), ("n_valid_branches", pa.int32()),
        ("planning_time", pa.float64()), ("simplify_time", pa.float64()), ("path_length", pa.float64()),
        ("waypoints", pa.int32()), ("execution_time", pa.float64()), ("min_clearance", pa.float64()),
        ("seed", pa.int64()), ("goal", pa.list_(pa.float64())), ("path", pa.list_(pa.list_(pa.float64()))),
        ("repaired", pa.bool_()), ("attempt_time", pa.float64()), ("message", pa.string()), ("node", pa.string()),
        ("n_checks", pa.int64()),  # state-validity checks the planner made: a deterministic planning effort
        ("wall_capped", pa.bool_()),  # budget=checks: the wall-clock safety net ended a solve (never silently)
    ])
    partitions = pa.schema(list(zip(PARTITION_KEYS, (pa.string(), pa.string(), pa.string(), pa.int32()))))
    # unit / frame / meaning per column (binpick_core/columns.py)
    return {"SHARD_SCHEMA": with_field_metadata(shard), "PARTITIONING": partitions}


def __getattr__(name: str):
    """``SHARD_SCHEMA`` and ``PARTITIONING`` (Arrow schemas) are built on first use: the paths and the version,
    which the sweep id and a dry run need, load no pyarrow."""
    if name in ("SHARD_SCHEMA", "PARTITIONING"):
        globals().update(_schemas())
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# <output_root>/chunks/<chunk key>: the shard (relative to the output root) that holds that work, so any later
# sweep in the same output root reuses it (SweepSpec.chunk_key says what "the same work" is)
CHUNK_INDEX = "chunks"


def partition_path(planner: str, objective: str, region: str, rep: int, index: int) -> str:
    """Where a chunk's shard lives, relative to ``SHARD_DIR``."""
    parts = "/".join(f"{k}={v}" for k, v in zip(PARTITION_KEYS, (planner, objective, region, rep)))
    return f"{parts}/part-{index:05d}.arrow"


def parse_shard_path(rel: str) -> tuple[str, str, str, int, int] | None:
    """``(planner, objective, region, rep, index)`` of a path under the sweep's root that :func:`partition_path`
    names inside ``SHARD_DIR``, else None (a stray file)."""
    head, *parts = rel.split("/")
    if head != SHARD_DIR or len(parts) != len(PARTITION_KEYS) + 1:
        return None
    *parts, name = parts
    values = []
    for expected, part in zip(PARTITION_KEYS, parts):
        key, eq, value = part.partition("=")
        if key != expected or not eq or not value:
            return None
        values.append(value)
    stem = name.removeprefix("part-").removesuffix(".arrow")
    if not (name.startswith("part-") and name.endswith(".arrow") and len(stem) == 5 and stem.isdigit()
            and values[3].isdigit()):
        return None
    return values[0], values[1], values[2], int(values[3]), int(stem)
