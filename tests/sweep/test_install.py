"""binpick installs as an ordinary (non-editable) package: the Hydra config tree ships inside it (pkg://conf),
so ``python -m sweep`` works from any folder, and ``--help`` describes binpick rather than Hydra."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # sweeps, Ray or subprocesses: outside the `-m "not slow"` loop

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    target = tmp_path_factory.mktemp("site")
    r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target), str(ROOT)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    return target


def _run(installed, cwd, *args):
    env = dict(os.environ, PYTHONPATH=str(installed))
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


def test_the_installed_package_carries_its_configs(installed, tmp_path):
    r = _run(installed, tmp_path, "-c", "import conf, sweep; print(conf.__file__); print(sweep.__file__)")
    assert r.returncode == 0, r.stderr
    assert all(line.startswith(str(installed)) for line in r.stdout.split())  # not this checkout
    assert len(list((installed / "conf").rglob("*.yaml"))) == len(list((ROOT / "conf").rglob("*.yaml")))
    r = _run(installed, tmp_path, "-m", "sweep", "--cfg", "job", "sweep=tiny", "planner=LBKPIECE1")
    assert r.returncode == 0, r.stderr
    assert "LBKPIECE1" in r.stdout and "sintef_ur5" in r.stdout


def test_help_describes_binpick(installed, tmp_path):
    r = _run(installed, tmp_path, "-m", "sweep", "--help")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("binpick: path-reachability maps")
    assert "powered by Hydra" not in r.stdout
    for group in ("cell:", "planner:", "objective:", "region:", "sweep:", "ray:"):
        assert group in r.stdout
