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
