"""Entry point: ``python -m sweep [hydra overrides]``.

Every failure is one line on stderr and a non-zero exit: ``error: ...`` (exit 2) for bad input, storage or
cluster failures; ``interrupted: ...`` for Ctrl-C (130) and SIGTERM (143). ``BINPICK_DEBUG=1`` shows the
traceback as well.
"""

from __future__ import annotations

import io
import logging
import os
import shlex
import signal
import sys
import threading
import time

from binpick_core.log import error, warn

STARTED = time.time()  # the command's own clock: what the user waits for, start-up and report included


def main() -> int:
    from tasks.signals import Terminated, install_sigterm, interrupted_line, report, signalled, terminated
    install_sigterm()  # first: a SIGTERM while the libraries load is the same one line and exit 143
    try:
        code = _main(terminated)
    except BaseException as e:  # a signal outside the sweep (loading, composing, shutting down): nothing started
        if isinstance(e, SystemExit) and e.code == signal.SIGTERM:  # Ray's own SIGTERM handler: sys.exit(15)
            e = Terminated()
        if not (isinstance(e, KeyboardInterrupt) or signalled()) or isinstance(e, SystemExit):
            raise
        # (Python may wrap it: a KeyboardInterrupt inside a class body's __set_name__ becomes a RuntimeError)
        report(interrupted_line(terminated(e)))
        code = 143 if terminated(e) else 130
    if signalled() or any(t.name == "storage-check" and t.is_alive() for t in threading.enumerate()):
        # A storage check that got no answer is still inside pyarrow, whose exit handlers would wait for it.
        # After a signal, the interpreter's own exit may still end the process by SIGINT (exit -2, not 130:
        # seen once on CI, the line already printed); shards, tables and Ray are closed by now.
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


def _main(terminated) -> int:
    from tasks.signals import interrupted_line, report, signalled
    import hydra
    from omegaconf import DictConfig

    from binpick_core import BinpickError
    import tasks.config  # noqa: F401  (registers the schema's planning and regions defaults with Hydra)

    status = {"code": 0}
    try:
        _check_config_files(sys.argv[1:])
    except BinpickError as e:
        error(str(e))
        return 2
    # --dry-run: the spelling of sweep.dry_run=true a lab types before a thesis-size run (Hydra has no such flag)
    sys.argv[1:] = ["sweep.dry_run=true" if a == "--dry-run" else a for a in sys.argv[1:]]
    if "sweep.dry_run=true" in sys.argv[1:]:
        code = _dry_run(sys.argv[1:])
        if code is not None:
            return code

    # Hydra reports a composition error (an override of a key that does not exist, an unknown group option) on
    # several lines and exits 1; hold stderr until the config is composed and turn such a report into one line.
    real_stderr, held = sys.stderr, io.StringIO()

    def release() -> None:
        if sys.stderr is held:
            sys.stderr = real_stderr
            real_stderr.write(held.getvalue())

    @hydra.main(version_base="1.3", config_path="pkg://conf", config_name="config")
    def _run(cfg: DictConfig) -> None:
        release()
        spec = None
        try:
            from hydra.core.hydra_config import HydraConfig

            from tasks.config import to_plain
            from tasks.size import preflight
            from tasks.spec import SweepSpec
            raw = to_plain(cfg, HydraConfig.get())
            command = "`" + " ".join(["python -m sweep", *map(shlex.quote, HydraConfig.get().overrides.task)]) + "`"
            spec = SweepSpec.from_dict(raw, command=command)
            preflight(spec)  # the size first: a dry run or a refused sweep loads none of the driver's work
            if spec.sweep.dry_run:
                out = {"dry_run": True}
            else:
                from sweep.run import run_sweep
                out = run_sweep(spec, snapshot=_hydra_snapshot(cfg), size_checked=True)
        except BinpickError as e:
            _debug()
            error(str(e))
            status["code"] = 2
            return
        except BaseException as e:
            _debug()
            if isinstance(e, KeyboardInterrupt) or (signalled() and not isinstance(e, SystemExit)):
                # shards are atomic: what finished is kept, a rerun computes the rest (a signal may reach us
                # wrapped, e.g. as the RuntimeError of a class body's __set_name__ during an import)
                report(interrupted_line(terminated(e), spec.root if spec else None))
                status["code"] = 143 if terminated(e) else 130
                return
            if not isinstance(e, OSError):
                raise
            # storage the checks could not foresee (e.g. the disk filled while reducing)
            where = spec.root.partition("?")[0] if spec else "the output root"
            error(f"{e.strerror or e} ({getattr(e, 'filename', None) or where}); complete shards are kept in "
                  f"{where}; rerun the same command to resume")
            status["code"] = 2
            return
        _print_result(out)

    sys.stderr = held
    try:
        _run()
    except SystemExit as e:
        if sys.stderr is held and e.code not in (0, None):
            sys.stderr = real_stderr
            if signalled():  # Hydra reported the interruption as its own failure
                raise KeyboardInterrupt from None
            error(_one_line(held.getvalue()))
            return 2
        raise
    finally:
        release()
        _shutdown_ray()
    return status["code"]


