"""Shared helpers for the sweep tests: compose the real Hydra config, run a sweep, recompute serially."""

from __future__ import annotations

import os
from pathlib import Path

CONF = str(Path(__file__).resolve().parents[1] / "conf")


def compose(overrides=()) -> dict:
    from hydra import compose as hcompose
    from hydra import initialize_config_dir
    from omegaconf import OmegaConf
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = hcompose(config_name="config", overrides=list(overrides))
    d = OmegaConf.to_container(cfg, resolve=True)
    d.pop("hydra", None)
    return d


def tiny_spec(tmp_path, extra=()):
    from sweep.spec import SweepSpec
    return SweepSpec.from_dict(compose(["sweep=tiny", f"output_root={tmp_path}", *extra]))


def shard_files(root: str) -> list[str]:
    out = []
    for d, _, files in os.walk(os.path.join(root, "shards")):
        out += [os.path.join(d, f) for f in files if f.endswith(".arrow")]
    return sorted(out)
