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
    (["planning.resolution=0"], "planning.resolution"),
    (["planning.min_waypoints=1"], "planning.min_waypoints"),
    (["planning.checker=fast"], "planning.checker"),
    (["planning.certify=yes"], "planning.certify"),
    (["planning.time_limit=3"], "planning.time_limit"),  # ${sweep.time_limit}: set there, one place only
    (["planning.keep_path=true"], "planning.keep_path"),  # ${store_waypoints}
    (["regions.bin.height=-0.01"], "regions.bin.height"),
    (["regions.bin.orientations.tilts=2"], "regions.bin.orientations.tilts"),
    (["regions.bin.type=sphere"], "regions.bin.type"),
    (["regions.voxel_right.boxes=[]"], "regions.voxel_right.boxes"),
    (["+regions.bin.heigth=0.1"], "regions.bin.heigth"),
    (["sweep.region_overrides.bin.counts=[0,3]"], "regions.bin.counts[0]"),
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


def test_planning_and_regions_defaults_have_one_home_and_override_without_plus():
    """conf/ holds no planning or region values: Hydra's nodes come from the dataclasses, and documented keys
    override without ``++``."""
    import yaml
    conf = yaml.safe_load((ROOT / "conf" / "config.yaml").read_text())
    assert "planning" not in conf and "regions" not in conf
    spec = SweepSpec.from_dict(compose(["sweep=tiny", "planning.resolution=0.05", "regions.bin.yaw=0.3",
                                        "sweep.time_limit=1.5", "store_waypoints=true"]))
    assert spec.planning.resolution == 0.05 and spec.planning.time_limit == 1.5 and spec.planning.keep_path
    assert spec.regions["bin"].yaw == 0.3 and spec.regions["bin"].counts == (2, 3)  # tiny's override kept


def test_cfg_job_prints_the_schema_defaults():
    import subprocess
    import sys
    import yaml
    r = subprocess.run([sys.executable, "-m", "sweep", "--cfg", "job"], capture_output=True, text=True, timeout=120,
                       cwd=ROOT)
    assert r.returncode == 0, r.stderr
    job = yaml.safe_load(r.stdout)
    # the thesis's values, written here independently of the dataclasses (docs/configuration.md, seed §7.3/§7.5.1)
    assert job["planning"]["resolution"] == 0.03 and job["planning"]["min_waypoints"] == 10
    assert job["planning"]["checker"] == "filtered" and job["planning"]["per_motion"] is True  # perf's defaults
    assert job["regions"]["bin"]["counts"] == [14, 20] and job["regions"]["bin"]["height"] == 0.035
    assert job["regions"]["voxel_left"]["boxes"][0]["index_offset"] == [0, 5, 0]


def test_the_thesis_regions_have_the_thesis_sizes():
    from binpick_core.reachability.grasps import THESIS_REGIONS, make_grasp_set
    n = {k: len(make_grasp_set(r)) for k, r in THESIS_REGIONS.items()}
    # 14 × 20 points × 27 orientations; a 6 × 6 × 11 voxel × 27; both voxels (seed §7.3, §7.5.1)
    assert n == {"bin": 7560, "voxel_right": 10692, "voxel_left": 10692, "workspace": 21384}


def test_workers_receive_the_typed_spec_and_a_record_keeps_its_id(monkeypatch):
    import json
    import pickle

    import tasks.spec as spec_mod
    from binpick_core.reachability.grasps import BinRegion
    spec = SweepSpec.from_dict(compose(["sweep=tiny"]))
    shipped = pickle.loads(pickle.dumps(spec))  # what Ray hands a worker
    assert shipped == spec and isinstance(shipped.regions["bin"], BinRegion)
    assert len(shipped.chunks()) == len(spec.chunks()) == 2 * 108 // 12
    monkeypatch.setattr(spec_mod, "code_hash", lambda: "other-code")
    record = spec.record().to_json()
    again = SweepSpec.from_record(json.loads(json.dumps(record)))  # as config.json holds it
    assert again.sweep_id == spec.sweep_id == record["_sweep_id"]  # the id it was made under
    assert again.chunk_key(spec.chunks()[3]) == spec.chunk_key(spec.chunks()[3]) and again.regions == spec.regions
    assert again.record().to_json() == {**record, "_versions": again.record().versions}
    assert SweepSpec.from_dict(compose(["sweep=tiny"])).sweep_id != spec.sweep_id  # new code, new id


