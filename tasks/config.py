"""Compose the project's Hydra config (the command line's override syntax) into a plain dict or a SweepSpec.

The run model's one door to Hydra: the CLI (``sweep``), the presentation commands (``results``) and the tests
compose the same config the same way; below this, everything takes plain data.

Importing this module registers the domain's defaults in Hydra's ConfigStore: ``planning/default`` (the
defaults of ``binpick_core.planning.planner.PlanSettings``, with ``time_limit: ${sweep.time_limit}`` and
``keep_path: ${store_waypoints}``) and ``regions/thesis``
(``binpick_core.reachability.grasps.THESIS_REGIONS``), which ``conf/config.yaml``'s defaults list composes. So the defaults
have one home (the dataclasses the Python API uses directly), ``--cfg job`` still prints every one of them and
``planning.resolution=0.05`` overrides without ``++``.
"""

from __future__ import annotations

import os

from hydra.core.config_store import ConfigStore

from binpick_core.reachability.grasps import THESIS_REGIONS
from binpick_core.planning.planner import PlanSettings
from binpick_core.cell.schema import CELL_SCHEMA_NODE, CellSpec
from binpick_core.typed import defaults, to_dict
from tasks.spec import SweepSpec


# planning keys whose value is another key's: one place to set them (tasks.settings.RunSettings refuses another)
PLANNING_INTERPOLATIONS = {"time_limit": "${sweep.time_limit}", "keep_path": "${store_waypoints}"}


def register_schema_defaults() -> None:
    cs = ConfigStore.instance()
    cs.store(group="planning", name="default", node={**to_dict(PlanSettings()), **PLANNING_INTERPOLATIONS})
    cs.store(group="regions", name="thesis", node={k: to_dict(v) for k, v in THESIS_REGIONS.items()})
    # every default of the cell's schema: a cell YAML composing it (``defaults: [_schema, _self_]``) states only what
    # differs, and every field still shows in ``--cfg job`` and overrides without ``+``
    cs.store(group="cell", name=CELL_SCHEMA_NODE, node=defaults(CellSpec))


register_schema_defaults()


def to_plain(cfg, hydra_cfg=None) -> dict:
    """The composed config as a plain dict, the cell's relative file paths anchored at its YAML's folder
    (``hydra_cfg``: Hydra's own node, ``HydraConfig.get()`` in an app; a compose with ``return_hydra_config``
    holds it)."""
    from omegaconf import OmegaConf
    if "hydra" in cfg:
        hydra_cfg = cfg.hydra if hydra_cfg is None else hydra_cfg
        cfg = OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"])
    d = OmegaConf.to_container(cfg, resolve=True)
    if hydra_cfg is not None and isinstance(d.get("cell"), dict):
        folder = cell_folder(hydra_cfg)
        if folder is not None:
            anchor_cell_paths(d["cell"], folder)
    return d


def cell_folder(hydra_cfg) -> str | None:
    """The folder of the cell YAML the config selected (``cell=<name>``): the first config source (``--config-dir``
    before ``conf/``) holding ``cell/<name>.yaml``."""
    from pathlib import Path
    name = _get(hydra_cfg, "runtime", "choices", "cell")
    if not name:
        return None
    for src in _get(hydra_cfg, "runtime", "config_sources") or ():
        provider, path = _get(src, "schema"), _get(src, "path")
        if provider == "pkg" and path == "conf":
            path = str(Path(__file__).resolve().parents[1] / "conf")
        elif provider != "file":
            continue
        if os.path.isfile(os.path.join(path, "cell", f"{name}.yaml")):
            return os.path.dirname(os.path.abspath(os.path.join(path, "cell", f"{name}.yaml")))
    return None


def _get(node, *keys):
    for k in keys:
        node = node.get(k) if isinstance(node, dict) else getattr(node, k, None)
        if node is None:
            return None
    return node


def anchor_cell_paths(cell: dict, folder: str) -> None:
    """Relative file paths of the cell (``binpick_core.cell.schema.CellSpec.path_fields``) that exist relative to
    the cell YAML's ``folder`` become absolute there; others stay as written (``resolve`` tries the working
    directory, then the project root, and names every place it looked)."""
    from binpick_core.cell.schema import path_fields

    def anchored(p):
        if not isinstance(p, str) or "://" in p or os.path.isabs(p):
            return p
        candidate = os.path.join(folder, p)
        return candidate if os.path.exists(candidate) else p

    for get, put in path_fields(cell):
        put(anchored(get()))


def compose(overrides=(), config_dir: str | None = None) -> dict:
    """The resolved config of ``python -m sweep [--config-dir DIR] <overrides>``, as a plain dict (no Hydra run,
    no chdir)."""
    from hydra import compose as hcompose
    from hydra import initialize_config_module
    extra = [f"hydra.searchpath=[file://{os.path.abspath(config_dir)}]"] if config_dir else []
    with initialize_config_module(config_module="conf", version_base="1.3"):
        return to_plain(hcompose(config_name="config", overrides=list(overrides) + extra, return_hydra_config=True))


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
