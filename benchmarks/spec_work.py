"""How often building a SweepSpec finds and hashes the cell's files and parses its URDF (issue 24: "building it
parses the URDF/SRDF and hashes every cell file three times"). Counts calls, not time:

    PYTHONPATH=<tree> python benchmarks/spec_work.py     # run it in each tree to compare
"""

import collections

import binpick_core.cell.build as build
import binpick_core.cell.geometry_io as gio

calls = collections.Counter()


def counted(mod, name):
    f = getattr(mod, name)

    def call(*a, **k):
        calls[name] += 1
        return f(*a, **k)
    setattr(mod, name, call)


for n in ("file_sha256", "urdf_mesh_files", "resolve"):
    counted(gio, n)
counted(build, "robot_models")

if __name__ == "__main__":
    from tasks.config import compose
    from tasks.spec import SweepSpec
    cfg = compose(["sweep=tiny"])
    calls.clear()
    spec = SweepSpec.from_dict(cfg)
    n = dict(calls)
    print(f"cell files: {len(spec.cell.files())}; one SweepSpec.from_dict (sweep=tiny, the thesis cell): "
          f"{n.get('file_sha256', 0)} file hashes, {n.get('resolve', 0)} path resolutions, "
          f"{n.get('urdf_mesh_files', 0)} URDF mesh scans, {n.get('robot_models', 0)} pinocchio model builds")
