"""The driver's shipment is all a node needs: a cell of the user's own files (URDF with absolute/file:// mesh
paths, SRDF, a mesh obstacle, a MoveIt .scene) is built on a "node" whose cache is empty after the files are
deleted, with the driver's hash, geometry, collision matrix (no sampling of its own) and answers."""

import pickle
import shutil

import numpy as np
import pytest

from binpick_core import BinpickError
from binpick_core.cell.build import CellSpec, build_cell
from binpick_core.collision.checker import CollisionChecker
from binpick_core.collision.acm import acm_path
from binpick_core.cell.geometry_io import box_mesh, file_sha256, write_stl
from cell_files import copy_ur5
from tasks.shipment import Shipment

SCENE = """lab
* crate
1
box
0.1 0.1 0.1
-0.5 -0.5 0.05
0 0 0 1
0.5 0.5 0.5 1
.
"""
SRDF = '<robot name="ur5"><disable_collisions link1="base_link" link2="wrist_3_link" reason="User"/></robot>\n'


def own_cell(folder) -> CellSpec:
    d = CellSpec.default().to_dict()
    d["robot"]["urdf"] = copy_ur5(folder / "robot")
    (folder / "ur5.srdf").write_text(SRDF)
    d["robot"]["srdf"] = str(folder / "ur5.srdf")
    write_stl(str(folder / "post.stl"), *box_mesh([0.08, 0.08, 1.8]))
    d["obstacles"][1] = {"name": "kinect_post", "type": "mesh", "file": str(folder / "post.stl"),
                         "xyz": [-0.45, 0.55, 0.10]}
    (folder / "lab.scene").write_text(SCENE)
    d["scene"] = {"file": str(folder / "lab.scene")}
    d["acm"] = {"samples": 200, "seed": 0}
    return CellSpec.from_dict(d)


@pytest.fixture()
def shipped(tmp_path):
    """(the driver's cell, its shipment as a node receives it); the cell's files are gone afterwards."""
    spec = own_cell(tmp_path / "cell")
    cell = build_cell(spec, tmp_path / "driver_cache")
    (tmp_path / "driver_cache" / f"certificates_{cell.hash}_0123.npz").write_bytes(b"tables")
    (tmp_path / "driver_cache" / "certificates_0000000000000000_0123.npz").write_bytes(b"another cell's")
    (tmp_path / "driver_cache" / f".part-x{cell.hash}.tmp").write_bytes(b"a writer's")
    shipment = pickle.loads(pickle.dumps(Shipment.collect(cell, tmp_path / "driver_cache")))  # as Ray ships it
    shutil.rmtree(tmp_path / "cell")
    return cell, shipment


def test_a_node_builds_the_drivers_cell_from_the_shipment_alone(shipped, tmp_path, monkeypatch):
    from binpick_core.collision import acm as acm_module
    cell, shipment = shipped
    assert set(shipment.roles) >= {"robot.urdf", "robot.srdf", "obstacles[1].file", "scene.file"}
    assert len(shipment.urdf_meshes) == 14  # the UR5's 7 links × (visual, collision)
    assert set(shipment.cache) == {acm_path(cell).name, f"certificates_{cell.hash}_0123.npz"}

    def no_sampling(*a, **k):
        raise AssertionError("a node sampled a collision matrix of its own")
    monkeypatch.setattr(acm_module, "compute_acm", no_sampling)
    node_cache = tmp_path / "node_cache"
    node = shipment.build_cell(node_cache)
    assert node.hash == cell.hash and node.geom_links == cell.geom_links
    assert node.acm.disabled == cell.acm.disabled and node.acm.constant == cell.acm.constant
    assert node.acm.allowed("base_link", "wrist_3_link")  # the SRDF's pair, from the shipped SRDF
    assert {"crate", "kinect_post"} <= set(node.geom_links)
    assert (node_cache / f"certificates_{cell.hash}_0123.npz").read_bytes() == b"tables"
    copies = [p for p in (node_cache / "files").rglob("*") if p.is_file()]
    assert len(copies) == len(shipment.blobs) and all(file_sha256(str(p)) == p.parent.name for p in copies)
    a, b = CollisionChecker(cell), CollisionChecker(node)
    Q = np.random.default_rng(3).uniform(cell.lower, cell.upper, (300, cell.nq))
    assert [a.in_collision(q) for q in Q] == [b.in_collision(q) for q in Q]
    assert [a.colliding_pairs(q) for q in Q[:40]] == [b.colliding_pairs(q) for q in Q[:40]]
    assert a.clearance_along(Q[:20], exact=True) == b.clearance_along(Q[:20], exact=True)
    assert shipment.build_cell(node_cache).hash == cell.hash  # a second worker on the node: copies reused


def test_damaged_copies_are_rewritten_and_a_damaged_shipment_is_one_line(shipped, tmp_path):
    cell, shipment = shipped
    node_cache = tmp_path / "node_cache"
    shipment.install(node_cache)
    copy = next(p for p in (node_cache / "files").rglob("*.stl"))
    copy.write_bytes(b"solid broken\nendsolid broken\n")  # a node's copy damaged (disk, another process)
    acm_path(cell, node_cache).write_text("<robot/>")  # a stale matrix: the driver's wins
    assert shipment.build_cell(node_cache).acm.disabled == cell.acm.disabled
    assert file_sha256(str(copy)) == copy.parent.name
    sha = shipment.roles["robot.srdf"][0]
    shipment.blobs[sha] = b"<robot/>"
    with pytest.raises(BinpickError, match=r"^cell.robot.srdf: the shipped copy of ur5.srdf is damaged"):
        shipment.install(tmp_path / "other_node")


def test_files_that_change_after_the_build_are_refused(tmp_path):
    spec = own_cell(tmp_path / "cell")
    cell = build_cell(spec, tmp_path / "cache")
    (tmp_path / "cell" / "ur5.srdf").write_text(SRDF.replace("wrist_3_link", "wrist_2_link"))
    with pytest.raises(BinpickError, match="changed since the cell was built"):
        Shipment.collect(cell, tmp_path / "cache")
