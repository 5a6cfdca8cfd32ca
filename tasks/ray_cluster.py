"""The project's one way to start or join Ray: a local Ray of our own, or a cluster probed first (an unreachable
or ambiguous address is one line, not a wait without end). The sweep driver and the evaluation's planning pool
both start Ray here."""

from __future__ import annotations

import os
import signal
import socket
from pathlib import Path

from binpick_core import BinpickError
from tasks.signals import install_sigterm, raise_signal_exception, signals_installed

PROJECT_ROOT = Path(__file__).resolve().parents[1]
_REACHED: set = set()  # addresses probed in this process: the driver probes before writing, then starts Ray


def probe_address(address: str, timeout: float) -> None:
    """An unreachable cluster is one line within ``timeout`` (``ray.init`` would wait without end)."""
    if address == "auto":  # Ray picks the latest of this machine's instances, whoever started it: refuse a choice
        found = local_ray_instances()
        if len(found) > 1:
            shown = ", ".join(f"{a} ({user})" for a, user in found[:4]) + (", ..." if len(found) > 4 else "")
            raise BinpickError(f"ray.address: auto is ambiguous, {len(found)} Ray instances run on this machine "
                               f"({shown}); give one as ray.address=<host:port>")
        return  # one (or none: ray.init fails fast)
    if address in _REACHED:
        return
    hostport = address.removeprefix("ray://")
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise BinpickError(f'ray.address: give "auto", "host:6379" or "ray://host:10001", got {address!r}')
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as e:
        raise BinpickError(f"ray.address: cannot reach {address} within {timeout:g} s ({e.strerror or e}); start "
                           f"the cluster (`ray start --head`) or fix ray.address / ray.connect_timeout") from None
    _REACHED.add(address)


def local_ray_instances() -> list[tuple[str, str]]:
    """(GCS address, user) of every Ray instance running on this machine: its ``gcs_server`` processes, their
    node address and the port their session folder records (``gcs_server_port_<node id>``)."""
    import glob
    import pwd
    found = []
    for proc in glob.glob("/proc/[0-9]*"):
        try:
            with open(f"{proc}/cmdline", "rb") as f:
                args = f.read().decode(errors="replace").split("\0")
            if not args[0].endswith("gcs_server"):
                continue
            opts = dict(a[2:].partition("=")[::2] for a in args[1:] if a.startswith("--"))
            port = opts.get("gcs_server_port", "0")
            if port == "0":  # a dynamic port: the session folder holds it
                ports = glob.glob(os.path.join(os.path.dirname(opts.get("log_dir", "").rstrip("/")),
                                               "gcs_server_port_*"))
                port = open(ports[0]).read().strip() if ports else "?"
            try:
                user = pwd.getpwuid(os.stat(proc).st_uid).pw_name
            except KeyError:
                user = str(os.stat(proc).st_uid)
            found.append((f"{opts.get('node-ip-address', '?')}:{port}", user))
        except OSError:  # ended meanwhile, or not ours to read
            continue
    return sorted(found)


_OWN_RAY: dict = {}  # the ray.* settings of the Ray this driver started (a multirun's later jobs may differ)


def init_ray(address: str | None = None, num_cpus: int | None = None, connect_timeout: float = 0.0,
             log_to_driver: bool = True):
    """Ray joined at ``address`` (probed first within ``connect_timeout``; our code shipped to the workers) or,
    without one, a local Ray of our own with ``num_cpus`` workers (the ``ray`` section's meanings). A Ray already
    running in this process is used as it is (tests, notebooks), unless this function started it with other
    settings."""
    import ray
    wanted = (address, num_cpus)
    if ray.is_initialized():
        if _OWN_RAY.get("settings", wanted) == wanted:
            return ray  # ours with these settings, or one the caller started (tests, notebooks): use it
        ray.shutdown()  # ours, started for another job of a multirun with other ray.* settings
    _OWN_RAY["settings"] = wanted
    kwargs = dict(include_dashboard=False, log_to_driver=log_to_driver, configure_logging=False)
    timeout = float(connect_timeout)
    if address and timeout <= 0:
        raise ValueError("init_ray: an address needs its connect_timeout (the ray section's)")
    try:
        if address:
            probe_address(address, timeout)
            # Ship our code to the cluster's workers (they may not have this checkout).
            kwargs["runtime_env"] = {"py_modules": [str(PROJECT_ROOT / m) for m in ("binpick_core", "sweep", "tasks")]}
            ray.init(address=address, **kwargs)
        else:
            # "local": a Ray of our own even when another one runs on this machine (ray.init() would join it)
            ray.init(address="local", num_cpus=num_cpus or os.cpu_count(), **kwargs)
        if signals_installed():  # ray.init installed its own SIGTERM handler (sys.exit(15)): ours again
            install_sigterm()
    except SystemExit as e:  # Ray's handler, for a SIGTERM that came while ray.init ran
        if signals_installed() and e.code in (signal.SIGTERM, signal.SIGINT):
            raise_signal_exception(e.code)
        raise
    except BinpickError:
        raise
    except Exception as e:  # ConnectionError, RuntimeError, ...: no cluster there
        raise BinpickError(f"ray.address: cannot connect to {address or 'a local Ray'}"
                           f"{f' (ray.connect_timeout={timeout:g} s)' if address else ''}: "
                           f"{(str(e).strip() or type(e).__name__).splitlines()[0][:120]}") from None
    return ray
