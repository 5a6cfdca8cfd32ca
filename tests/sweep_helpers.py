"""Shared helpers for the sweep tests."""

from __future__ import annotations

import os

from tasks.config import compose  # noqa: F401  (re-exported for the tests)


def tiny_spec(tmp_path, extra=()):
    from tasks.config import load_spec
    return load_spec(["sweep=tiny", f"output_root={tmp_path}", "report=false", *extra])


def shard_files(root: str) -> list[str]:
    out = []
    for d, _, files in os.walk(os.path.join(root, "shards")):
        out += [os.path.join(d, f) for f in files if f.endswith(".arrow")]
    return sorted(out)


# A tiny sweep, smaller still: 1 x 3 bin points x 9 orientations, 2 repetitions, 18 chunks of 3 attempts.
SMALL = ["sweep.region_overrides.bin.counts=[1,3]", "sweep.region_overrides.bin.orientations.spins_deg=[0]",
         "sweep.chunk_size=3"]
TIMING = ("planning_time",)  # measured, differs run to run; everything else (cost in weights.phi4=checks) must not


def assert_same_map(a, b, skip=TIMING):
    """Two maps equal in every column but the measured ones (NaN equals NaN)."""
    import numpy as np
    assert a.column_names == b.column_names and a.num_rows == b.num_rows
    for c in a.column_names:
        if c in skip:
            continue
        x, y = a[c].to_numpy(zero_copy_only=False), b[c].to_numpy(zero_copy_only=False)
        same = np.array_equal(x, y, equal_nan=True) if x.dtype.kind == "f" else np.array_equal(x, y)
        assert same, c
