"""Hydra at the edge: compose the project's config (CLI overrides syntax) into a plain dict / SweepSpec."""

from __future__ import annotations



def to_plain(cfg) -> dict:
    from omegaconf import OmegaConf
    d = OmegaConf.to_container(cfg, resolve=True)
    d.pop("hydra", None)
    return d


def compose(overrides=()) -> dict:
    """The resolved config for ``python -m sweep <overrides>``, as a plain dict (no Hydra run, no chdir)."""
    from hydra import compose as hcompose
    from hydra import initialize_config_module
    with initialize_config_module(config_module="conf", version_base="1.3"):
        return to_plain(hcompose(config_name="config", overrides=list(overrides)))


def load_spec(overrides=()):
    from tasks.spec import SweepSpec
    return SweepSpec.from_dict(compose(overrides))
