"""results.place.hydra_overrides: the command-line overrides of a placement, read back by Hydra's own override
parser (independent truth for the syntax) equal the placement's cell.bin and region configs."""

import math

import pytest
from hydra.core.override_parser.overrides_parser import OverridesParser

from binpick_core.reachability.placement import Placement
from results.place import hydra_overrides


def test_hydra_reads_the_overrides_back_as_the_placements_configs():
    p = Placement(center=(0.1, 0.6, -0.035), yaw=math.pi / 2, inner=(0.26, 0.36), score=80.0, base_distance=0.42,
                  level_z=0.0, level_iz=0, method="interp")
    ov = hydra_overrides(p, "placed", counts=(4, 5))
    parsed = {o.key_or_group: o.value() for o in OverridesParser.create().parse_overrides(ov)}
    assert [o.split("=")[0] for o in ov] == ["++cell.bin.enabled", "++cell.bin.center", "++cell.bin.yaw",
                                             "++cell.bin.inner", "++regions.placed", "sweep.regions"]
    assert parsed["cell.bin.enabled"] is True and parsed["sweep.regions"] == ["placed"]
    b = p.cell_bin()
    assert parsed["cell.bin.center"] == pytest.approx(b["center"], abs=1e-6)
    assert parsed["cell.bin.yaw"] == pytest.approx(b["yaw"], abs=1e-9)
    assert parsed["cell.bin.inner"] == pytest.approx(b["inner"], abs=1e-6)
    region = p.region((4, 5))
    got = parsed["regions.placed"]
    assert set(got) == set(region) and got["type"] == "bin" and got["counts"] == [4, 5]
    for k in ("center", "inner"):
        assert got[k] == pytest.approx(region[k], abs=1e-9)
    assert got["yaw"] == pytest.approx(region["yaw"], abs=1e-9) and got["height"] == pytest.approx(region["height"])
    assert got["orientations"] == region["orientations"]
