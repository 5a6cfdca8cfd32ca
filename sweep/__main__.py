"""Entry point: ``python -m sweep [hydra overrides]``."""

from __future__ import annotations

import io
import sys


def main() -> int:
    import hydra
    from omegaconf import DictConfig

    from binpick_core import BinpickError

    status = {"code": 0}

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
        from tasks.config import to_plain
        from sweep.run import run_sweep
        from tasks.spec import SweepSpec
        spec = None
        try:
            spec = SweepSpec.from_dict(to_plain(cfg))
            out = run_sweep(spec)
        except BinpickError as e:
            print(f"error: {e}", file=sys.stderr)
            status["code"] = 2
            return
        except KeyboardInterrupt:  # shards are atomic: what finished is kept, a rerun computes the rest
            where = spec.root if spec else "the output root"
            print(f"\ninterrupted: complete shards are kept in {where}; rerun the same command to resume",
                  file=sys.stderr)
            status["code"] = 130
            return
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
    return status["code"]


if __name__ == "__main__":
    sys.exit(main())
