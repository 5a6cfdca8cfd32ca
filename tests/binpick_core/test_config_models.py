"""The keyword sections of the Python API (ranking, detector, placement) are models of the one engine: a bad value
anywhere is one BinpickError naming its field, a numpy number is a number, and the defaults live in the model."""

import numpy as np
import pytest

from binpick_core import BinpickError
from binpick_core.ranking.detector import DetectSettings, SceneSettings, detect, make_scene
from binpick_core.ranking.ranker import RankSettings
from binpick_core.reachability.levels import LevelMap
from binpick_core.reachability.placement import PlacementSettings, place_bin


def level():
    xs = ys = np.linspace(-1.0, 1.0, 21)
    return LevelMap(xs, ys, np.full((21, 21), 50.0))


CASES = [
    (lambda: RankSettings(chi=-1), "ranking.chi"),
    (lambda: RankSettings(tolerance=True), "ranking.tolerance"),  # YAML's `yes` is no number
    (lambda: RankSettings(angle_tolerance="wide"), "ranking.angle_tolerance"),
    (lambda: RankSettings(samples=1.5), "ranking.samples"),
    (lambda: RankSettings(estimate="mean"), "ranking.estimate"),
    (lambda: RankSettings(x_ref=(0, 0)), "ranking.x_ref"),
    (lambda: RankSettings(x_ref=(0.0, 0.0, 0.0)), "ranking.x_ref"),
    (lambda: RankSettings(speling=1), "ranking.speling"),
    (lambda: make_scene(0, n_parts=0), "detector.n_parts"),
    (lambda: make_scene(0, standing_fraction=1.5), "detector.standing_fraction"),
    (lambda: make_scene(0, diameter=float("nan")), "detector.diameter"),
    (lambda: make_scene(0, colour="red"), "detector.colour"),
    (lambda: detect(make_scene(0, n_parts=3), camera=(0, 0)), "detector.camera"),
    (lambda: detect(make_scene(0, n_parts=3), per_quadrant=0), "detector.per_quadrant"),
    (lambda: place_bin(level(), step=0), "placement.step"),
    (lambda: place_bin(level(), inner=(0.3, -0.1)), "placement.inner[1]"),
    (lambda: place_bin(level(), method="best"), "placement.method"),
    (lambda: place_bin(level(), samples=(7, True)), "placement.samples[1]"),
]


@pytest.mark.parametrize("call, field", CASES, ids=[f for _, f in CASES])
def test_a_bad_keyword_is_one_error_naming_its_field(call, field):
    with pytest.raises(BinpickError) as e:
        call()
    assert e.value.field == field and str(e.value).startswith(f"{field}: ") and "\n" not in str(e.value)


def test_numpy_numbers_are_numbers_and_the_defaults_are_the_models():
    s = RankSettings(candidates=np.int64(8), tolerance=np.float64(0.1), x_ref=np.array([0.0, 1.0, 0.0]))
    assert (s.candidates, s.tolerance, s.x_ref) == (8, 0.1, (0.0, 1.0, 0.0)) and type(s.candidates) is int
    assert RankSettings(tolerance=float("inf"), phi1_max=0.1).tolerance == float("inf")  # trust every match
    assert len(detect(make_scene(np.int64(3), n_parts=np.int64(4)), camera=np.array([0.55, 0.0, 0.5]))) > 0
    # the functions take their defaults from the models, nowhere else: no keyword equals passing the defaults
    a = detect(make_scene(5))
    b = detect(make_scene(5, **vars(SceneSettings())), **vars(DetectSettings()))
    assert np.array_equal(a.d, b.d) and np.array_equal(a.v, b.v)
    p, q = place_bin(level(), step=0.1), place_bin(level(), **{**vars(PlacementSettings()), "step": 0.1})
    assert (p.center, p.yaw, p.params) == (q.center, q.yaw, q.params)
