"""Fault injection on a small sweep: every fault ends in the uninterrupted run's map (all columns but the measured
planning time; ``cost`` is deterministic with weights.phi4=checks) or in one clear line and a non-zero exit.

Cases: kill -9 a worker (retried; with ray.max_retries=0 one line); SIGINT / SIGTERM of the driver, then a rerun;
truncated, random, wrong-schema, misnamed (copied over another index and another rep) and extra shards; a
second driver on a locked sweep; incomplete sweeps refused unless a partial map is asked for; an unreachable
ray.address; output_root a file / under /proc; a bin through the robot; a bin region below the floor; an S3
output root on a local S3 server (moto), interrupted and resumed there.
"""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from sweep_helpers import SMALL, assert_same_map, tiny_spec

pytestmark = pytest.mark.slow  # sweeps, Ray or subprocesses: outside the `-m "not slow"` loop

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def sweep_cmd(out, *extra):
    return [sys.executable, "-m", "sweep", "sweep=tiny", "report=false", f"output_root='{out}'", *SMALL, *extra]


def run_cli(cmd, timeout=300, env=None):
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **(env or {})})


def one_line(stderr: str, prefix: str) -> str:
    lines = [l for l in stderr.splitlines() if l.strip().startswith(prefix)]
    assert len(lines) == 1, stderr[-3000:]
    assert "Traceback" not in stderr, stderr[-3000:]
    return lines[0]


def free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.fixture(scope="module")
def reference(local_ray, tmp_path_factory):
    """The uninterrupted run (in this process, on the module's local Ray)."""
    from sweep.run import run_sweep
    spec = tiny_spec(tmp_path_factory.mktemp("ref"), SMALL)
    out = run_sweep(spec, progress=False)
    return spec, pq.read_table(out["map"])


def copy_sweep(reference, tmp_path):
    """The reference sweep's folder copied under a new output_root: same sweep id, own files."""
    spec, _ = reference
    shutil.copytree(spec.root, tmp_path / spec.sweep_id)
    return tiny_spec(tmp_path, SMALL)


def shard(spec, chunk):
    return os.path.join(spec.root, "shards", chunk.relpath)


def wait_for_shards(root, n, proc, timeout=120):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if proc.poll() is not None:
            raise AssertionError(f"the sweep ended before it could be interrupted: {proc.stderr.read()[-2000:]}")
        found = sum(len([f for f in fs if f.endswith(".arrow")]) for _, _, fs in os.walk(os.path.join(root, "shards")))
        if found >= n:
            return found
        time.sleep(0.05)
    raise AssertionError("no shards appeared")


def test_deterministic_cost_two_runs_same_map(reference, tmp_path):
    """A second, independent run (resume off) gives the same map, cost and ranking included."""
    from sweep.run import run_sweep
    spec, ref = reference
    again = run_sweep(tiny_spec(tmp_path, [*SMALL, "sweep.resume=false"]), progress=False)
    m = pq.read_table(again["map"])
    assert_same_map(m, ref)
    assert json.loads(m.schema.metadata[b"weights"])["phi4"] == "checks"
    reach = m["reachable"].to_numpy(zero_copy_only=False)
    assert reach.any() and (m["n_checks"].to_numpy()[reach] > 0).all()


@pytest.mark.parametrize("sig,code,word", [(signal.SIGINT, 130, "interrupted:"),
                                           (signal.SIGTERM, 143, "terminated (SIGTERM):")])