def _one_line(report: str) -> str:
    """Hydra's report of a composition error as one line."""
    text = report.split("Config search path:")[0]
    if "Traceback (most recent call last)" in text:  # Hydra's own failure: its last exception, not its stack
        text = _last_exception(text)
    return "; ".join(l.strip() for l in text.splitlines()
                     if l.strip() and not l.strip().startswith(("Set the environment variable HYDRA_FULL_ERROR",
                                                                "full_key:", "object_type=")))


def _dry_run(argv) -> int | None:
    """``--dry-run`` without Hydra's app machinery, which composes the config twice and sets up a job: one compose
    (tasks.config.compose), ~0.3 CPU s less of a command that must answer in seconds on a loaded machine. None:
    an argument only Hydra's app knows (``-m``, ``--cfg``, ...), for the ordinary path."""
    from binpick_core import BinpickError
    from tasks.config import compose
    from tasks.size import preflight
    from tasks.spec import SweepSpec
    overrides, config_dir, args = [], None, iter(argv)
    for a in args:
        if a in ("--config-dir", "-cd"):
            config_dir = next(args, None)
        elif a.startswith(("--config-dir=", "-cd=")):
            config_dir = a.split("=", 1)[1]
        elif a.startswith("-") or config_dir == "":
            return None
        else:
            overrides.append(a)
    try:
        try:
            raw = compose(overrides, config_dir)
        except BinpickError:
            raise
        except Exception as e:  # noqa: BLE001 - Hydra's composition errors (unknown key, group option, ...)
            cause = f"\n{e.__cause__}" if e.__cause__ else ""  # (Hydra's app prints the cause too)
            error(_one_line(f'{e}{cause}'))
            return 2
        command = "`" + " ".join(["python -m sweep", *map(shlex.quote, overrides)]) + "`"
        preflight(SweepSpec.from_dict(raw, command=command))
    except BinpickError as e:
        _debug()
        error(str(e))
        return 2
    _print_result({"dry_run": True})
    return 0


def _check_config_files(argv) -> None:
    """The YAML files of the user's ``--config-dir`` that the overrides pick (``cell=my_cell``): read first, so a
    syntax error is one line with the file, line and column, and a file that is not text is named (Hydra prints a
    traceback for either)."""
    from binpick_core.files import read_yaml
    dirs = [a.split("=", 1)[1] for a in argv if a.startswith(("--config-dir=", "-cd="))]
    dirs += [b for a, b in zip(argv, argv[1:]) if a in ("--config-dir", "-cd")]
    for d in dirs:
        for a in argv:
            key, eq, value = a.lstrip("+~").partition("=")
            path = os.path.join(d, key, f"{value}.yaml")
            if eq and not a.startswith("-") and "." not in key and value and os.path.isfile(path):
                read_yaml(path, key)


def _last_exception(text: str) -> str:
    """The exception lines at the end of a traceback (after its last source line)."""
    lines = text.rstrip().splitlines()
    last = max((i for i, l in enumerate(lines) if l.lstrip().startswith('File "')), default=-1)
    rest = [l for l in lines[last + 1:] if l.strip() and not set(l.strip()) <= set("^~ ")]
    return "\n".join(rest[1:] if len(rest) > 1 else rest)[:400]


def _print_result(out: dict) -> None:
    if out.get("dry_run"):
        print("dry run: nothing was built or written")
        return
    if out.get("partial"):
        warn(f"PARTIAL map: {out['missing_chunks']} chunks missing (reduce.allow_partial=true)")
    print(out["summary"])
    if out.get("wall_capped"):  # planning.budget=checks: outcomes the wall clock, not the budget, decided
        warn(f"{out['wall_capped']} attempts were stopped by the wall-clock safety net, not the check budget "
             f"(planning.wall_cap): their outcomes depend on this machine's speed; raise planning.wall_cap")
    print(f"\nmap:     {out['map']}")
    if out["figures"]:
        print(f"figures: {len(out['figures'])} in {out['root']}/figures/")
    if out.get("report"):
        print(f"report:  {out['report']}")
    print(f"wall time {out['wall_time']:.1f} s for {out['attempts']} attempts "
          f"({len(out['computed'])} chunks computed)"
          + (f"; {out['total_wall_time']:.1f} s over the sweep's {out['invocations']} invocations (run.json)"
             if out["invocations"] > 1 else ""))
    print(f"command {time.time() - STARTED:.1f} s in all, start-up included"
          + (f" (report {out['report_time']:.1f} s)" if out.get("report_time") is not None else ""))


def _hydra_snapshot(cfg) -> dict:
    """What Hydra's ``.hydra/`` holds: the composed config and the command line's overrides."""
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf
    overrides = list(HydraConfig.get().overrides.task)
    return {"config.yaml": OmegaConf.to_yaml(cfg, resolve=True),
            "overrides.yaml": OmegaConf.to_yaml(OmegaConf.create(overrides))}


def _debug() -> None:
    if os.environ.get("BINPICK_DEBUG"):
        import traceback
        traceback.print_exc()


def _shutdown_ray() -> None:
    """Leave Ray cleanly (an interpreter exit with Ray's threads still running can abort with a C-level dump)."""
    import signal
    try:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        if "ray" in sys.modules:  # also when a signal cut ray.init short: its processes may be up, not connected
            import ray
            ray.shutdown()
    except BaseException:
        pass


if __name__ == "__main__":
    sys.exit(main())
