"""Provenance, once: what a result depends on besides its config (the source code, the library versions, the
seeds), for the sweep id (``tasks.spec``), the shards' and the map's metadata and the evaluation's cache keys.

- :func:`code_hash`: every source file of ``binpick_core`` and ``tasks`` (the sweep id: an attempt depends on
  the planning code and on this module's seed function).
- :func:`planning_code_hash`: ``binpick_core`` without the ranking side (``RANKING_MODULES``: the map, the
  ranking, the detector): what a *planned* attempt of the evaluation depends on, so re-ranking work does not discard
  its planned ground truth while a changed planner does.
- :func:`attempt_seed` (a sweep's attempts) and :func:`derived_seed` (the evaluation's scenes and poses).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
from importlib import metadata

import binpick_core
import tasks

# The libraries whose numbers an attempt depends on: an upgrade re-plans instead of reusing old shards.
PLANNING_PACKAGES = ("ompl", "pin", "coal", "numpy", "ur-analytic-ik")
RECORDED_PACKAGES = ("ompl", "pin", "coal", "numpy", "pyarrow", "ray", "hydra-core", "ur-analytic-ik", "python-fcl")
# binpick_core modules that rank with a map but never plan: not part of the evaluation's planned-attempt key
# (ranking.py's former content now also lives in grasp_io.py and goal_check.py)
RANKING_MODULES = ("binpick_core/reachability/map.py", "binpick_core/ranking/ranker.py", "binpick_core/ranking/grasp_io.py",
                   "binpick_core/ranking/estimate.py",
                   "binpick_core/ranking/goal_check.py", "binpick_core/ranking/detector.py")


def source_hash(packages=(binpick_core, tasks), skip=(), digits: int = 16) -> str:
    """sha256 over the ``.py`` files of ``packages`` (sub-packages too), each with its path relative to the
    repository, in sorted order; ``skip``: such relative paths left out."""
    h = hashlib.sha256()
    for pkg in packages:
        top = os.path.dirname(os.path.abspath(pkg.__file__))
        for d, dirs, files in os.walk(top):
            dirs[:] = sorted(x for x in dirs if x != "__pycache__")
            for name in sorted(files):
                rel = os.path.relpath(os.path.join(d, name), os.path.dirname(top))
                if name.endswith(".py") and rel.replace(os.sep, "/") not in skip:
                    with open(os.path.join(d, name), "rb") as f:
                        h.update(rel.encode() + b"\0" + f.read())
    return h.hexdigest()[:digits]


def code_hash() -> str:
    """The sweep id's code: all of ``binpick_core`` and ``tasks``."""
    return source_hash()


def planning_code_hash() -> str:
    """The evaluation's planned attempts' code: ``binpick_core`` but the ranking modules (module doc)."""
    return source_hash((binpick_core,), skip=RANKING_MODULES, digits=12)


def package_versions(names=RECORDED_PACKAGES) -> dict:
    """Installed versions of ``names`` (absent ones left out): recorded in every shard and map."""
    out = {}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def planning_versions() -> dict:
    """Versions of the libraries that compute an attempt (part of the sweep id)."""
    v = package_versions(PLANNING_PACKAGES)
    return {name: v.get(name, "absent") for name in PLANNING_PACKAGES}


def attempt_seed(seed: int, planner: str, objective: str, region: str, rep: int, grasp_id: int) -> int:
    """Deterministic per-attempt seed: the same attempt gets the same seed wherever and whenever it runs."""
    h = hashlib.blake2b(f"{seed}|{planner}|{objective}|{region}|{rep}|{grasp_id}".encode(), digest_size=4)
    return int.from_bytes(h.digest(), "big")


def derived_seed(*keys) -> int:
    """The evaluation's seeds (scenes, poses, bootstrap), from its ``--seed`` and the thing seeded."""
    h = hashlib.blake2b("|".join(str(k) for k in ("binpick-evaluate",) + keys).encode(), digest_size=4)
    return int.from_bytes(h.digest(), "big")


def git_head() -> str:
    """The checkout's commit, when there is one (an installed package has none: "")."""
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=os.path.dirname(os.path.abspath(__file__)), timeout=10).stdout.strip()
    except Exception:
        return ""
