"""Entry point: ``python -m sweep [hydra overrides]``."""

from __future__ import annotations

import sys


def main() -> int:
    import hydra
    from omegaconf import DictConfig

    from binpick_core import BinpickError

    status = {"code": 0}

    @hydra.main(version_base="1.3", config_path="pkg://conf", config_name="config")
    def _run(cfg: DictConfig) -> None:
        from sweep.config import to_plain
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

    _run()
    return status["code"]


if __name__ == "__main__":
    sys.exit(main())