def test_signal_then_rerun_gives_the_same_map(reference, tmp_path, sig, code, word):
    from sweep.run import run_sweep
    spec, ref = reference
    p = subprocess.Popen(sweep_cmd(tmp_path), cwd=ROOT, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    wait_for_shards(os.path.join(tmp_path, spec.sweep_id), 2, p)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == code, err[-3000:]
    assert "rerun the same command to resume" in one_line(err, word)
    mine = tiny_spec(tmp_path, SMALL)
    log = json.load(open(os.path.join(mine.root, "run.json")))
    assert log["status"] == "interrupted"
    out = run_sweep(mine, progress=False)
    assert 0 < len(out["computed"]) < len(mine.chunks())  # it was interrupted, and only the rest is computed
    assert_same_map(pq.read_table(out["map"]), ref)
    assert [r["status"] for r in json.load(open(os.path.join(mine.root, "run.json")))["invocations"]] == \
        ["interrupted", "done"]


def _kill_a_worker(p, timeout=120):
    """SIGKILL one Ray worker (a descendant of the driver ``p``) while it runs a chunk."""
    import psutil
    t0 = time.time()
    while time.time() - t0 < timeout:
        assert p.poll() is None, p.stderr.read()[-2000:]
        try:
            kids = psutil.Process(p.pid).children(recursive=True)
        except psutil.NoSuchProcess:
            kids = []
        for k in kids:
            try:
                if "run_chunk" in " ".join(k.cmdline()) or "run_chunk" in k.name():
                    k.send_signal(signal.SIGKILL)
                    return k.pid
            except psutil.Error:
                continue
        time.sleep(0.05)
    raise AssertionError("no worker ran a chunk")


def test_killed_worker_is_retried_and_the_map_is_the_same(reference, tmp_path):
    spec, ref = reference
    p = subprocess.Popen(sweep_cmd(tmp_path), cwd=ROOT, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    _kill_a_worker(p)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 0, err[-3000:]
    assert_same_map(pq.read_table(os.path.join(tmp_path, spec.sweep_id, "map.parquet")), ref)


def test_killed_worker_without_retries_is_one_line(reference, tmp_path):
    spec, _ = reference
    p = subprocess.Popen(sweep_cmd(tmp_path, "ray.max_retries=0"), cwd=ROOT, stderr=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True)
    _kill_a_worker(p)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 2, err[-3000:]
    line = one_line(err, "error:")
    assert "died" in line and "ray.max_retries=0" in line and "rerun the same command to resume" in line
    assert str(tmp_path) in line
    assert not os.path.exists(os.path.join(tmp_path, spec.sweep_id, "map.parquet"))  # no map from a part


def test_damaged_misnamed_and_extra_shards(reference, tmp_path, capsys):
    """Only this sweep's whole shards, each at its own chunk's path, are reused or reduced; the rest is
    recomputed; files that are no shard are named in one warning line each and change nothing."""
    from sweep.run import run_sweep
    _, ref = reference
    spec = copy_sweep(reference, tmp_path)
    c = spec.chunks()
    same_rep_other_index = [x for x in c if x.rep == c[0].rep and x.index == 7][0]
    other_rep = [x for x in c if x.rep == 1 and x.index == c[2].index][0]
    with open(shard(spec, c[0]), "r+b") as f:  # truncated
        f.truncate(os.path.getsize(shard(spec, c[0])) // 2)
    with open(shard(spec, c[1]), "wb") as f:  # random bytes
        f.write(os.urandom(4000))
    with pa.ipc.new_file(shard(spec, c[3]), pa.schema([("x", pa.int64())])) as w:  # wrong schema
        w.write_table(pa.table({"x": list(range(6))}))
    shutil.copy(shard(spec, same_rep_other_index), shard(spec, c[4]))  # a valid shard of another index
    shutil.copy(shard(spec, other_rep), shard(spec, c[2]))  # a valid shard of another rep
    extra = [shard(spec, c[5]) + ".bak", os.path.join(spec.root, "shards", "notes.txt")]
    shutil.copy(shard(spec, c[5]), extra[0])
    open(extra[1], "w").write("observations\n")
    stale = os.path.join(os.path.dirname(shard(spec, c[6])), ".part-abc123.tmp")
    open(stale, "wb").write(b"half a shard")
    capsys.readouterr()
    out = run_sweep(spec, progress=False)
    err = capsys.readouterr().err
    assert sorted(x.index + 100 * x.rep for x in out["computed"]) == sorted(x.index + 100 * x.rep
                                                                          for x in (c[0], c[1], c[2], c[3], c[4]))
    m = pq.read_table(out["map"])
    assert_same_map(m, ref)
    assert set(m["repetitions"].to_pylist()) == {2}  # the .bak copy is not a third repetition
    warned = [l for l in err.splitlines() if l.startswith("warning: ignoring")]
    assert len(warned) == 2 and all(any(os.path.basename(e) in l for l in warned) for e in extra), err
    assert not os.path.exists(stale)
    mask = os.umask(0)
    os.umask(mask)
    for f in (out["map"], shard(spec, c[0]), os.path.join(spec.root, "run.json")):  # rewritten files follow the umask
        assert os.stat(f).st_mode & 0o777 == 0o666 & ~mask, f


def test_incomplete_sweep_is_refused_unless_partial_is_asked_for(reference, tmp_path):
    from binpick_core import BinpickError
    from results.reduce import reduce_sweep
    spec = copy_sweep(reference, tmp_path)
    c = spec.chunks()
    os.unlink(shard(spec, c[0]))
    os.unlink(shard(spec, c[-1]))
    with pytest.raises(BinpickError) as e:
        reduce_sweep(spec, figures=False)
    msg = str(e.value)
    assert "\n" not in msg and "2 of 18 chunks" in msg and "RRTConnect/length/bin rep 0: 1" in msg
    assert "rep 1: 1" in msg and "allow_partial" in msg
    out = reduce_sweep(spec, figures=False, allow_partial=True)
    meta = pq.read_schema(out["map"]).metadata
    assert meta[b"partial"] == b"true" and meta[b"missing_chunks"] == b"2"
    # the report and the reduce CLI refuse as well, with one line
    r = run_cli([sys.executable, "-m", "results.reduce", spec.root])
    assert r.returncode == 2 and "2 of 18 chunks" in one_line(r.stderr, "error:")
    os.unlink(out["map"])
    r = run_cli([sys.executable, "-m", "results.reduce", spec.root, "--allow-partial", "--no-figures"])
    assert r.returncode == 0 and "PARTIAL map" in r.stdout, r.stderr
    pq.write_table(pq.read_table(out["map"]).replace_schema_metadata(
        {**meta, b"partial": b"false"}), out["map"])  # a map that claims to be complete, shards missing
    r = run_cli([sys.executable, "-m", "results.report", spec.root, "--no-cell", "--ik-seed-study", "off"])
    assert r.returncode == 2 and "incomplete" in one_line(r.stderr, "error:")


def test_second_driver_refuses_while_the_first_holds_the_lock(reference, tmp_path):
    from binpick_core.files import Storage
    from binpick_core.storage_lock import SweepLock
    spec = copy_sweep(reference, tmp_path)
    before = open(os.path.join(spec.root, "run.json")).read()
    lock = SweepLock(Storage(spec.root), spec.sweep_id)  # this process is the first driver
    try:
        r = run_cli(sweep_cmd(tmp_path))
    finally:
        lock.release()
    assert r.returncode == 2
    line = one_line(r.stderr, "error:")
    assert "being run by another driver" in line and f"pid {os.getpid()}" in line
    assert open(os.path.join(spec.root, "run.json")).read() == before  # nothing changed
    assert os.path.exists(os.path.join(spec.root, "map.parquet"))


def test_unreachable_ray_address_fails_within_the_timeout(tmp_path):
    t0 = time.time()
    r = run_cli(sweep_cmd(tmp_path / "out", f"ray.address=127.0.0.1:{free_port()}", "ray.connect_timeout=3"))
    assert r.returncode == 2 and time.time() - t0 < 60
    assert "cannot reach 127.0.0.1" in one_line(r.stderr, "error:")
    assert not (tmp_path / "out").exists()  # nothing written before the cluster answers


@pytest.mark.parametrize("where,expect", [("file", "is a file"), ("/proc/binpick", "system folder")])
def test_bad_output_root_is_one_line(tmp_path, where, expect):
    if where == "file":
        where = str(tmp_path / "a_file")
        open(where, "w").write("x")
    r = run_cli(sweep_cmd(where))
    assert r.returncode == 2 and expect in one_line(r.stderr, "error:")


def test_bin_through_the_robot_and_grasps_below_the_floor_are_refused(tmp_path):
    r = run_cli(sweep_cmd(tmp_path / "o", "++cell.bin.center=[0,0,0.05]", "++cell.bin.inner=[1,1]",
                          "++cell.acm.samples=300"))
    line = one_line(r.stderr, "error:")
    assert r.returncode == 2 and "in every one of 300 sampled configurations" in line and "bin_" in line, line
    assert "shoulder_link" in line or "upper_arm_link" in line
    r = run_cli(sweep_cmd(tmp_path / "o", "++sweep.region_overrides.bin.height=-5"))
    assert r.returncode == 2 and "regions.bin.height" in one_line(r.stderr, "error:")
    assert not (tmp_path / "o").exists()


# ---- S3: a real S3 API server (moto) on localhost -------------------------------------------------------
@pytest.fixture(scope="module")
def s3_server():
    moto_server = pytest.importorskip("moto.server")
    import logging
    logging.getLogger("werkzeug").setLevel(logging.ERROR)
    port = free_port()
    server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=port, verbose=False)
    server.start()
    env = {"AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing", "AWS_DEFAULT_REGION": "us-east-1"}
    yield port, env
    server.stop()


def test_s3_output_root_interrupted_and_resumed(reference, s3_server, monkeypatch):
    from binpick_core.files import Storage
    from results.reduce import read_map
    from sweep.run import run_sweep
    port, env = s3_server
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    _, ref = reference
    uri = f"s3://sweeps/lab?endpoint_override=127.0.0.1:{port}&scheme=http&allow_bucket_creation=true"
    spec = tiny_spec(f"'{uri}'", SMALL)
    assert spec.root.startswith("s3://sweeps/lab/" + spec.sweep_id)
    store = Storage(spec.root)
    p = subprocess.Popen(sweep_cmd(uri), cwd=ROOT, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                         env={**os.environ, **env})
    t0 = time.time()
    while len([f for f in store.list_files("shards") if f.endswith(".arrow")]) < 2:
        assert p.poll() is None and time.time() - t0 < 120, p.stderr.read()[-2000:]
        time.sleep(0.1)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err[-3000:]
    assert "s3://sweeps/lab/" in one_line(err, "interrupted:") and "endpoint" not in err
    out = run_sweep(spec, progress=False)
    assert 0 < len(out["computed"]) < len(spec.chunks())
    assert out["map"] == f"s3://sweeps/lab/{spec.sweep_id}/map.parquet"
    assert_same_map(read_map(spec.root), ref)
    assert not os.path.exists(os.path.join(ROOT, "s3:"))  # no local folder named after the scheme


def test_s3_lock_object_refuses_a_second_driver_and_is_taken_over_when_stale(s3_server, monkeypatch, capsys):
    """Object stores have no lock primitive: an advisory lock object with a heartbeat (binpick_core.storage_lock.SweepLock)."""
    import threading

    from binpick_core import BinpickError
    from binpick_core.files import Storage
    from binpick_core.storage_lock import LOCK_OBJECT, SweepLock
    port, env = s3_server
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    uri = f"s3://sweeps/locks?endpoint_override=127.0.0.1:{port}&scheme=http&allow_bucket_creation=true"
    store = Storage(uri)
    store.check_writable()
    first = SweepLock(store, "abc", heartbeat=0.2, settle=0.1)
    info = json.loads(store.read_bytes(LOCK_OBJECT))
    assert (info["pid"], info["host"]) == (os.getpid(), socket.gethostname())
    assert {"token", "owner", "started", "heartbeat"} <= set(info)
    time.sleep(0.7)
    assert json.loads(store.read_bytes(LOCK_OBJECT))["heartbeat"] > info["heartbeat"]  # renewed while held
    with pytest.raises(BinpickError) as e:
        SweepLock(store, "abc", settle=0.1)
    msg = str(e.value)
    assert "\n" not in msg and "is being run by another driver" in msg and f"pid {os.getpid()}" in msg
    assert "nothing was changed" in msg and "endpoint" not in msg
    first.release()
    assert not store.exists(LOCK_OBJECT)
    # a driver killed with -9 leaves its lock object: once it is older than `stale`, the next driver takes it over
    dead = {"token": "dead", "pid": 4711, "host": "node3", "owner": "lab", "started": "2026-01-01T00:00:00Z",
            "heartbeat": time.time() - 500}
    store.write_text(LOCK_OBJECT, json.dumps(dead))
    second = SweepLock(store, "abc", settle=0.1)
    assert "taking over the stale lock of sweep abc (pid 4711 of lab on node3" in capsys.readouterr().err
    second.release()
    # two drivers that both found no lock: the one that wrote last holds it, the other refuses on reading back
    racer = threading.Timer(0.2, lambda: store.write_text(LOCK_OBJECT, json.dumps({**dead, "heartbeat": time.time()})))
    racer.start()
    with pytest.raises(BinpickError, match="pid 4711 of lab on node3"):
        SweepLock(store, "abc", settle=0.8)
    racer.join()


def test_s3_second_driver_is_one_line_and_changes_nothing(s3_server, monkeypatch):
    from binpick_core.files import Storage
    from binpick_core.storage_lock import SweepLock
    port, env = s3_server
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    uri = f"s3://sweeps/second?endpoint_override=127.0.0.1:{port}&scheme=http&allow_bucket_creation=true"
    spec = tiny_spec(f"'{uri}'", SMALL)
    store = Storage(spec.root)
    store.check_writable()
    lock = SweepLock(store, spec.sweep_id, settle=0.1)  # this process is the first driver
    try:
        r = run_cli(sweep_cmd(uri), env=env)
    finally:
        lock.release()
    assert r.returncode == 2
    assert f"pid {os.getpid()}" in one_line(r.stderr, "error:")
    assert store.list_files() == []  # no config.json, run.json or shard of the second driver


def test_workers_plan_with_the_collision_matrix_the_driver_ships(tmp_path, monkeypatch):
    """A node computes no matrix of its own: the one in the driver's shipment is what its cell uses."""
    import dataclasses

    from binpick_core.cell.build import build_cell
    from binpick_core.collision.acm import acm_inputs, acm_path
    from tasks import shards
    from tasks.shipment import Shipment
    spec = tiny_spec(tmp_path, SMALL)
    cell = build_cell(spec.cell_spec())
    acm = cell.acm
    marked = type(acm)(dict(acm.disabled), dict(acm.constant))
    marked.disabled[frozenset(("shoulder_link", "wrist_3_link"))] = "User"  # sampling would not disable this pair
    assert not acm.allowed("shoulder_link", "wrist_3_link")
    shipment = Shipment.collect(cell)
    shipment = dataclasses.replace(shipment, cache={acm_path(cell).name:
                                                            marked.to_srdf("r", acm_inputs(cell)).encode()})
    monkeypatch.setenv("BINPICK_CACHE", str(tmp_path / "node_cache"))  # a fresh node
    monkeypatch.setattr(shards, "_WORKER", {})
    node_cell, _, _ = shards._worker_state(spec, shipment)
    assert node_cell.acm.disabled == marked.disabled


@pytest.fixture()
def small_disk(tmp_path):
    """A 96 KiB tmpfs (needs root and mount rights; skipped elsewhere)."""
    d = tmp_path / "disk"
    d.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=96k", "tmpfs", str(d)],
                                           capture_output=True).returncode != 0:
        pytest.skip("cannot mount a small tmpfs here")
    yield d
    subprocess.run(["umount", "-l", str(d)], capture_output=True)


def test_full_and_read_only_disk_are_one_line_and_resume(reference, small_disk):
    from binpick_core import BinpickError
    from sweep.run import run_sweep
    _, ref = reference
    spec = tiny_spec(small_disk, SMALL)
    # the sweep keeps its cell's files (the UR5's meshes): the disk holds them, the config and a few shards
    cell = os.path.join(reference[0].root, "cell")
    pages = sum(-(-os.path.getsize(os.path.join(d, f)) // 4096) for d, _, fs in os.walk(cell) for f in fs)
    subprocess.run(["mount", "-o", f"remount,size={96 * 1024 + 4096 * pages}", str(small_disk)], check=True)
    with pytest.raises(BinpickError) as e:
        run_sweep(spec, progress=False)
    msg = str(e.value)
    assert "\n" not in msg and "No space left on device" in msg and "rerun the same command to resume" in msg
    kept = [f for _, _, fs in os.walk(small_disk) for f in fs if f.endswith(".arrow")]
    assert 0 < len(kept) < len(spec.chunks())
    assert not [f for _, _, fs in os.walk(small_disk) for f in fs if f.endswith(".tmp")]  # nothing half-written
    subprocess.run(["mount", "-o", "remount,ro", str(small_disk)], check=True)
    with pytest.raises(BinpickError, match="output_root: cannot write to .*[Rr]ead-only file system"):
        run_sweep(spec, progress=False)
    subprocess.run(["mount", "-o", f"remount,rw,size={4 * 2 ** 20 + 4096 * pages}", str(small_disk)], check=True)
    out = run_sweep(spec, progress=False)
    assert 0 < len(out["computed"]) and len(out["computed"]) + len(kept) == len(spec.chunks())
    assert_same_map(pq.read_table(out["map"]), ref)


@pytest.mark.parametrize("override,field", [
    ("++weights.phi4=wallclock", "weights.phi4"), ("++reduce.allow_partial=maybe", "reduce.allow_partial"),
    ("++reduce.allow_parital=true", "reduce.allow_parital"), ("ray.connect_timeout=-1", "ray.connect_timeout"),
])
def test_new_settings_are_checked(tmp_path, override, field):
    from binpick_core import BinpickError
    with pytest.raises(BinpickError, match=field.replace(".", r"\.")):
        tiny_spec(tmp_path, [override])
