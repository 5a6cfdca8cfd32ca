"""What the driver ships to every worker, once, through Ray's object store: the cell's files and its caches.

Nothing is assumed on a node but the code and the compiled libraries: no path of the driver's, no package folder
(a node's ``example-robot-data`` of another version would resolve ``package://`` to other bytes, a silently
different robot), no cache. So :meth:`Shipment.collect` takes, after ``build_cell`` (and after the driver's
preparation of the cell's caches):

- every file the cell references (URDF — a xacro's expansion —, its meshes, SRDF, joint_limits.yaml, mesh shapes,
  ``.scene``; ``CellSpec.files``), as bytes
  keyed by their sha256 — ``package://`` files too (the UR5's are 7 MB: one transfer per node);
- every file of the cache root whose name holds the cell's content hash (``acm_<hash>.srdf``, the certificate
  tables ``certificates_<hash>_*.npz``, ...), so no node samples its own ACM and every node plans with the
  driver's matrix.

A worker's :meth:`Shipment.install` writes the cache files that are absent or differ (atomically), puts each cell
file, after checking its sha256, at ``<cache>/files/<sha256>/<name>`` (content-addressed: a file is written once
per node), writes the URDF with its ``<mesh filename>``s pointing at those copies to ``<cache>/cells/<hash>/``,
and returns the cell spec with its paths remapped there. ``build_cell(spec, content_hash=shipment.cell_hash)``
then builds the driver's cell (the paths are part of the spec's hash, the bytes are the same).
"""

from __future__ import annotations

import copy
import hashlib
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from binpick_core import BinpickError
from binpick_core.cell.schema import CellSpec
from binpick_core.collision.acm import cache_root
from binpick_core.files import TMP_PREFIX, write_atomic
from binpick_core.cell.geometry_io import urdf_mesh_refs, urdf_with_meshes

URDF_ROLE = "robot.urdf"
CELL_DIR = "cell"  # <sweep>/cell/: the cell's files (Shipment.save), so results.* need no original file
_MESH_ROLE = re.compile(r"^robot\.urdf\.meshes\[\d+\]$")  # reached through the URDF, not a field of the spec


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _set_field(d: dict, role: str, value) -> None:
    """``tool.parts[0].file`` -> ``d["tool"]["parts"][0]["file"] = value`` (the roles of ``CellSpec.files``)."""
    keys = [name or int(i) for name, i in re.findall(r"([^.\[\]]+)|\[(\d+)\]", role)]
    for k in keys[:-1]:
        d = d[k]
    d[keys[-1]] = value


