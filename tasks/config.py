"""Compose the project's Hydra config (the command line's override syntax) into a plain dict or a SweepSpec.

The run model's one door to Hydra: the CLI (``sweep``), the presentation commands (``results``) and the tests
compose the same config the same way; below this, everything takes plain data.
"""

from __future__ import annotations

import os

from tasks.spec import SweepSpec


def to_plain(cfg) -> dict:
    from omegaconf import OmegaConf
    d = OmegaConf.to_container(cfg, resolve=True)
    d.pop("hydra", None)
    return d


def compose(overrides=(), config_dir: str | None = None) -> dict:
    """The resolved config of ``python -m sweep [--config-dir DIR] <overrides>``, as a plain dict (no Hydra run,
    no chdir)."""
    from hydra import compose as hcompose
    from hydra import initialize_config_module
    extra = [f"hydra.searchpath=[file://{os.path.abspath(config_dir)}]"] if config_dir else []
    with initialize_config_module(config_module="conf", version_base="1.3"):
        return to_plain(hcompose(config_name="config", overrides=list(overrides) + extra))


def load_spec(overrides=(), config_dir: str | None = None) -> SweepSpec:
    return SweepSpec.from_dict(compose(overrides, config_dir))


def configuration_reference() -> str:
    """The generated part of docs/configuration.md: every run-level field with the default ``conf/`` gives it."""
    from binpick_core.typed import reference
    from tasks.settings import RunSettings
    return reference(RunSettings, "config", compose())


if __name__ == "__main__":  # python -m tasks.config: the reference in docs/configuration.md
    print(configuration_reference())
