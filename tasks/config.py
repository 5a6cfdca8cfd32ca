"""Compose the project's Hydra config (the command line's override syntax) into a plain dict or a SweepSpec.

The run model's one door to Hydra: the CLI (``sweep``), the presentation commands (``results``) and the tests
compose the same config the same way; below this, everything takes plain data.

Importing this module registers the domain's defaults in Hydra's ConfigStore: ``planning/default`` (the
defaults of ``binpick_core.planning.planner.PlanSettings`` but the two fields other keys set) and ``regions/thesis``
(``binpick_core.reachability.grasps.THESIS_REGIONS``), which ``conf/config.yaml``'s defaults list composes. So the defaults
have one home (the dataclasses the Python API uses directly), ``--cfg job`` still prints every one of them and
``planning.resolution=0.05`` overrides without ``++``.
"""

from __future__ import annotations

import dataclasses
import os

from hydra.core.config_store import ConfigStore

from binpick_core.reachability.grasps import THESIS_REGIONS
from binpick_core.planning.planner import PlanSettings
from binpick_core.typed import to_dict
from tasks.spec import SweepSpec


def _defaults_without_set_by(section) -> dict:
    d = to_dict(section)
    return {f.name: d[f.name] for f in dataclasses.fields(section) if not f.metadata.get("set_by")}


def register_schema_defaults() -> None:
    cs = ConfigStore.instance()
    cs.store(group="planning", name="default", node=_defaults_without_set_by(PlanSettings()))
    cs.store(group="regions", name="thesis", node={k: to_dict(v) for k, v in THESIS_REGIONS.items()})


register_schema_defaults()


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
    """The generated part of docs/configuration.md: every field but the cell's, with the default the composed
    config gives it."""
    from binpick_core.typed import reference
    from tasks.settings import RunSettings
    return reference(RunSettings, "config", compose())


if __name__ == "__main__":  # python -m tasks.config: the reference in docs/configuration.md
    print(configuration_reference())
