"""A user's own robot files: the UR5's URDF and meshes copied into a folder of the test's, referenced by absolute
paths and ``file://`` URIs (what a URDF exported from a CAD tool or xacro on another machine has), so that the
cell depends on that folder and on nothing installed."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from binpick_core.cell.schema import CellSpec
from binpick_core.cell.geometry_io import urdf_mesh_refs, urdf_with_meshes


def copy_ur5(folder) -> str:
    """The thesis UR5 in ``folder`` (URDF + meshes); returns the URDF's path."""
    folder = Path(folder)
    urdf = CellSpec.default().resolved_urdf()
    (folder / "meshes").mkdir(parents=True, exist_ok=True)
    paths = {}
    for i, (raw, src) in enumerate(sorted(urdf_mesh_refs(urdf, ()).items())):
        dst = folder / "meshes" / f"{i:02d}_{os.path.basename(src)}"
        shutil.copyfile(src, dst)
        paths[raw] = ("file://" if i % 2 else "") + str(dst)
    out = folder / "my_ur5.urdf"
    out.write_text(urdf_with_meshes(Path(urdf).read_text(), paths))
    return str(out)
