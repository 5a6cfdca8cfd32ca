"""binpick behaves like a Hydra app: each sweep keeps the composed config and the overrides in ``.hydra/``,
``<output_root>/LATEST`` and ``latest`` point at the last sweep, and a multirun job with other ``ray.*`` settings
gets a Ray with those settings."""

import pytest
import os
import subprocess
import sys
from pathlib import Path

import yaml

pytestmark = pytest.mark.slow  # sweeps, Ray or subprocesses: outside the `-m "not slow"` loop

ROOT = Path(__file__).resolve().parents[2]


def test_a_sweep_keeps_its_hydra_snapshot_and_is_the_latest(tmp_path):
    out = tmp_path / "o"
    args = ["sweep=tiny", f"output_root={out}", "report=false", "sweep.repetitions=1",
            "sweep.region_overrides.bin.counts=[1,2]"]
    r = subprocess.run([sys.executable, "-m", "sweep", *args], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "leaked" not in r.stdout + r.stderr  # the OMPL objects are released before the interpreter ends
    assert r.stdout.rstrip().splitlines()[-1].startswith("command ")  # the console ends with the summary
    sweep_id = (out / "LATEST").read_text().strip()
    root = out / sweep_id
    assert os.readlink(out / "latest") == sweep_id and (out / "latest" / "map.parquet").is_file()
    assert yaml.safe_load((root / ".hydra" / "overrides.yaml").read_text()) == args
    composed = yaml.safe_load((root / ".hydra" / "config.yaml").read_text())
    assert composed["sweep"]["repetitions"] == 1 and composed["output_root"] == str(out)


def test_other_ray_settings_get_a_ray_of_their_own():
    import ray

    from tasks.ray_cluster import init_ray
    ray.shutdown()
    try:
        init_ray(num_cpus=1)
        assert ray.cluster_resources()["CPU"] == 1
        init_ray(num_cpus=1)  # the same settings: the same Ray
        assert ray.cluster_resources()["CPU"] == 1
        init_ray(num_cpus=2)  # the next job of a multirun asks for 2
        assert ray.cluster_resources()["CPU"] == 2
    finally:
        ray.shutdown()
