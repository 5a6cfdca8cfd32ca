"""The levels of a path-reachability map (seed §7.4, Table 7.2): per level (grid index ``iz``) the mean
reachability of its rows, the best level, and the level map: per-point reachability [%] on one level, bilinearly
interpolated (what the bin placement scores).

**Best level.** The level whose map rows have the highest mean reachability — the thesis's "highest average"
(Table 7.2, the *Total* column of the merged map). Ties go to the higher level.

Tables are pyarrow tables or plain column dicts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import BinpickError
from .map import group_mask, table_columns

ROUND = 6  # decimals for grouping grid coordinates [m]


# ---- levels of a map table ---------------------------------------------------------------------------------------------
def _reachable(c: dict) -> np.ndarray:
    if "reachable" in c:
        return np.asarray(c["reachable"], bool)
    if "success_count" in c:
        return np.asarray(c["success_count"]) > 0
    raise BinpickError("map: needs a 'reachable' (or 'success_count') column")


def _select(table, planner=None, objective=None, region=None) -> tuple[dict, np.ndarray]:
    names = ["planner", "objective", "region", "ix", "iy", "iz", "box", "x", "y", "z", "orientation_id",
             "reachable", "success_count", "ik_exists", "ik_collision_free"]
    c = table_columns(table, names)
    sel = group_mask(c, planner, objective, region)
    if not sel.any():
        raise BinpickError(f"map: no rows for planner={planner!r}, objective={objective!r}, region={region!r}")
    return c, sel


def level_averages(table, planner=None, objective=None, region=None, value: str = "reachable") -> list[dict]:
    """Per level (iz): mean z and 100·mean(value) over the level's rows, highest level first."""
    c, sel = _select(table, planner, objective, region)
    v = _reachable(c) if value == "reachable" else np.asarray(c[value], bool)
    iz = np.asarray(c["iz"]) if "iz" in c else np.zeros(len(v), int)
    out = []
    for k in sorted(set(iz[sel].tolist())):
        s = sel & (iz == k)
        out.append({"iz": int(k), "z": float(np.mean(np.asarray(c["z"], float)[s])), "points": int(s.sum()),
                    "mean": float(100.0 * v[s].mean())})
    return sorted(out, key=lambda r: -r["z"])


def best_level(table, planner=None, objective=None, region=None) -> dict:
    """The thesis's rule (§7.4, Table 7.2): the level with the highest average reachability; ties → higher z."""
    return highest_level(level_averages(table, planner, objective, region))


def highest_level(levels: list[dict]) -> dict:
    """Of :func:`level_averages`' rows, the one with the highest mean; ties → higher z."""
    return max(levels, key=lambda r: (round(r["mean"], 9), r["z"]))


# ---- the level map --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LevelMap:
    """A regular grid of per-point reachability [%] on one level: ``values[i, j]`` at ``(xs[i], ys[j])``,
    NaN where the grid has no mapped point."""
    xs: np.ndarray
    ys: np.ndarray
    values: np.ndarray
    z: float = 0.0
    iz: int | None = None

    @staticmethod
    def from_points(x, y, value, z: float = 0.0, iz: int | None = None) -> "LevelMap":
        """Rows (x, y, value): value is a bool (one orientation) or a %; averaged per (x, y) point; bools → %."""
        x, y = np.round(np.asarray(x, float), ROUND), np.round(np.asarray(y, float), ROUND)
        v = np.asarray(value)
        v = 100.0 * v.astype(float) if v.dtype == bool else v.astype(float)
        xs, xi = np.unique(x, return_inverse=True)
        ys, yi = np.unique(y, return_inverse=True)
        s = np.zeros((len(xs), len(ys)))
        n = np.zeros_like(s)
        np.add.at(s, (xi.ravel(), yi.ravel()), v)
        np.add.at(n, (xi.ravel(), yi.ravel()), 1)
        vals = np.full_like(s, np.nan)
        vals[n > 0] = s[n > 0] / n[n > 0]
        return LevelMap(xs, ys, vals, float(z), iz)

    @staticmethod
    def from_map(table, planner=None, objective=None, region=None, iz=None, value: str = "reachable") -> "LevelMap":
        """One level of a map table (``iz=None``: the best level by :func:`best_level`)."""
        if iz is None:
            iz = best_level(table, planner, objective, region)["iz"]
        c, sel = _select(table, planner, objective, region)
        sel = sel & (np.asarray(c["iz"]) == iz)
        if not sel.any():
            raise BinpickError(f"map: no rows at level iz={iz}")
        v = _reachable(c) if value == "reachable" else np.asarray(c[value], bool)
        return LevelMap.from_points(np.asarray(c["x"])[sel], np.asarray(c["y"])[sel], v[sel],
                                    float(np.mean(np.asarray(c["z"], float)[sel])), int(iz))

    @property
    def mean(self) -> float:
        """Mean over the mapped points [%]."""
        return float(np.nanmean(self.values))

    def _axis(self, grid, p):
        """Lower index and weight of the upper neighbour per coordinate; NaN weight outside the axis."""
        if len(grid) == 1:
            ok = np.abs(p - grid[0]) <= 1e-9
            return np.zeros(p.shape, int), np.where(ok, 0.0, np.nan)
        tol = 1e-9
        i = np.clip(np.searchsorted(grid, p, side="right") - 1, 0, len(grid) - 2)
        w = (p - grid[i]) / (grid[i + 1] - grid[i])
        w = np.where((p < grid[0] - tol) | (p > grid[-1] + tol), np.nan, np.clip(w, 0.0, 1.0))
        return i, w

    def interpolate(self, px, py) -> np.ndarray:
        """Bilinear interpolation; NaN outside the grid or where a neighbour with non-zero weight is unmapped."""
        px, py = np.asarray(px, float), np.asarray(py, float)
        i, wx = self._axis(self.xs, px)
        j, wy = self._axis(self.ys, py)
        V = self.values
        i1 = np.minimum(i + 1, len(self.xs) - 1)
        j1 = np.minimum(j + 1, len(self.ys) - 1)
        out = np.zeros(px.shape)
        bad = ~(np.isfinite(wx) & np.isfinite(wy))
        wx0, wy0 = np.nan_to_num(wx), np.nan_to_num(wy)
        for ii, jj, w in ((i, j, (1 - wx0) * (1 - wy0)), (i1, j, wx0 * (1 - wy0)),
                          (i, j1, (1 - wx0) * wy0), (i1, j1, wx0 * wy0)):
            v = V[ii, jj]
            used = w > 1e-12
            bad |= used & ~np.isfinite(v)
            out += np.where(used, np.nan_to_num(v) * w, 0.0)
        return np.where(bad, np.nan, out)

    def extent(self):
        return float(self.xs[0]), float(self.xs[-1]), float(self.ys[0]), float(self.ys[-1])
