"""Cells that are wrong fail: an obstacle through the robot's fixed base, grasp regions beyond the arm's reach.
Truth: the base mesh's own vertices (how deep a box cuts into it), the UR5's link offsets from its data sheet
(the reach bound), forward kinematics of random configurations (the bound holds)."""

import numpy as np
import pytest

from binpick_core import BinpickError
from binpick_core.cell.build import CellSpec, build_cell, check_reach, reach_envelope
from binpick_core.reachability.grasps import make_grasp_set

# UR5 (data sheet / DH): shoulder offset, upper arm (0.425 with the 0.1197 step), forearm, wrist 1 → 2, 2 → 3,
# flange; and this cell's TCP (0, 0.06, 0.325) in tool0
UR5_REACH = (0.13585 + np.hypot(0.1197, 0.425) + 0.39225 + 0.093 + 0.09465 + 0.0823 + np.hypot(0.06, 0.325))
UR5_SHOULDER = np.array([0.0, 0.0, 0.089159])


def thesis_with(**changes) -> CellSpec:
    d = CellSpec.default().to_dict()
    d.update(changes)
    d["acm"] = {"samples": 100, "seed": 0}
    return CellSpec.from_dict(d)


def test_a_box_through_the_base_is_one_line_naming_it_and_the_link(cell, tmp_path):
    base = next(go for go in cell.mesh_model.geometryObjects if go.parentJoint == 0)
    top = (np.asarray(base.geometry.vertices()) @ base.placement.rotation.T + base.placement.translation)[:, 2].max()
    crate = {"name": "crate", "type": "box", "size": [0.1, 0.1, 0.1], "xyz": [0.05, 0.0, 0.05]}  # bottom at z = 0
    with pytest.raises(BinpickError) as e:
        build_cell(thesis_with(obstacles=[crate]), tmp_path)
    msg = str(e.value)
    assert msg.startswith("cell: crate overlaps the robot's fixed base_link by ") and "\n" not in msg
    assert "cuts through the robot's base" in msg and "cell.obstacles[0]" in msg
    depth = float(msg.split(" by ")[1].split(" mm")[0])
    assert depth == pytest.approx(top * 1000, abs=0.5)  # to separate them, lift the box over the base mesh's top


def test_the_surface_the_robot_stands_on_may_touch_its_base_not_cut_into_it(cell, tmp_path):
    assert "pedestal" in cell.geom_links  # the thesis pedestal (top at z = -0.1 mm; the base mesh dips 3 mm)
    floor = {"name": "floor", "type": "plane"}
    no_bin = {**CellSpec.default().to_dict()["bin"], "enabled": False}  # the thesis bin stands below z = 0
    assert "floor" in build_cell(thesis_with(obstacles=[floor], bin=no_bin), tmp_path).geom_links  # flush at z = 0
    with pytest.raises(BinpickError, match=r"^cell: floor overlaps the robot's fixed base_link by 13\.0 mm"):
        build_cell(thesis_with(obstacles=[{**floor, "xyz": [0.0, 0.0, 0.01]}], bin=no_bin), tmp_path)  # + 3 mm dip


def test_the_reach_bound_of_the_ur5_is_its_link_offsets_and_holds(cell):
    centre, radius, joint = reach_envelope(cell)
    assert joint == "shoulder_pan_joint" and np.allclose(centre, UR5_SHOULDER)
    assert radius == pytest.approx(UR5_REACH, abs=1e-9)
    Q = np.random.default_rng(0).uniform(cell.lower, cell.upper, (5000, cell.nq))
    d = [np.linalg.norm(cell.tcp_pose(q)[:3, 3] - centre) for q in Q]
    # a bound (1.248 m sampled: the offsets across the arm do not add up straight), not a vacuous one
    assert 0.75 * radius < max(d) <= radius


def test_a_bin_5_m_away_is_refused_and_a_bin_half_out_of_reach_warned_of(cell, capsys):
    far = make_grasp_set({"type": "bin", "counts": [2, 3], "center": [5.0, 0.0, 0.0]}, cell.spec)
    with pytest.raises(BinpickError) as e:
        check_reach(cell, far.points.xyz, "regions.bin")
    assert str(e.value).startswith("regions.bin: all 6 grasp points are farther than 1.57 m from the robot's "
                                   "shoulder_pan_joint") and "no grasp can be reached" in str(e.value)
    half = make_grasp_set({"type": "bin", "counts": [4, 5], "center": [UR5_REACH, 0.0, UR5_SHOULDER[2] - 0.035]},
                          cell.spec)
    out = np.linalg.norm(half.points.xyz - UR5_SHOULDER, axis=1) > UR5_REACH  # by hand
    assert 0.3 < out.mean() < 0.7
    capsys.readouterr()
    assert check_reach(cell, half.points.xyz, "regions.bin") == pytest.approx(out.mean())
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"warning: regions.bin: {out.mean():.0%} of the grasp points "
                                                   f"({out.sum()} of 20) are farther than 1.57 m"), lines
    assert check_reach(cell, make_grasp_set({"type": "bin"}, cell.spec).points.xyz, "regions.bin") == 0.0
    assert not capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sintef_ur5", "no_bin", "ur10", "panda"])
def test_every_shipped_cell_and_region_passes(name):
    """Every cell builds (no obstacle through its base, no bin through the robot); no region of conf/ is refused,
    and the cell's own bin is within reach (the thesis voxels reach past the UR5's and the Panda's reach: a
    warning)."""
    from tasks.config import compose
    cfg = compose([f"cell={name}"])
    cell = build_cell(CellSpec.from_dict(cfg["cell"]))
    for region, r in cfg["regions"].items():
        beyond = check_reach(cell, make_grasp_set(r, cell.spec).points.xyz, f"regions.{region}")
        assert region != "bin" or beyond == 0.0, beyond
    Q = np.random.default_rng(1).uniform(cell.lower, cell.upper, (2000, cell.nq))
    centre, radius, _ = reach_envelope(cell)
    assert max(np.linalg.norm(cell.tcp_pose(q)[:3, 3] - centre) for q in Q) <= radius