@dataclass(frozen=True)
class Shipment:
    cell_hash: str
    spec: dict  # the cell spec as the driver has it (CellSpec.to_dict), paths as the user gave them
    roles: dict  # role of CellSpec.files (robot.urdf, robot.srdf, obstacles[0].file, ...) -> (sha256, file name)
    urdf_meshes: dict  # <mesh filename> as the URDF writes it -> sha256
    blobs: dict = field(repr=False)  # sha256 -> bytes of every cell file
    cache: dict = field(repr=False)  # cache file name -> bytes

    @property
    def nbytes(self) -> int:
        return sum(map(len, self.blobs.values())) + sum(map(len, self.cache.values()))

    # ---- on the driver ---------------------------------------------------------------------------------
    @staticmethod
    def collect(cell, cache_dir=None) -> "Shipment":
        """The cell's files and its cache files, read now: call it after everything that fills the cache."""
        spec: CellSpec = cell.spec
        hashes = spec.file_hashes()
        blobs, roles = {}, {}
        for role, f in hashes.items():
            data = Path(f["path"]).read_bytes()
            if _sha(data) != f["sha256"]:
                raise BinpickError(f"cell.{role}: {f['path']} changed while the sweep started; rerun")
            blobs[f["sha256"]] = data
            roles[role] = (f["sha256"], os.path.basename(f["path"]))
        if spec.content_hash() != cell.hash:
            raise BinpickError(f"cell: its files changed since the cell was built (hash {cell.hash} -> "
                               f"{spec.content_hash()}); rerun")
        by_path = {f["path"]: f["sha256"] for f in hashes.values()}
        meshes = {raw: by_path[p] for raw, p in urdf_mesh_refs(hashes[URDF_ROLE]["path"],
                                                               spec.robot.package_dirs).items()}
        root = cache_root(cache_dir)
        cache = {p.name: p.read_bytes() for p in sorted(root.glob(f"*{cell.hash}*"))
                 if p.is_file() and not p.name.startswith(TMP_PREFIX)}
        return Shipment(cell.hash, spec.to_dict(), roles, meshes, blobs, cache)

    # ---- in the sweep folder: the cell travels with its results -------------------------------------------
    def save(self, storage) -> None:
        """``<sweep>/cell/``: ``shipment.json`` (what :meth:`install` needs) and every cell file as
        ``files/<sha256>`` (the cache files stay out: a reader rebuilds or re-samples them by the cell hash)."""
        import json
        for sha, data in self.blobs.items():
            if storage.read_bytes(f"{CELL_DIR}/files/{sha}") is None:
                storage.write_bytes(f"{CELL_DIR}/files/{sha}", data)
        storage.write_text(f"{CELL_DIR}/shipment.json", json.dumps(
            {"cell_hash": self.cell_hash, "spec": self.spec, "roles": self.roles, "urdf_meshes": self.urdf_meshes},
            indent=1, sort_keys=True))

    @staticmethod
    def load(storage) -> "Shipment | None":
        """The shipment a sweep folder keeps (:meth:`save`), or None (a folder written before it did)."""
        import json
        data = storage.read_bytes(f"{CELL_DIR}/shipment.json")
        if data is None:
            return None
        d = json.loads(data)
        roles = {role: tuple(v) for role, v in d["roles"].items()}
        blobs = {}
        for sha, _ in roles.values():
            blob = storage.read_bytes(f"{CELL_DIR}/files/{sha}")
            if blob is None:
                raise BinpickError(f"root: {storage.label(CELL_DIR, 'files', sha)} is missing; the sweep folder "
                                   f"is incomplete (copy its cell/ folder too)")
            blobs[sha] = blob
        return Shipment(d["cell_hash"], d["spec"], roles, d["urdf_meshes"], blobs, {})

    # ---- on a worker -----------------------------------------------------------------------------------
    def install(self, cache_dir=None) -> CellSpec:
        """Write this node's copies (see the module doc) and return the cell spec that reads them."""
        root = cache_root(cache_dir)
        for name, data in self.cache.items():
            path = root / name
            if not (path.is_file() and path.read_bytes() == data):
                write_atomic(path, lambda f, data=data: f.write(data))
        local = {}
        for role, (sha, name) in self.roles.items():
            data = self.blobs[sha]
            if _sha(data) != sha:  # (Ray's transport is checked; this is the file's end-to-end identity)
                raise BinpickError(f"cell.{role}: the shipped copy of {name} is damaged (sha256 mismatch)")
            path = root / "files" / sha / name
            if not (path.is_file() and _sha(path.read_bytes()) == sha):
                write_atomic(path, lambda f, data=data: f.write(data))
            local[role] = str(path)
        sha_path = {sha: local[role] for role, (sha, _) in self.roles.items()}
        urdf = urdf_with_meshes(Path(local[URDF_ROLE]).read_text(),
                                {raw: sha_path[sha] for raw, sha in self.urdf_meshes.items()})
        urdf_path = root / "cells" / self.cell_hash / self.roles[URDF_ROLE][1]
        if not (urdf_path.is_file() and urdf_path.read_text() == urdf):
            write_atomic(urdf_path, lambda f: f.write(urdf), text=True)
        local[URDF_ROLE] = str(urdf_path)
        d = copy.deepcopy(self.spec)
        for role, path in local.items():
            if not _MESH_ROLE.match(role):
                _set_field(d, role, path)
        d["robot"]["package_dirs"] = []  # every reference is a local copy now
        d["robot"]["moveit_config"] = None  # its URDF (expanded), SRDF and joint limits are among the copies
        d["robot"]["xacro_args"] = {}
        return CellSpec.from_dict(d)

    def build_cell(self, cache_dir=None):
        """Install, then the driver's cell from this node's copies."""
        from binpick_core.cell.build import build_cell
        return build_cell(self.install(cache_dir), cache_dir, content_hash=self.cell_hash)


def recorded_cell(root: str, cell: CellSpec):
    """The cell a sweep was made with: from the files its folder keeps (``<root>/cell/``, local or a URI; the
    same bytes as the originals, wherever those are now), else — a folder written before it kept them — from the
    paths its record's ``cell`` names."""
    from binpick_core.cell.build import build_cell
    from binpick_core.files import Storage
    shipment = Shipment.load(Storage(root))
    if shipment is not None:
        return shipment.build_cell()
    return build_cell(cell)
