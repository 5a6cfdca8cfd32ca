"""The one console format (binpick_core.log): warnings and errors prefixed, notes as they are, to the stderr of the
moment, once; and no module writes its own lines to stderr around it."""

import logging
import os
import re
import subprocess
import sys
from pathlib import Path

from binpick_core.log import error, log, note, warn

ROOT = Path(__file__).resolve().parents[1]
# the only direct writes to stderr: the progress bar (tqdm's) and the interruption's exit line (tasks.signals.report,
# printed from a signal's way out, where logging's lock may be held)
ALLOWED = {"sweep/run.py": 1, "tasks/signals.py": 1}


def test_one_format_to_the_current_stderr(capsys):
    warn("regions.bin: 3 of 20 points are out of reach; they cannot be reached")
    note("exact filter: proving 12 grid cells")
    error("cell.urdf: robot.urdf does not exist")
    log.debug("not shown at the default level")
    assert capsys.readouterr().err.splitlines() == [
        "warning: regions.bin: 3 of 20 points are out of reach; they cannot be reached",
        "exact filter: proving 12 grid cells",
        "error: cell.urdf: robot.urdf does not exist"]


def test_a_root_handler_does_not_print_it_twice(capsys):
    root = logging.getLogger()
    handler = logging.StreamHandler()  # what Ray's or Hydra's logging setup adds
    root.addHandler(handler)
    try:
        warn("once")
    finally:
        root.removeHandler(handler)
    assert capsys.readouterr().err == "warning: once\n"


def test_no_module_prints_its_own_stderr_lines():
    found = {}
    for floor in ("binpick_core", "tasks", "results", "sweep"):
        for path in (ROOT / floor).rglob("*.py"):
            n = len(re.findall(r"file=sys\.stderr", path.read_text(encoding="utf-8")))
            if n:
                found[path.relative_to(ROOT).as_posix()] = n
    assert found == ALLOWED, found


def test_the_command_line_keeps_the_logger(tmp_path):
    """Hydra's logging configs switch off every logger that exists when a job starts (``disabled`` does): the
    refusal of a bad value must still reach the console, as one line."""
    r = subprocess.run([sys.executable, "-m", "sweep", "sweep=tiny", "ray.num_cpus=0", f"output_root={tmp_path}"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 2, r.stderr
    assert r.stderr.splitlines() == ["error: ray.num_cpus: must be greater than or equal to 1, got 0"], r.stderr
