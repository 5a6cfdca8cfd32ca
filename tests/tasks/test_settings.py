"""The run-level typed sections: one rule for every field, errors that carry the field path as data, and the
generated reference in docs/configuration.md kept equal to the schema."""

from pathlib import Path

import pytest

from binpick_core import BinpickError
from tasks.config import compose
from tasks.spec import SweepSpec

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("overrides, field", [
    (["sweep.time_limit=-1"], "sweep.time_limit"),
    (["sweep.repetitions=1.5"], "sweep.repetitions"),
    (["sweep.planners=[]"], "sweep.planners"),
    (["sweep.planners=[RRTConnect,RRTConnect]"], "sweep.planners"),
    (["sweep.objectives=[shortest]"], "sweep.objectives"),
    (["ray.max_retries=-1"], "ray.max_retries"),
    (["ray.num_cpus=0"], "ray.num_cpus"),
    (["ray.connect_timeout=0"], "ray.connect_timeout"),
    (["weights.beta=true"], "weights.beta"),
    (["weights.phi4=wall"], "weights.phi4"),
    (["reduce.allow_partial=1"], "reduce.allow_partial"),
    (["seed=-3"], "seed"),
    (["store_waypoints=yes please"], "store_waypoints"),
    (["+ray.adress=auto"], "ray.adress"),
    (["+sede=1"], "sede"),
])
def test_a_bad_field_is_one_error_naming_it(overrides, field):
    with pytest.raises(BinpickError) as e:
        SweepSpec.from_dict(compose(["sweep=tiny", *overrides]))
    assert e.value.field == field and str(e.value).startswith(f"{field}: ")


def test_the_default_config_passes_and_its_values_live_in_conf():
    from tasks.settings import RunSettings
    from binpick_core.typed import from_dict
    cfg = compose()
    s = from_dict(RunSettings, cfg, "")
    assert (s.seed, s.ray.max_retries, s.weights.phi4, s.sweep.repetitions) == (0, 3, "checks", 2)
    with pytest.raises(BinpickError, match="ray: required field is missing"):  # no second home for defaults
        from_dict(RunSettings, {k: v for k, v in cfg.items() if k != "ray"}, "")


def test_the_reference_in_the_docs_is_the_generated_one():
    from tasks.config import configuration_reference
    page = (ROOT / "docs" / "configuration.md").read_text(encoding="utf-8")
    block = page.split("edit tasks/settings.py, not this block -->\n", 1)[1].split("\n<!-- end generated -->", 1)[0]
    assert block == configuration_reference().rstrip()
