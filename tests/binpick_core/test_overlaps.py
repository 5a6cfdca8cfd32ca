"""Cells checked before any plan: fixed bodies (bin, table, obstacles, scene objects) deeper into each other than
OVERLAP_TOL are one error naming both, unless the cell declares the contact; the cell figure refuses such a cell
with the same line and draws it once the contact is declared. Depths are hand-computed from the boxes."""

from __future__ import annotations

import pytest

from binpick_core import BinpickError
from binpick_core.cell.build import CellSpec, build_cell

SUNK = "cell: bin and table overlap (by 25.0 mm; tolerance 1 mm): move one, or declare the contact (bin.rests_on: table)"


def _thesis(**changes):
    d = CellSpec.default().to_dict()
    d["acm"]["samples"] = 200
    for path, value in changes.items():
        *keys, last = path.split(".")
        node = d
        for k in keys:
            node = node[int(k)] if k.isdigit() else node[k]
        node[last] = value
    return d


def test_the_thesis_bin_rests_on_its_table_within_the_tolerance(tmp_path):
    build_cell(_thesis(), cache_dir=tmp_path)  # floor bottom = table top = -0.045 m: touching, no overlap


def test_a_bin_sunk_25_mm_into_the_table_is_one_line(tmp_path):
    # the bin floor's bottom at -0.035 - 0.025 - 0.01 = -0.07 m, the table top at -0.045 m: 25 mm deep
    with pytest.raises(BinpickError) as e:
        build_cell(_thesis(**{"bin.center": [0.55, 0.0, -0.06]}), cache_dir=tmp_path)
    assert str(e.value) == SUNK
    build_cell(_thesis(**{"bin.center": [0.55, 0.0, -0.06], "bin.rests_on": "table"}), cache_dir=tmp_path)


def test_joined_obstacles_need_their_contact_declared(tmp_path):
    with pytest.raises(BinpickError, match=r"^cell: kinect_post and kinect_arm overlap \(by 40.0 mm"):
        build_cell(_thesis(**{"obstacles.2.touches": []}), cache_dir=tmp_path)  # the arm's end is in the post
    with pytest.raises(BinpickError, match=r"declared contact names 'shelf', which is no fixed body"):
        build_cell(_thesis(**{"bin.rests_on": "shelf"}), cache_dir=tmp_path)


def test_a_scene_object_is_an_obstacle_of_the_check(tmp_path):
    scene = tmp_path / "s.scene"
    # a 0.2 m box centred 0.05 m above the table top's centre: 0.05 m into the table
    scene.write_text("s\n* crate\n1\nbox\n0.2 0.2 0.2\n0.65 0 0.005\n0 0 0 1\n0 0 0 0\n.\n")
    with pytest.raises(BinpickError, match=r"^cell: table and crate overlap \(by 50.0 mm"):
        build_cell(_thesis(scene={"file": str(scene), "pose": {"xyz": [0, 0, 0], "rpy": [0, 0, 0]}}),
                   cache_dir=tmp_path)


def test_the_cell_figure_refuses_the_sunk_bin_with_the_same_line_and_draws_it_declared(tmp_path, capsys):
    from results.cell_figure import main
    out = tmp_path / "sunk.png"
    assert main(["--out", str(out), "cell.acm.samples=200", "cell.bin.center=[0.55,0.0,-0.06]"]) == 2
    assert capsys.readouterr().err.strip() == f"error: {SUNK}" and not out.exists()
    assert main(["--out", str(out), "cell.acm.samples=200", "cell.bin.center=[0.55,0.0,-0.06]",
                 "cell.bin.rests_on=table"]) == 0
    assert out.stat().st_size > 50_000