def test_the_provenance_hashes_cover_what_they_say(tmp_path):
    """The sweep's code hash covers every source file; the evaluation's covers the base and the planning wings
    only, wherever a file moves inside them."""
    from binpick_core.files import core_sources, source_hash
    from tasks.provenance import PLANNING_WINGS
    pkg = tmp_path / "binpick_core"
    for name in ("__init__.py", "typed.py", "planning/planner.py", "planning/deep/deeper.py", "ranking/ranker.py",
                 "cell/notes.txt"):
        (pkg / name).parent.mkdir(parents=True, exist_ok=True)
        (pkg / name).write_text("x = 1\n")

    def hashes():
        return (source_hash([pkg], root=tmp_path),
                source_hash(core_sources(*PLANNING_WINGS, core=pkg), root=tmp_path))
    before = hashes()
    (pkg / "ranking" / "ranker.py").write_text("x = 2\n")
    after_ranking = hashes()
    assert after_ranking[0] != before[0] and after_ranking[1] == before[1]
    for name in ("planning/deep/deeper.py", "typed.py"):  # sub-packages and the base count
        prev = hashes()
        (pkg / name).write_text((pkg / name).read_text() + "y = 3\n")
        assert all(a != b for a, b in zip(hashes(), prev)), name
    prev = hashes()
    (pkg / "cell" / "notes.txt").write_text("not code")
    assert hashes() == prev  # only .py files count
    (pkg / "planning" / "planner.py").rename(pkg / "planning" / "attempt.py")
    assert all(a != b for a, b in zip(hashes(), prev))  # a moved module is another key


# The loaders: the record's (tasks/spec.py), Hydra's composition (tasks/config.py), the core's typed reader of a map's
# recorded sections (binpick_core/reachability/map.py) and the plain cell's file paths (binpick_core/cell/schema.py).
LOADERS = {"tasks/spec.py", "tasks/config.py", "binpick_core/reachability/map.py", "binpick_core/cell/schema.py"}
CONFIG_GET = (r"\b(cfg|config|raw|ray_cfg|record)\.get\(|table_config\([^)]*\)\.get\(|"
              r"\.get\([\"'](sweep|planning|cell|regions|weights|ray|reduce|scan|seed|store_waypoints|output_root|"
              r"_cell|_sweep_id|_command)[\"']")


def test_no_config_section_is_read_with_get_outside_the_loaders():
    """Every reader of config data goes through the typed sections (``SweepRecord``, the models), so each key has
    one default: the model's or conf/'s, never a reader's own ``.get(key, default)``."""
    import re
    hits = []
    for pkg in ("binpick_core", "tasks", "results", "sweep"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            if rel in LOADERS:
                continue
            for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                if re.search(CONFIG_GET, line):
                    hits.append(f"{rel}:{i}: {line.strip()}")
    assert not hits, "\n".join(hits)
    assert re.search(CONFIG_GET, 'sw = cfg.get("sweep") or {}') and re.search(CONFIG_GET, 'x.get("planning")')


def test_each_key_has_one_default():
    """The run-level sections have no default in Python (conf/ is their home); planning and regions have theirs in
    the models and no YAML in conf/ repeats them; the generated reference shows one default per field."""
    import dataclasses

    import yaml
    from binpick_core.typed import reference
    from tasks.settings import RaySection, ReduceSection, RunSettings, SweepSection, WeightsSection
    for cls in (RunSettings, SweepSection, RaySection, WeightsSection, ReduceSection):
        with_default = [f.name for f in dataclasses.fields(cls) if not f.default.is_required()]
        assert not with_default, f"{cls.__name__}: {with_default} have a Python default; their home is conf/"
    assert not (ROOT / "conf" / "planning").exists() and not (ROOT / "conf" / "regions").exists()
    for path in (ROOT / "conf").rglob("*.yaml"):  # the files at the top level of the config (the others: a group's)
        text = path.read_text()
        if path.name == "config.yaml" or "@package _global_" in text:
            keys = set(yaml.safe_load(text) or {})
            assert not ({"planning", "regions"} & keys), f"{path}: planning/regions defaults live in the models"
    rows = [r for r in reference(RunSettings, "config", compose()).splitlines() if r.startswith("| `")]
    assert rows and all(len(r.split(" | ")) == 4 and r.split(" | ")[2].strip() for r in rows)
