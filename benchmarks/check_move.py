"""A move-only commit, checked statement by statement: the wings move (c09be0c -> a18a947) changed imports and the
names of modules, nothing else.

    python benchmarks/check_move.py [--before c09be0c] [--after a18a947]

Every Python file of both commits is parsed; import statements and module docstrings are dropped, and every string
constant of the before side has its module names and paths rewritten by the move's table (``MOVED``). What is left,
top-level statement by top-level statement (functions and classes keyed by name, so a function that moved to
another module is found there), must be identical on both sides. One verdict line; exit 1 on any difference.
"""

from __future__ import annotations

import argparse
import ast
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# old binpick_core module -> its wing and new name
MOVED = {
    "cell": "cell.build", "cell_schema": "cell.schema", "geometry_io": "cell.geometry_io",
    "collision": "collision.checker", "acm": "collision.acm", "exact_filter": "collision.exact_filter",
    "certificates": "collision.grid_tables", "filter_covers": "collision.sphere_covers",
    "filter_kernels": "collision.kernels", "certify": "collision.path_certificate",
    "planning": "planning.planner", "ik": "planning.ik", "objectives": "planning.objectives",
    "metrics": "planning.metrics", "sbl": "planning.sbl", "pdf": "planning.sbl_pdf",
    "grasps": "reachability.grasps", "reduce": "reachability.reduce", "map": "reachability.map",
    "levels": "reachability.levels", "placement": "reachability.placement",
    "orientation_tables": "reachability.orientation_tables",
    "ranking": "ranking.ranker", "grasp_io": "ranking.grasp_io", "goal_check": "ranking.goal_check",
    "detector": "ranking.detector",
}
# statements that had to change because their file now sits one folder deeper (paths from ``__file__``) or names
# the moved files by path: listed in the verdict, not hidden
DEPTH = {"ACM_CODE": "the ACM's code files, by path", "acm_version": "reads them from the package folder",
         "PROJECT_ROOT": "Path(__file__).parents[1] -> [2]", "THESIS_CELL": "Path(__file__).parents[1] -> [2]",
         "test_the_provenance_hashes_cover_what_they_say": "builds a fake tree with the moved ranking module"}
_NAMES = "|".join(sorted(MOVED, key=len, reverse=True))
DOTTED, SLASHED = re.compile(rf"binpick_core\.({_NAMES})\b"), re.compile(rf"binpick_core/({_NAMES})\.py\b")


def rewrite(text: str) -> str:
    text = DOTTED.sub(lambda m: "binpick_core." + MOVED[m.group(1)], text)
    return SLASHED.sub(lambda m: "binpick_core/" + MOVED[m.group(1)].replace(".", "/") + ".py", text)


def git(*args) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True, text=True).stdout


class Strip(ast.NodeTransformer):
    """Drop imports; rewrite (before side) or keep string constants."""

    def __init__(self, before: bool):
        self.before = before

    def visit_Import(self, node):
        return None

    visit_ImportFrom = visit_Import

    def visit_Constant(self, node):
        if isinstance(node.value, str) and self.before:
            return ast.copy_location(ast.Constant(rewrite(node.value)), node)
        return node


def statements(ref: str, before: bool) -> Counter:
    """(kind, name or index, dump) of every top-level statement of every .py file at ``ref``."""
    out = Counter()
    for path in git("ls-tree", "-r", "--name-only", ref).split():
        if not path.endswith(".py"):
            continue
        tree = ast.parse(git("show", f"{ref}:{path}"))
        body = tree.body[1:] if tree.body and isinstance(tree.body[0], ast.Expr) and \
            isinstance(getattr(tree.body[0], "value", None), ast.Constant) else tree.body  # module docstring
        top = "binpick_core" if path.startswith("binpick_core/") else path  # the core: a statement may move
        for stmt in body:
            stmt = Strip(before).visit(stmt)
            if stmt is None:
                continue
            target = getattr(stmt, "targets", [None])[0]
            name = getattr(stmt, "name", None) or getattr(target, "id", None) or ast.dump(stmt)[:60]
            out[(top, name, ast.dump(stmt))] += 1
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--before", default="c09be0c")
    ap.add_argument("--after", default="a18a947")
    args = ap.parse_args(argv)
    a, b = statements(args.before, True), statements(args.after, False)
    only_a, only_b = a - b, b - a
    depth = sorted({k[1] for k in only_a | only_b if k[1] in DEPTH})
    only_a, only_b = (Counter({k: n for k, n in c.items() if k[1] not in DEPTH}) for c in (only_a, only_b))
    if not only_a and not only_b:
        print(f"MOVE-ONLY: {sum(a.values())} top-level statements of {args.before} equal those of {args.after} "
              f"(imports and module docstrings aside, module names in strings rewritten), but for "
              f"{len(depth)} that name a file's depth: " + "; ".join(f"{n} ({DEPTH[n]})" for n in depth))
        return 0
    for tag, side in (("only before", only_a), ("only after", only_b)):
        for (top, name, _), n in sorted(side.items()):
            print(f"{tag}: {top}: {name}")
    print(f"DIFFERENT: {sum(only_a.values())} statements only before, {sum(only_b.values())} only after")
    return 1


if __name__ == "__main__":
    sys.exit(main())
