"""Entry point: ``python -m sweep [hydra overrides]``.

Every failure is one line on stderr and a non-zero exit: ``error: ...`` (exit 2) for bad input, storage or
cluster failures; ``interrupted: ...`` for Ctrl-C (130) and SIGTERM (143). ``BINPICK_DEBUG=1`` shows the
traceback as well.
"""

from __future__ import annotations

import io
import os
import shlex
import sys
import time

STARTED = time.time()  # the command's own clock: what the user waits for, start-up and report included


def main() -> int:
    import hydra
    from omegaconf import DictConfig

    from binpick_core import BinpickError
    from sweep.run import Terminated, install_sigterm
    import tasks.config  # noqa: F401  (registers the schema's planning and regions defaults with Hydra)

    status = {"code": 0}
    install_sigterm()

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
        from hydra.core.hydra_config import HydraConfig

        from tasks.config import to_plain
        from sweep.run import run_sweep
        from tasks.spec import SweepSpec
        spec = None
        try:
            raw = to_plain(cfg, HydraConfig.get())
            raw["_command"] = "`" + " ".join(["python -m sweep", *map(shlex.quote, HydraConfig.get().overrides.task)]) + "`"
            spec = SweepSpec.from_dict(raw)
            out = run_sweep(spec, snapshot=_hydra_snapshot(cfg))
        except BinpickError as e:
            _debug()
            print(f"error: {e}", file=sys.stderr)
            status["code"] = 2
            return
        except KeyboardInterrupt as e:  # shards are atomic: what finished is kept, a rerun computes the rest
            _debug()
            where = spec.root.partition("?")[0] if spec else "the output root"
            what = "terminated (SIGTERM)" if isinstance(e, Terminated) else "interrupted"
            print(f"\n{what}: complete shards are kept in {where}; rerun the same command to resume",
                  file=sys.stderr)
            status["code"] = 143 if isinstance(e, Terminated) else 130
            return
        except OSError as e:  # storage the checks could not foresee (e.g. the disk filled while reducing)
            _debug()
            where = spec.root.partition("?")[0] if spec else "the output root"
            print(f"error: {e.strerror or e} ({getattr(e, 'filename', None) or where}); complete shards are kept "
                  f"in {where}; rerun the same command to resume", file=sys.stderr)
            status["code"] = 2
            return
        _print_result(out)

    sys.stderr = held
    try:
        _run()
    except SystemExit as e:
        if sys.stderr is held and e.code not in (0, None):
            sys.stderr = real_stderr
            text = held.getvalue().split("Config search path:")[0]
            lines = [l.strip() for l in text.splitlines()
                     if l.strip() and not l.strip().startswith(("Set the environment variable HYDRA_FULL_ERROR",
                                                                "full_key:", "object_type="))]
            print(f"error: {'; '.join(lines)}", file=sys.stderr)
            return 2
        raise
    finally:
        release()
        _shutdown_ray()
    return status["code"]


def _print_result(out: dict) -> None:
    if out.get("partial"):
        print(f"warning: PARTIAL map: {out['missing_chunks']} chunks missing (reduce.allow_partial=true)",
              file=sys.stderr)
    print(out["summary"])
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
        if "ray" in sys.modules:
            import ray
            if ray.is_initialized():
                ray.shutdown()
    except BaseException:
        pass


if __name__ == "__main__":
    sys.exit(main())
