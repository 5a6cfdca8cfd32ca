"""Paths relative to the file that names them: a cell YAML's mesh next to it (from any working directory), a
URDF's ``package://<its own package>/...`` meshes without robot.package_dirs; a missing file names every place
looked at."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from binpick_core import BinpickError
from binpick_core.cell.geometry_io import box_mesh, urdf_mesh_refs, urdf_with_meshes, write_stl
from binpick_core.cell.schema import CellSpec
from tasks.config import compose


def _user_cell(folder: Path, obstacle_file: str) -> None:
    (folder / "cell" / "meshes").mkdir(parents=True)
    write_stl(str(folder / "cell" / "meshes" / "crate.stl"), *box_mesh([0.1, 0.1, 0.1]))
    (folder / "cell" / "mine.yaml").write_text(f"""defaults:
  - sintef_ur5
  - _self_
name: mine
obstacles:
  - {{name: crate, type: mesh, file: {obstacle_file}, xyz: [-0.4, -0.4, 0.1]}}
""")


def test_a_mesh_next_to_the_cell_yaml_from_any_working_directory(tmp_path, monkeypatch):
    _user_cell(tmp_path / "cells", "meshes/crate.stl")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    spec = CellSpec.from_dict(compose(["cell=mine"], config_dir=str(tmp_path / "cells"))["cell"])
    assert spec.files()["obstacles[0].file"] == str(tmp_path / "cells" / "cell" / "meshes" / "crate.stl")


def test_a_missing_file_says_where_it_looked(tmp_path, monkeypatch):
    _user_cell(tmp_path / "cells", "meshes/nowhere.stl")
    monkeypatch.chdir(tmp_path)
    spec = CellSpec.from_dict(compose(["cell=mine"], config_dir=str(tmp_path / "cells"))["cell"])
    with pytest.raises(BinpickError) as e:
        spec.files()
    assert str(e.value).startswith("cell.obstacles[0].file: file 'meshes/nowhere.stl' does not exist (looked at "
                                   f"'{tmp_path}/meshes/nowhere.stl', ")
    assert "\n" not in str(e.value)


def test_a_urdf_finds_its_own_package_without_package_dirs(tmp_path):
    """A description package ``my_description/{urdf,meshes}`` whose URDF names its meshes
    ``package://my_description/meshes/...`` (what xacro and CAD exporters write)."""
    from binpick_core.cell.build import robot_models
    pkg = tmp_path / "ws" / "my_description"
    (pkg / "urdf").mkdir(parents=True)
    (pkg / "meshes").mkdir()
    urdf = CellSpec.default().resolved_urdf()
    paths = {}
    for raw, src in urdf_mesh_refs(urdf, ()).items():
        shutil.copyfile(src, pkg / "meshes" / os.path.basename(src))
        paths[raw] = f"package://my_description/meshes/{os.path.basename(src)}"
    (pkg / "urdf" / "robot.urdf").write_text(urdf_with_meshes(Path(urdf).read_text(), paths))
    d = CellSpec.default().to_dict()
    d["robot"]["urdf"] = str(pkg / "urdf" / "robot.urdf")
    spec = CellSpec.from_dict(d)
    meshes = [p for role, p in spec.files().items() if role.startswith("robot.urdf.meshes")]
    assert meshes and all(p.startswith(str(pkg / "meshes")) for p in meshes)
    _, geometry = robot_models(spec)
    assert len(geometry.geometryObjects) == len(robot_models(CellSpec.default())[1].geometryObjects)


def test_the_same_cell_in_another_folder_is_the_same_work(tmp_path):
    """A --config-dir cell moved to another folder: the same sweep id and chunk keys (its files are identified by
    their sha256, not their paths), so an earlier sweep's chunks are reused; another mesh is other work."""
    from tasks.config import load_spec
    _user_cell(tmp_path / "a", "meshes/crate.stl")
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    common = ["cell=mine", "sweep=tiny", f"output_root={tmp_path / 'out'}"]
    a, b = (load_spec(common, config_dir=str(tmp_path / d)) for d in "ab")
    assert a.cell.files()["obstacles[0].file"] != b.cell.files()["obstacles[0].file"]
    assert a.sweep_id == b.sweep_id
    assert [a.chunk_key(c) for c in a.chunks()] == [b.chunk_key(c) for c in b.chunks()]
    write_stl(str(tmp_path / "b" / "cell" / "meshes" / "crate.stl"), *box_mesh([0.1, 0.1, 0.12]))
    c = load_spec(common, config_dir=str(tmp_path / "b"))
    assert c.sweep_id != a.sweep_id and c.chunk_key(c.chunks()[0]) != a.chunk_key(a.chunks()[0])
