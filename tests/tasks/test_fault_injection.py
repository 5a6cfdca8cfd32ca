"""Fault injection, the cases of issue 23 (docs/robustness.md): sizes refused before anything is built, numbers out
of their physical bounds, caches that fail their proof, storage URIs that would hang or escape, signals, and user
files that are not what they claim. Each asserts the exit code and the one line (≤ 200 characters, no traceback);
where a run completes, its map equals an uninterrupted one (the sweep cases of tests/tasks/test_faults.py).
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
MAX_LINE = 200


# the child reports its own peak RSS at exit: VmHWM, the high-water mark of its own address space. Not
# getrusage's ru_maxrss: Linux carries that across exec, and subprocess starts the child with vfork, so it begins
# at the peak RSS of the parent (the pytest process: 566 MB inside the whole suite, 1.3 GB in CI's fresh venv)
_REPORT_RSS = ("import atexit, runpy, sys; atexit.register(lambda: print('peak-rss-kb', "
               "[l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM:')][0], file=sys.stderr)); "
               "sys.argv = [sys.argv[1], *sys.argv[2:]]; runpy.run_module(sys.argv[0], run_name='__main__')")


def run(args, tmp_path, module="sweep", env=None, timeout=120):
    """Run ``python -m <module> args`` in the project; returns (exit code, stdout, stderr, peak RSS in MB)."""
    try:
        p = subprocess.run([sys.executable, "-c", _REPORT_RSS, module, *args], cwd=ROOT, capture_output=True,
                           text=True, timeout=timeout,
                           env={**os.environ, "PYTHONPATH": ROOT, "BINPICK_CACHE": str(tmp_path / "cache"),
                                **(env or {})})
    except subprocess.TimeoutExpired:
        raise AssertionError(f"{module} {args} did not end within {timeout} s (a hang)") from None
    lines = [l for l in p.stderr.splitlines() if "leaked" not in l]
    rss = [int(l.split()[1]) / 1024 for l in lines if l.startswith("peak-rss-kb")]
    err = "\n".join(l for l in lines if not l.startswith("peak-rss-kb"))
    return p.returncode, p.stdout, err, (rss[0] if rss else None)


def one_error(err: str, prefix: str = "error: ") -> str:
    lines = [l for l in err.splitlines() if l.startswith(prefix)]
    assert len(lines) == 1, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    assert len(lines[0]) <= MAX_LINE, lines[0]
    return lines[0]


def refused(tmp_path, args, *needles, module="sweep"):
    code, out, err, rss = run([*args, f"output_root={tmp_path / 'out'}"] if module == "sweep" else args, tmp_path,
                              module)
    assert code == 2, (code, err[-3000:])
    line = one_error(err)
    for n in needles:
        assert n in line, line
    return line, rss


# ---- 1. size before work -------------------------------------------------------------------------------------
@pytest.mark.slow
def test_dry_run_prints_the_size_and_writes_nothing(tmp_path):
    code, out, err, _ = run(["sweep=thesis_bin", "--dry-run", f"output_root={tmp_path / 'out'}"], tmp_path)
    assert code == 0, err[-3000:]
    # 3 planners × 4 objectives × 5 repetitions × 14 × 20 points × 27 orientations, chunks of 180
    assert "453,600 attempts" in out and "2,520 chunks" in out and "driver memory ~" in out, out
    assert "on 2 CPUs" in out or " CPUs" in out
    assert not (tmp_path / "out").exists() and not (tmp_path / "cache").exists()  # nothing built, nothing written


@pytest.mark.parametrize("args", [["sweep=thesis_bin", "--dry-run"],
                                  ["sweep=thesis_bin", "++sweep.region_overrides.bin.counts=[31623,31623]"]])
def test_the_size_check_loads_nothing_the_work_needs(tmp_path, args):
    """A dry run and a refused sweep end before the driver's work is imported: no Ray, OMPL, numba, pyarrow,
    scipy or matplotlib (what kept a dry run at 8-12 s on a loaded machine, docs/robustness.md)."""
    heavy = ("ray", "ompl", "numba", "pyarrow", "scipy", "matplotlib", "sweep.run", "tasks.shards")
    code = ("import atexit, runpy, sys; atexit.register(lambda: print('loaded', *sorted(m for m in sys.modules "
            f"if m in {heavy!r}))); sys.argv = ['sweep', *sys.argv[1:]]; runpy.run_module('sweep', run_name='__main__')")
    p = subprocess.run([sys.executable, "-c", code, *args, f"output_root={tmp_path / 'out'}"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": ROOT, "BINPICK_CACHE": str(tmp_path / "cache")})
    assert p.returncode == (0 if "--dry-run" in args else 2), p.stderr[-3000:]
    assert [l for l in p.stdout.splitlines() if l.startswith("loaded")] == ["loaded"], p.stdout


def test_the_dry_run_without_hydras_app_prints_the_apps_sweep_id(tmp_path):
    """--dry-run composes with Hydra's compose API (once); with an argument only the app knows (--config-name)
    it takes the app's path: both print the same sweep id and size, for a cell whose paths are relative to its
    YAML (the Kinova's MoveIt config package)."""
    args = ["cell=kinova", "sweep=tiny", "--dry-run", f"output_root={tmp_path / 'out'}"]
    fast, app = run(args, tmp_path), run(["--config-name=config", *args], tmp_path)
    assert fast[0] == app[0] == 0, (fast[2][-2000:], app[2][-2000:])
    assert fast[1] == app[1] and fast[1].startswith("sweep ") and "attempts" in fast[1], (fast[1], app[1])


@pytest.mark.slow
@pytest.mark.parametrize("args,needle", [
    (["sweep=thesis_bin", "++sweep.region_overrides.bin.counts=[31623,31623]"], "sweep.max_attempts"),
    (["sweep=thesis_bin", "++sweep.region_overrides.bin.counts=[31623,31623]", "--dry-run"], "sweep.max_attempts"),
    (["sweep=tiny", "sweep.chunk_size=1", "++sweep.region_overrides.bin.counts=[3000,3000]",
      "sweep.max_attempts=1000000000"], "sweep.max_memory_gb"),
])
def test_a_huge_sweep_is_refused_before_anything_is_built(tmp_path, args, needle):
    line, rss = refused(tmp_path, args, needle)
    # MB: the 10⁹-point grid was 22 GB and a kernel kill; refused, the driver stays at what its imports take
    # (143 MB measured)
    assert rss is not None and rss < 500, rss
    assert not (tmp_path / "out").exists()


def test_the_peak_rss_is_the_childs_own(tmp_path):
    """The bound above measures the refused sweep, not the test process: a parent holding 600 MB starts a child
    that reports ~10 MB (ru_maxrss reported the 600 MB: Linux keeps it across vfork + exec)."""
    held = bytearray(600 << 20)
    held[::4096] = b"x" * len(held[::4096])  # touched: resident
    code, _, err, rss = run(["-h"], tmp_path, module="json.tool")
    assert code == 0 and rss is not None and rss < 100, (rss, err)
    del held


@pytest.mark.slow
@pytest.mark.parametrize("override,field", [
    ("sweep.repetitions=1000000000", "sweep.repetitions"),
    ("++regions.bin.orientations.tilts=9999", "regions.bin.orientations.tilts"),
    ("sweep.time_limit=1e10", "sweep.time_limit"),  # OMPL's deadline overflows past ~9.2e9 s
    ("sweep.time_limit=1e308", "sweep.time_limit"),
    ("planning.simplify_time_cap=1e12", "planning.simplify_time_cap"),
    ("sweep.chunk_size=1000000000", "sweep.chunk_size"),
    ("ray.max_retries=1000000", "ray.max_retries"),
    ("ray.num_cpus=100000", "ray.num_cpus"),  # more workers than cores: refused unless forced
])
def test_numbers_beyond_their_physical_bounds_are_one_line(tmp_path, override, field):
    refused(tmp_path, [override], f"error: {field}:")


def test_bounds_in_the_schema(tmp_path):
    """The same bounds, in process (the quick loop)."""
    from binpick_core import BinpickError
    from sweep_helpers import tiny_spec
    from tasks.size import check_cpus, machine_cpus
    for override, field in (("sweep.time_limit=1e10", "sweep.time_limit"),
                            ("sweep.repetitions=1001", "sweep.repetitions"),
                            ("++regions.bin.counts=[100001,2]", r"regions.bin.counts\[0\]"),
                            ("++regions.bin.orientations.tilts=183", "regions.bin.orientations.tilts")):
        with pytest.raises(BinpickError, match=field):
            tiny_spec(tmp_path, [override])
    spec = tiny_spec(tmp_path, [f"ray.num_cpus={machine_cpus() + 1}"])
    with pytest.raises(BinpickError, match="ray.force_num_cpus"):
        check_cpus(spec)
    check_cpus(tiny_spec(tmp_path, [f"ray.num_cpus={machine_cpus() + 1}", "ray.force_num_cpus=true"]))


def test_size_is_arithmetic_and_matches_the_chunk_list(tmp_path):
    """The size the driver checks is the chunk list's and the grasp sets' (an independent count: built here)."""
    from sweep_helpers import tiny_spec
    from tasks.size import sweep_size
    spec = tiny_spec(tmp_path, ["sweep.chunk_size=5", "sweep.repetitions=3"])
    size = sweep_size(spec)
    chunks = spec.chunks()
    assert size.chunks == len(chunks)
    assert size.attempts == sum(map(len, chunks))
    assert size.grasps == len(spec.grasp_set("bin"))
    assert size.points == spec.grasp_set("bin").n_points


def test_the_runtime_limits_are_not_part_of_the_sweep_id(tmp_path):
    from sweep_helpers import tiny_spec
    a = tiny_spec(tmp_path)
    b = tiny_spec(tmp_path, ["sweep.max_attempts=5000", "sweep.max_memory_gb=3", "sweep.dry_run=true",
                             "ray.force_num_cpus=true"])
    assert a.sweep_id == b.sweep_id


# ---- 3. caches that prove themselves -------------------------------------------------------------------------
CORRUPTIONS = ("random bytes", "valid but wrong", "truncated")


def _corrupt(path, how, wrong: bytes):
    good = path.read_bytes()
    if how == "random bytes":
        path.write_bytes(os.urandom(len(good)))
    elif how == "truncated":
        path.write_bytes(good[:len(good) // 2])
    else:
        path.write_bytes(wrong)


@pytest.mark.parametrize("how", CORRUPTIONS)
def test_a_damaged_or_edited_acm_cache_is_recomputed(cell, tmp_path, monkeypatch, how):
    """The issue's cases: random bytes gave a UnicodeDecodeError traceback on every run; 4 bin_floor–tool pairs
    marked ``Never`` (the file otherwise valid) were used as is and changed 14 rows of min_clearance."""
    import xml.etree.ElementTree as ET

    from binpick_core.collision import acm as acm_module
    calls = []

    def compute(c):  # the sampled matrix (the session cell's), counted
        calls.append(1)
        return cell.acm
    monkeypatch.setattr(acm_module, "compute_acm", compute)
    first = acm_module.load_or_compute_acm(cell, tmp_path)
    path = acm_module.acm_path(cell, tmp_path)
    assert calls == [1] and first.disabled == cell.acm.disabled
    assert acm_module.load_or_compute_acm(cell, tmp_path).disabled == cell.acm.disabled and calls == [1]  # reused
    root = ET.fromstring(path.read_text())
    tool = sorted(l for l in set(cell.geom_links) if "tool" in l or "gripper" in l or "wrist_3" in l)[:4]
    assert tool
    for link in tool:  # "valid but wrong": robot–bin pairs disabled, the hash the file carries left as it was
        ET.SubElement(root, "disable_collisions", link1="bin_floor", link2=link, reason="Never")
    _corrupt(path, how, ET.tostring(root))
    acm = acm_module.load_or_compute_acm(cell, tmp_path)
    assert calls == [1, 1]  # recomputed, not trusted
    assert acm.disabled == cell.acm.disabled and acm.constant == cell.acm.constant
    assert acm_module.read_cached_acm(path, cell)[0] is not None  # and the rewritten file proves itself


def test_an_acm_cache_from_other_inputs_is_not_trusted(cell, tmp_path):
    """A file whose content hash is right but that was made for another cell or code (renamed into place)."""
    from binpick_core.collision.acm import acm_path, read_cached_acm
    path = acm_path(cell, tmp_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(cell.acm.to_srdf("r", "0" * 64))
    acm, why = read_cached_acm(path, cell)
    assert acm is None and "other inputs" in why
    path.write_text(cell.acm.to_srdf("r"))  # an older cache: no hashes at all
    assert read_cached_acm(path, cell)[0] is None


@pytest.fixture(scope="module")
def certificate_file(cell, tmp_path_factory):
    """A valid certificate table file (every cell "not proven": no proof is claimed) and its bytes."""
    from binpick_core.collision.exact_filter import FilteredChecker
    d = tmp_path_factory.mktemp("certs")
    c = FilteredChecker(cell, cache_dir=d).certs
    c.states[:] = 2
    c._unsaved = 1
    c.save()
    return d, c.path, c.path.read_bytes()


@pytest.mark.parametrize("how", CORRUPTIONS)
def test_a_damaged_or_edited_certificate_table_is_not_trusted(cell, certificate_file, how):
    """Every grid cell marked "proven" in a file that was otherwise valid was used as is (97/216 attempts changed,
    77.8 vs 79.6 % path reachability)."""
    import io

    import numpy as np

    from binpick_core.collision.exact_filter import FilteredChecker
    d, path, good = certificate_file
    path.write_bytes(good)
    assert FilteredChecker(cell, cache_dir=d).certs.loaded
    with np.load(io.BytesIO(good)) as z:
        parts = {k: z[k] for k in z.files}
    parts["states"] = np.ones_like(parts["states"])  # "proven" everywhere; the hash it carries is the old one
    buf = io.BytesIO()
    np.savez_compressed(buf, **parts)
    _corrupt(path, how, buf.getvalue())
    certs = FilteredChecker(cell, cache_dir=d).certs
    assert not certs.loaded and not (certs.states == 1).any()  # nothing taken from it
    assert (certs.kernel == 2).all()  # the kernel sends every pair to coal: exact verdicts, no false proof
    path.write_bytes(good)


# ---- 5. signals ------------------------------------------------------------------------------------------------
CRASH_MARKS = ("Traceback", "core dumped", "Aborted", "SIGSEGV", "Check failed", "*** ", "Fatal Python error")


@pytest.fixture(scope="module")
def warm_cache(tmp_path_factory):
    """A cache with the tiny cell's collision matrix, so every interrupted run below starts in seconds."""
    from binpick_core.cell.build import build_cell
    from sweep_helpers import tiny_spec
    d = tmp_path_factory.mktemp("cache")
    build_cell(tiny_spec(tmp_path_factory.mktemp("o")).cell_spec(), cache_dir=d)
    return d


@pytest.mark.slow
def test_ctrl_c_and_sigterm_twenty_times_end_in_their_line(tmp_path, warm_cache):
    """20 runs of a small sweep, each sent SIGINT or SIGTERM (alternately) at another moment — while loading,
    composing, building the cell, starting Ray, planning: each ends in its one line and exit code (130 / 143),
    never a traceback or a Ray core dump (1 of 7 Ctrl-C runs did; SIGTERM inside ray.wait gave 130)."""
    import signal
    import time

    from sweep_helpers import SMALL
    hung = []
    for i in range(20):
        sig, code, word = ((signal.SIGINT, 130, "interrupted:") if i % 2 == 0
                           else (signal.SIGTERM, 143, "terminated (SIGTERM):"))
        p = subprocess.Popen([sys.executable, "-X", "faulthandler", "-m", "sweep", "sweep=tiny", "report=false", "ray.num_cpus=1",
                              f"output_root={tmp_path / str(i)}", *SMALL], cwd=ROOT, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True,
                             env={**os.environ, "PYTHONPATH": ROOT, "BINPICK_CACHE": str(warm_cache)})
        time.sleep(0.3 + 0.45 * i)  # 0.3 … 8.9 s: every phase of a run
        p.send_signal(sig)
        try:
            out, err = p.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGABRT)  # faulthandler prints every thread's stack
            out, err = p.communicate(timeout=30)
            raise AssertionError(f"run {i}: no exit within 60 s of {sig.name}: {err[-6000:]}") from None
        err = "\n".join(l for l in err.splitlines() if "leaked" not in l and "nanobind" not in l)
        if p.returncode == 0:  # finished before the signal: nothing to check
            continue
        if "shutdown did not finish within" in err:  # the watchdog ended a hung way out: right code and line,
            hung.append(f"run {i} ({sig.name}):\n{err[-6000:]}")  # and its stacks (-X faulthandler) for a report
        assert p.returncode == code, (i, p.returncode, err[-3000:])
        assert not any(m in err for m in CRASH_MARKS), (i, err[-3000:])
        lines = [l for l in err.splitlines() if l.startswith(word)]
        assert len(lines) == 1 and len(lines[0]) <= MAX_LINE, (i, err[-3000:])
    if hung:  # bounded by the watchdog, so not a failure; shown in pytest's summary with where it hung
        import warnings
        warnings.warn("shutdown hung, ended by the exit watchdog:\n" + "\n".join(hung))


_HANGS_AFTER_A_SIGNAL = """
import os, signal, time
from tasks import signals
signals.EXIT_GRACE_S = {grace}
signals.install_sigterm()
try:
    os.kill(os.getpid(), signal.{sig})
    time.sleep(5)
except KeyboardInterrupt:
    {report}
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    time.sleep(60)  # a way out that hangs (1 Ctrl-C run in 80 hung in Ray's shutdown)
"""


@pytest.mark.parametrize("sig,code,word,reported", [("SIGINT", 130, "interrupted:", True),
                                                    ("SIGTERM", 143, "terminated (SIGTERM):", False)])
def test_a_way_out_that_hangs_is_ended_by_the_watchdog(sig, code, word, reported):
    """After a signal, a process still alive EXIT_GRACE_S later leaves with the signal's code and its one line
    (printed by the watchdog if the driver had not yet), plus one warning line."""
    import time
    report = ("signals.report(signals.interrupted_line(False, '/x'))" if reported else "pass")
    t = time.monotonic()
    p = subprocess.run([sys.executable, "-c", _HANGS_AFTER_A_SIGNAL.format(grace=1.0, sig=sig, report=report)],
                       cwd=ROOT, capture_output=True, text=True, timeout=30, env={**os.environ, "PYTHONPATH": ROOT})
    assert p.returncode == code and time.monotonic() - t < 20, (p.returncode, p.stderr)
    lines = [l for l in p.stderr.splitlines() if l.strip()]
    assert [l for l in lines if l.startswith(word)] == [lines[0]] and len(lines) == 2, p.stderr
    assert lines[1].startswith("warning: shutdown did not finish within 1 s") and "Traceback" not in p.stderr


# ---- 4. no hang, no escape -------------------------------------------------------------------------------------
@pytest.fixture()
def silent_endpoint():
    """A TCP server on localhost that accepts connections and never answers (an endpoint that hangs)."""
    import socket
    import threading
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(16)
    held, stop = [], threading.Event()

    def accept():
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                held.append(srv.accept()[0])
            except OSError:
                pass
    t = threading.Thread(target=accept, daemon=True)
    t.start()
    yield srv.getsockname()[1]
    stop.set()
    t.join()
    for c in held:
        c.close()
    srv.close()


NO_CLOUD_CREDENTIALS = {"GOOGLE_APPLICATION_CREDENTIALS": "", "AWS_ACCESS_KEY_ID": "", "AWS_PROFILE": "",
                        "AWS_SECRET_ACCESS_KEY": ""}


@pytest.mark.slow
@pytest.mark.parametrize("root,needles", [
    ("s3://", ["names no bucket", "s3://<bucket>/<prefix>"]),
    ("s3:///prefix", ["names no bucket"]),
    ("gs://", ["names no bucket"]),
])
def test_an_object_store_uri_without_a_bucket_is_refused(tmp_path, root, needles):
    """``s3://`` wrote a local ``s3:/<id>/`` folder in the working directory, then asked the public AWS endpoint."""
    code, out, err, _ = run(["sweep=tiny", f"output_root={root}"], tmp_path, env=NO_CLOUD_CREDENTIALS)
    assert code == 2, err[-3000:]
    line = one_error(err)
    assert all(n in line for n in needles), line
    assert not os.path.exists(os.path.join(ROOT, "s3:")) and not os.path.exists(os.path.join(ROOT, "gs:"))


@pytest.mark.slow
def test_a_silent_endpoint_is_one_line_within_the_storage_timeout(tmp_path, silent_endpoint):
    root = f"s3://bucket/x?endpoint_override=127.0.0.1:{silent_endpoint}&scheme=http"
    code, out, err, _ = run(["sweep=tiny", f"output_root='{root}'", "storage_timeout=3"], tmp_path,
                            env={"AWS_ACCESS_KEY_ID": "k", "AWS_SECRET_ACCESS_KEY": "s"}, timeout=90)
    assert code == 2, err[-3000:]
    line = one_error(err)
    assert "s3://bucket/x/" in line and "did not answer within 3 s" in line and "endpoint_override" in line, line
    assert "127.0.0.1" not in line  # the query (endpoints, keys) is not shown


@pytest.mark.slow
def test_gcs_without_credentials_is_one_line_and_honours_sigterm(tmp_path):
    """``gs://nobucket/x`` without credentials printed nothing for 583 s and ignored SIGTERM (the main thread
    slept in pyarrow's GCS retry)."""
    import signal
    import time
    env = {**NO_CLOUD_CREDENTIALS, "HOME": str(tmp_path)}  # (no gcloud login either)
    code, out, err, _ = run(["sweep=tiny", "output_root=gs://nobucket/x", "storage_timeout=3"], tmp_path, env=env,
                            timeout=90)
    assert code == 2, err[-3000:]
    line = one_error(err)
    assert "gs://nobucket/x" in line and "GOOGLE_APPLICATION_CREDENTIALS" in line, line
    # and a SIGTERM while it waits ends the run at once, in its line
    p = subprocess.Popen([sys.executable, "-m", "sweep", "sweep=tiny", "output_root=gs://nobucket/x",
                          "storage_timeout=600"], cwd=ROOT, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                         env={**os.environ, **env, "PYTHONPATH": ROOT, "BINPICK_CACHE": str(tmp_path / "c")})
    time.sleep(8)
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=30)  # within seconds, not after the 600 s
    assert p.returncode == 143, err[-3000:]
    assert len([l for l in err.splitlines() if l.startswith("terminated (SIGTERM):")]) == 1, err[-3000:]
    assert "Traceback" not in err


def test_ray_auto_with_several_instances_refuses_and_lists_them(monkeypatch, local_ray):
    """``ray.address=auto`` joined whichever Ray this machine started last (another user's private one)."""
    from binpick_core import BinpickError
    from tasks import ray_cluster as run_module
    mine = local_ray.get_runtime_context().gcs_address
    found = run_module.local_ray_instances()  # read from the processes: this module's own Ray is among them
    assert mine in [a for a, _ in found], (mine, found)
    monkeypatch.setattr(run_module, "local_ray_instances", lambda: [(mine, "me"), ("10.0.0.7:6379", "other")])
    with pytest.raises(BinpickError, match=r"^ray.address: auto is ambiguous, 2 Ray instances .*10.0.0.7:6379 "
                                           r"\(other\).*ray.address=<host:port>"):
        run_module.probe_address("auto", 1.0)
    monkeypatch.setattr(run_module, "local_ray_instances", lambda: [(mine, "me")])
    run_module.probe_address("auto", 1.0)  # one: Ray's own choice is no choice


@pytest.mark.slow
def test_an_unreachable_address_names_the_timeout_setting(tmp_path):
    import socket
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    line, _ = refused(tmp_path, ["sweep=tiny", f"ray.address=127.0.0.1:{port}", "ray.connect_timeout=2"],
                      "ray.connect_timeout")


# ---- 6. user files -----------------------------------------------------------------------------------------------
HEADER = "quadrant,rank,dx,dy,dz,vx,vy,vz\n"
ROWS = "NE,1,0.6,0.1,0.0,0,0,1\nSW,1,0.5,-0.1,0.0,0,0,1\n"


@pytest.mark.parametrize("data,needle", [
    ((HEADER + ROWS).encode("latin-1") + "NE,2,0.6,0.1,0.0,0,0,1,é\n".encode("latin-1"), "is not UTF-8 text"),
    ((HEADER + ROWS).encode("utf-16"), "is UTF-16 text; save it as UTF-8"),
    (bytes(range(256)) * 8, "is not UTF-8 text"),
    (HEADER.encode() + b"NE,1,0.6,0.1,0.0,0,0,1\n" + b"NE,2,0.6,0.1,\0,0,0,1\n", "row 2 (line 3)"),
    ((HEADER + ROWS + "NE,2,0.6,0.1,0.0,0,0," + "1" * 10_000_000 + "\n").encode(), "line 4: not a CSV row"),
    ((HEADER + ROWS + 'NE,2,0.6,0.1,0.0,0,0,"' + "1" * 5000 + '"\n').encode(), "row 3 (line 4): column vz holds"),
    ((HEADER + ROWS + "NE,2,1e308,0.1,0.0,0,0,1\n").encode(), "farther than 1000 m"),
    ((HEADER + ROWS + "NE,2,0.6,0.1,0.0,1e308,1e308,1\n").encode(), "absurdly long"),
    ((HEADER + ROWS + "NE,2,0.6,0.1,0.0,0,0,nan\n").encode(), "finite"),
])
def test_bad_grasp_files_are_one_line_naming_the_file(tmp_path, data, needle):
    """``results.rank``'s reader: other encodings (24-line UnicodeDecodeError), a 10 MB field (_csv.Error), 1e308
    (scipy's KD-tree overflow)."""
    from binpick_core import BinpickError
    from binpick_core.ranking.grasp_io import read_grasps
    p = tmp_path / "g.csv"
    p.write_bytes(data)
    with pytest.raises(BinpickError) as e:
        read_grasps(p)
    msg = f"error: {e.value}"
    assert needle in msg and "g.csv" in msg and len(msg) <= MAX_LINE and "\n" not in msg, msg


def test_a_utf8_bom_is_accepted(tmp_path):
    """Excel's "CSV UTF-8" starts with a BOM, which was read as part of the first column's name."""
    from binpick_core.ranking.grasp_io import read_grasps
    p = tmp_path / "g.csv"
    p.write_bytes((HEADER + ROWS).encode("utf-8-sig"))
    g = read_grasps(p)
    assert len(g) == 2 and g.quadrant.tolist() == ["NE", "SW"] and g.d[0].tolist() == [0.6, 0.1, 0.0]


def test_an_unwritable_output_names_the_path_given(capsys):
    """``rank --out /proc/nope.csv`` named the writer's temporary file (the CLIs report OSErrors this way)."""
    from binpick_core.files import write_text_atomic
    from results.cli import run_checked
    _, code = run_checked(lambda _: write_text_atomic("/proc/nope.csv", "x"), None)
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("error: /proc/nope.csv: ") and ".part-" not in err, err


@pytest.mark.slow
@pytest.mark.parametrize("content,needle", [
    (b"robot:\n  urdf: x.urdf\n  bad: [1, 2\nname: a\n", "broken.yaml line 4 column 5: expected ',' or ']'"),
    (bytes(range(128, 256)) * 4, "broken.yaml is not UTF-8 text"),
    (b"robot: {urdf: x.urdf}\n\tname: a\n", "broken.yaml line 2 column 1"),
])
def test_a_broken_cell_yaml_is_one_line_with_file_line_and_column(tmp_path, content, needle):
    """A YAML syntax error printed one "line" of 5 KB holding Hydra's traceback; binary garbage never named the
    file."""
    (tmp_path / "cells" / "cell").mkdir(parents=True)
    (tmp_path / "cells" / "cell" / "broken.yaml").write_bytes(content)
    line, _ = refused(tmp_path, ["--config-dir", str(tmp_path / "cells"), "cell=broken", "--dry-run"], needle)
    assert str(tmp_path / "cells" / "cell" / "broken.yaml") in line


def test_cell_from_yaml_reports_file_line_and_column(tmp_path):
    from binpick_core import BinpickError
    from binpick_core.cell.schema import CellSpec
    p = tmp_path / "c.yaml"
    p.write_bytes(b"robot:\n  urdf: [x\n")
    with pytest.raises(BinpickError, match=r"^cell: .*c.yaml line 3 column 1: "):
        CellSpec.from_yaml(p)
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(BinpickError, match=r"^cell: .*c.yaml is UTF-16 text"):
        CellSpec.from_yaml(p)


_TINY_KERNEL = '''
from binpick_core.collision.kernel_cache import KernelCache
CACHE = KernelCache([__file__])
CACHE.open()
@CACHE.njit()
def twice(x):
    return {k} * x
'''
NUMBA_WARNING = "warning: numba kernel cache "


def _numba_run(code, cache):
    """(exit code, stdout, stderr without nanobind's exit noise) of ``python -c code`` on the numba cache."""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, cwd=ROOT,
                       env={**os.environ, "PYTHONPATH": ROOT, "NUMBA_CACHE_DIR": str(cache)})
    err = "\n".join(l for l in p.stderr.splitlines() if "leaked" not in l and "nanobind" not in l)
    return p.returncode, p.stdout.strip(), err


def _cache_folder(cache, sources):
    from binpick_core.collision.kernel_cache import KernelCache
    return KernelCache(sources, base=cache).dir


def _resign(folder):
    """What numba alone would do with a swapped file: the manifest re-signed over it, so nothing is checked."""
    import hashlib
    import json
    manifest = folder / "manifest.json"
    listed = json.loads(manifest.read_text())["files"]
    manifest.write_text(json.dumps({"files": {n: hashlib.sha256((folder / n).read_bytes()).hexdigest()
                                              for n in listed}}))


def _one_warning(err):
    lines = err.splitlines()
    assert "Traceback" not in err and len(lines) == 1 and lines[0].startswith(NUMBA_WARNING), err[-3000:]
    assert len(lines[0]) <= MAX_LINE, lines[0]


@pytest.mark.slow
@pytest.mark.parametrize("how", ["random bytes", "valid but wrong", "truncated"])
def test_numba_trusts_a_wrong_cache_file_the_kernel_cache_does_not(tmp_path, how):
    """numba loads what its cache holds: the data file of another version of the kernel (3·x) swapped in gives
    63 for twice(21), silently. The kernel cache (binpick_core/collision/kernel_cache.py) checks every file
    against its manifest first: one warning line, the folder wiped, recompiled, 42; the next run loads quietly."""
    cache, call, data = tmp_path / "numba", {}, {}
    for k, d in ((2, "a"), (3, "b")):  # the same module, function and line: another version of its source
        (tmp_path / d).mkdir()
        (tmp_path / d / "tinyk.py").write_text(_TINY_KERNEL.format(k=k))
        call[d] = f"import sys; sys.path.insert(0, {str(tmp_path / d)!r}); import tinyk; print(tinyk.twice(21))"
        assert _numba_run(call[d], cache)[1:] == (str(21 * k), "")
        (data[d],) = _cache_folder(cache, [tmp_path / d / "tinyk.py"]).rglob("*.nbc")
    folder = _cache_folder(cache, [tmp_path / "a" / "tinyk.py"])
    assert data["a"].name == data["b"].name and data["a"].relative_to(folder).as_posix() in \
        (folder / "manifest.json").read_text()  # sealed at the compiling process's exit
    _corrupt(data["a"], how, data["b"].read_bytes())
    if how == "valid but wrong":
        good = (folder / "manifest.json").read_bytes()
        _resign(folder)
        assert _numba_run(call["a"], cache)[1:] == ("63", "")  # numba alone: silently wrong
        (folder / "manifest.json").write_bytes(good)
    code, out, err = _numba_run(call["a"], cache)
    assert (code, out) == (0, "42"), err[-3000:]
    _one_warning(err)
    assert _numba_run(call["a"], cache)[1:] == ("42", "")  # recompiled, sealed, loaded without a word


# the collision kernels themselves: a checker's verdicts, clearances and the compiled state check's cfunc
_KERNEL_RUN = """
import numpy as np, sys
sys.path.insert(0, {tests!r})
from binpick_core.cell.build import build_cell
from binpick_core.collision.exact_filter import FilteredChecker
from binpick_core.collision import state_kernel
from sweep_helpers import tiny_spec
cell = build_cell(tiny_spec({tmp!r}).cell_spec(), cache_dir={tmp!r})
f = FilteredChecker(cell, {tmp!r}, lazy=True)
lo, hi = cell.model.lowerPositionLimit, cell.model.upperPositionLimit
Q = np.random.default_rng(0).uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi), (300, len(lo)))
print(''.join('1' if f.in_collision(q) else '0' for q in Q), round(f.clearance_along(Q[:20]), 9),
      state_kernel.check_state.address != 0)
"""


@pytest.mark.slow
def test_a_damaged_or_swapped_kernel_cache_file_is_recompiled_with_the_same_results(tmp_path):
    """The real kernels on a fresh numba cache, then their cache damaged three ways: each run warns once, recompiles
    and gives the verdicts and clearance of the first; no traceback."""
    from binpick_core.collision.kernel_cache import KERNELS
    cache = tmp_path / "numba"
    code = _KERNEL_RUN.format(tests=os.path.join(ROOT, "tests"), tmp=str(tmp_path))
    rc, ref, err = _numba_run(code, cache)
    assert rc == 0 and "Traceback" not in err, err[-3000:]
    folder = _cache_folder(cache, KERNELS.sources)
    data = {f.name.split(".")[1].split("-")[0]: f for f in folder.rglob("*.nbc")}
    assert {"check_packed", "clearance_bounds", "check_state"} <= set(data), sorted(data)
    for how in ("random bytes", "valid but wrong", "truncated"):
        _corrupt(data["check_packed"], how, data["clearance_bounds"].read_bytes())
        rc, out, err = _numba_run(code, cache)
        assert (rc, out) == (0, ref), (how, err[-3000:])
        _one_warning(err)
        data = {f.name.split(".")[1].split("-")[0]: f for f in folder.rglob("*.nbc")}


@pytest.mark.slow
def test_a_run_over_an_edited_acm_cache_gives_the_map_of_a_clean_one(tmp_path, monkeypatch, local_ray):
    """End to end: the cache holds the issue's "valid but wrong" matrix (bin_floor–tool pairs disabled, the file's
    hash left as it was); the run recomputes it and its map equals the map of a run on a clean cache."""
    import xml.etree.ElementTree as ET

    import pyarrow.parquet as pq

    from binpick_core.cell.build import build_cell
    from binpick_core.collision.acm import acm_path
    from sweep.run import run_sweep
    from sweep_helpers import SMALL, assert_same_map, tiny_spec
    monkeypatch.delenv("BINPICK_CACHE", raising=False)  # the clean run: the machine's cache (keyed, proven)
    small = [*SMALL, "sweep.repetitions=1", "++sweep.region_overrides.bin.counts=[1,2]"]  # 18 attempts
    spec = tiny_spec(tmp_path / "a", small)
    ref = pq.read_table(run_sweep(spec, progress=False)["map"])
    cell = build_cell(spec.cell_spec())
    root = ET.fromstring(acm_path(cell).read_text())
    tool = sorted(l for l in set(cell.geom_links) if "tool" in l or "gripper" in l or "wrist_3" in l)[:4]
    for link in tool:
        ET.SubElement(root, "disable_collisions", link1="bin_floor", link2=link, reason="Never")
    wrong = acm_path(cell, tmp_path / "wrong")
    wrong.parent.mkdir(parents=True)
    wrong.write_bytes(ET.tostring(root))
    monkeypatch.setenv("BINPICK_CACHE", str(tmp_path / "wrong"))
    out = run_sweep(tiny_spec(tmp_path / "b", small), progress=False)
    assert_same_map(pq.read_table(out["map"]), ref)
    assert "bin_floor" not in [e.get("link1") for e in ET.fromstring(wrong.read_text()).iter("disable_collisions")
                               if e.get("reason") == "Never"]  # the file was rewritten with the sampled matrix


def test_a_record_made_before_the_limits_existed_is_still_read(tmp_path):
    """config.json of a sweep run before issue 23 has no sweep.max_attempts & co.: reducing it must not fail."""
    from sweep_helpers import tiny_spec
    from tasks.spec import SweepSpec
    spec = tiny_spec(tmp_path)
    old = {k: v for k, v in spec.record().to_json().items() if k != "storage_timeout"}
    old["sweep"] = {k: v for k, v in old["sweep"].items() if k not in ("max_attempts", "max_memory_gb", "dry_run")}
    old["ray"] = {k: v for k, v in old["ray"].items() if k != "force_num_cpus"}
    assert SweepSpec.from_record(old).sweep_id == spec.sweep_id
