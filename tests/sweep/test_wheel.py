"""The built wheel works outside the checkout: installed into a fresh venv (its dependencies reached from this
test environment's site-packages, without this environment's editable binpick), ``python -m sweep cell=panda``
runs from an empty folder and writes a map. The panda cell's tool and an obstacle are meshes
(``conf/cell/meshes/*.stl``): they must ship as package data and be found relative to the installed package."""

import os
import shutil
import site
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

pytestmark = pytest.mark.slow  # builds a wheel (the compiled state check) and runs a sweep in a subprocess

ROOT = Path(__file__).resolve().parents[2]


def _run(*args, **kw):
    """``args`` without this environment's PYTHONPATH (the checkout, and the build's egg-info in it)."""
    env = {k: v for k, v in kw.pop("env", os.environ).items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    r = subprocess.run([str(a) for a in args], capture_output=True, text=True, env=env, **kw)
    assert r.returncode == 0, f"{args}\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
    return r


def _dependencies_pth(venv_site: Path) -> None:
    """One .pth in ``venv_site`` reaching this environment's packages: its site-packages folders and the lines of
    their .pth files (e.g. cmeel's, which puts pinocchio on the path) except the editable binpick's finder."""
    lines = []
    for sp in map(Path, site.getsitepackages()):
        lines.append(str(sp))
        for pth in sorted(sp.glob("*.pth")):
            if "binpick" not in pth.name:
                lines += [l for l in pth.read_text().splitlines() if "binpick" not in l]
    (venv_site / "zz_test_dependencies.pth").write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wheel")
    # built from a clean copy: setuptools builds in the source tree, and a stale build/ there would ship
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".git", "build", "*.egg-info", "__pycache__", "*.so",
                                                             "outputs", "multirun", ".cache", ".venv"))
    _run(sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", tmp / "dist", src, timeout=900)
    wheel, = (tmp / "dist").glob("binpick-*.whl")
    env_dir = tmp / "venv"
    _run(sys.executable, "-m", "venv", "--without-pip", env_dir, timeout=120)
    py = env_dir / "bin" / "python"
    venv_site = Path(_run(py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])").stdout.strip())
    # the wheel first: once the .pth is in, pip would see the editable binpick as already installed
    _run(sys.executable, "-m", "pip", "--python", py, "install", "-q", "--no-deps", "--no-index", wheel, timeout=300)
    _dependencies_pth(venv_site)
    return py, venv_site


def test_the_wheel_carries_every_conf_file(venv):
    _, venv_site = venv
    shipped = {p.relative_to(venv_site) for p in (venv_site / "conf").rglob("*")
               if p.is_file() and "__pycache__" not in p.parts}
    in_checkout = {p.relative_to(ROOT) for p in (ROOT / "conf").rglob("*")
                   if p.is_file() and "__pycache__" not in p.parts}
    assert Path("conf/cell/meshes/hand_camera.stl") in shipped
    assert in_checkout <= shipped, sorted(map(str, in_checkout - shipped))


def test_a_mesh_cell_sweeps_from_the_installed_wheel(venv, tmp_path):
    py, venv_site = venv
    cwd, out = tmp_path / "elsewhere", tmp_path / "out"
    cwd.mkdir()
    env = dict(os.environ, BINPICK_CACHE=str(tmp_path / "cache"))
    r = _run(py, "-c", "import binpick_core, conf, sweep; print(binpick_core.__file__, conf.__path__[0], "
                       "sweep.__file__)", cwd=cwd, env=env, timeout=120)
    assert all(Path(p).is_relative_to(venv_site) for p in r.stdout.split()), r.stdout  # not this checkout
    _run(py, "-m", "sweep", "cell=panda", "sweep=tiny", "sweep.repetitions=1", "sweep.region_overrides.bin.counts=[1,2]",
         "sweep.region_overrides.bin.orientations.spins_deg=[0]", "ray.num_cpus=2", "report=false",
         f"output_root={out}", cwd=cwd, env=env, timeout=600)
    maps = list(out.rglob("map.parquet"))
    assert len(maps) == 1
    m = pq.read_table(maps[0])
    assert m.num_rows == 2 * 9  # 1 x 2 bin points x 3 tilts x 3 ... (the tiny orientations with one spin)
    assert not list(cwd.iterdir())  # nothing written to the working directory
