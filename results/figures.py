"""Figures from a map: per-level heatmaps of the percentage of reachable orientations per point (seed Fig 7.20)."""

from __future__ import annotations

import os

import numpy as np

from binpick_core.reachability.map import group_mask, table_columns


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def level_grid(m, planner, objective, region, iz, value="reachable"):
    """(rows=ix, cols=iy) grid of 100·mean(value) over the orientations of each point; NaN where no point."""
    c = table_columns(m, ("planner", "objective", "region", "ix", "iy", "iz", value))
    sel = group_mask(c, planner, objective, region) & (c["iz"] == iz)
    ix, iy, v = c["ix"][sel], c["iy"][sel], c[value][sel].astype(float)
    grid = np.full((c["ix"].max() + 1, c["iy"].max() + 1), np.nan)
    s = np.zeros_like(grid)
    n = np.zeros_like(grid)
    np.add.at(s, (ix, iy), v)
    np.add.at(n, (ix, iy), 1)
    grid[n > 0] = 100 * s[n > 0] / n[n > 0]
    return grid


def axis_coords(m, sel, index_col, coord_col, n):
    """Mean base-frame coordinate of each grid index (NaN where the index has no point)."""
    idx, val = m[index_col].to_numpy(zero_copy_only=False)[sel], m[coord_col].to_numpy(zero_copy_only=False)[sel]
    out = np.full(n, np.nan)
    for k in range(n):
        if np.any(idx == k):
            out[k] = val[idx == k].mean()
    return out


def draw_heatmap(ax, grid, title, annotate=True, row_coords=None, col_coords=None):
    """Fig 7.20 style; with coordinates, ticks show base-frame x (rows) and y (columns) in metres."""
    im = ax.imshow(grid, cmap="RdYlGn", vmin=0, vmax=100, origin="upper")
    if annotate:
        fs = max(4, min(9, int(60 / max(grid.shape))))
        for (i, j), v in np.ndenumerate(grid):
            if np.isfinite(v):
                ax.text(j, i, f"{v:.2g}" if v < 10 else f"{v:.0f}", ha="center", va="center", fontsize=fs)
    ax.set_title(title, fontsize=9)
    if row_coords is not None and col_coords is not None:
        ax.set_xticks(range(len(col_coords)), [f"{c:.2f}" for c in col_coords], rotation=90, fontsize=7)
        ax.set_yticks(range(len(row_coords)), [f"{c:.2f}" for c in row_coords], fontsize=7)
        ax.set_xlabel("y [m]")
        ax.set_ylabel("x [m]")
    else:
        ax.set_xlabel("iy")
        ax.set_ylabel("ix")
    return im


def level_heatmaps(m, out_dir: str, value: str = "reachable") -> list[str]:
    """One PNG per (planner, objective, region, z level), plus one sheet with all levels per triple."""
    plt = _plt()
    os.makedirs(out_dir, exist_ok=True)
    cols = table_columns(m, ("planner", "objective", "region", "iz", "z"))
    paths = []
    for key in sorted(set(zip(cols["planner"], cols["objective"], cols["region"]))):
        sel = group_mask(cols, *key)
        levels = sorted(set(cols["iz"][sel]), reverse=True)
        grids = []
        for iz in levels:
            z = float(np.mean(cols["z"][sel & (cols["iz"] == iz)]))
            g = level_grid(m, *key, iz, value)
            grids.append((z, g))
            x_ticks = axis_coords(m, sel, "ix", "x", g.shape[0])
            y_ticks = axis_coords(m, sel, "iy", "y", g.shape[1])
            fig, ax = plt.subplots(figsize=(max(4, 0.45 * g.shape[1] + 1.5), max(3, 0.45 * g.shape[0] + 1.2)))
            im = draw_heatmap(ax, g, f"{key[0]} / {key[1]} / {key[2]}: z = {z:+.3f} m, % reachable orientations",
                              row_coords=x_ticks, col_coords=y_ticks)
            fig.colorbar(im, ax=ax, shrink=0.8)
            p = os.path.join(out_dir, f"heatmap_{key[0]}_{key[1]}_{key[2]}_iz{iz:02d}.png")
            fig.tight_layout()
            fig.savefig(p, dpi=110)
            plt.close(fig)
            paths.append(p)
        if len(grids) > 1:
            ncol = 2
            nrow = (len(grids) + 1) // 2
            g0 = grids[0][1]
            fig, axes = plt.subplots(nrow, ncol, figsize=(ncol * (0.4 * g0.shape[1] + 1), nrow * (0.4 * g0.shape[0] + 0.8)))
            for ax in np.ravel(axes)[len(grids):]:
                ax.axis("off")
            for ax, (z, g) in zip(np.ravel(axes), grids):
                draw_heatmap(ax, g, f"z = {z:+.2f}")
            fig.suptitle(f"Path reachability map: {key[0]} / {key[1]} / {key[2]}")
            fig.tight_layout()
            p = os.path.join(out_dir, f"levels_{key[0]}_{key[1]}_{key[2]}.png")
            fig.savefig(p, dpi=100)
            plt.close(fig)
            paths.append(p)
    return paths
