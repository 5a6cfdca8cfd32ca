"""Chapter 7's maps and tables: where the robot reaches, how repetitions saturate, where the bin should stand
(see ``results.thesis``).

=====================  ==========================================================================================
``nondeterminism``      Fig 7.13/7.14: successes per repetition — histogram and box plot with mean and median
``saturation``          Fig 7.26: reachability after the first repetition vs after all, heatmaps with averages
``level_table``         Table 7.2: per level, % reachable in the left voxel (box 1), right voxel (box 0), total
``ik_vs_path``          Fig 7.21: the path-reachability map next to the IK map of the same level
``combined_levels``     Fig 7.20: per-level heatmaps of the merged map (``results.figures.level_heatmaps``)
``orientation_table``   Table 7.3 / B.1: % reachable per orientation (per voxel and total) on the best level
``placement_study``     §7.4: automated bin placement on the best level (``binpick_core.reachability.placement``) + its figure
=====================  ==========================================================================================
"""

from __future__ import annotations

import math
import os

import numpy as np

from binpick_core.geometry import bin_transform
from binpick_core.reachability.map import group_mask, recorded_cell_spec, recorded_regions, table_columns, table_config
from results.figures import _plt, draw_heatmap, level_grid
from results.place import hydra_overrides
from results.thesis import IK, Artifact, _boxplot, _default_group, _save, groups

# ---- Fig 7.13 / 7.14 -------------------------------------------------------------------------------------
def successes_per_rep(attempts, planner, objective, region) -> tuple[np.ndarray, np.ndarray]:
    """(reps, number of successful attempts in each repetition) of one group."""
    c = table_columns(attempts, ["planner", "objective", "region", "rep", "outcome"])
    s = group_mask(c, planner, objective, region)
    reps = np.unique(c["rep"][s])
    ok = c["outcome"] == "success"
    return reps, np.array([int((s & ok & (c["rep"] == k)).sum()) for k in reps])


def nondeterminism(attempts, out: str, planner=None, objective=None, region=None, m=None) -> Artifact:
    """Fig 7.13 (histogram of the number of paths found per repetition) and Fig 7.14 (its box plot with mean and
    median marked) for one group; needs ≥ 2 repetitions. Default group: the one with most repetitions (ties: the
    best planner of ``m`` if given, else the first)."""
    plt = _plt()
    if planner is None or objective is None or region is None:
        cands = groups(attempts, region)
        nrep = {g: len(successes_per_rep(attempts, *g)[0]) for g in cands}
        pref = _default_group(m, region) if m is not None else None
        g = max(cands, key=lambda k: (nrep[k], k == pref))
        planner, objective, region = planner or g[0], objective or g[1], region or g[2]
    reps, counts = successes_per_rep(attempts, planner, objective, region)
    if len(reps) < 2:
        raise ValueError(f"nondeterminism: needs >= 2 repetitions, {planner}/{objective}/{region} has {len(reps)}")
    c = table_columns(attempts, ["planner", "objective", "region", "rep"])
    per_rep = int((group_mask(c, planner, objective, region) & (c["rep"] == reps[0])).sum())
    mean, median = float(counts.mean()), float(np.median(counts))
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [2, 1]})
    lo, hi = counts.min(), counts.max()
    a1.hist(counts, bins=np.arange(lo - 0.5, hi + 1.5, max(1, int(math.ceil((hi - lo + 1) / 40)))),
            color="tab:blue", edgecolor="white")
    from matplotlib.ticker import MaxNLocator
    if hi - lo < 6:  # (nearly) identical repetitions: show the bar as a bar, not as the whole axis
        a1.set_xlim(lo - 5, hi + 5)
    a1.xaxis.set_major_locator(MaxNLocator(integer=True))
    a1.yaxis.set_major_locator(MaxNLocator(integer=True))
    a1.set_xlabel(f"paths found in one repetition (of {per_rep} test grasps)")
    a1.set_ylabel("occurrences")
    a1.set_title(f"Fig 7.13: {len(reps)} repetitions", fontsize=10)
    _boxplot(a2, [counts], [planner], sym="r+", medianprops={"color": "red"})
    a2.plot([1], [mean], marker="D", color="green", label=f"mean {mean:.1f}")
    a2.plot([], [], color="red", label=f"median {median:.1f}")
    a2.legend(fontsize=8)
    a2.set_ylabel("paths found")
    a2.set_title("Fig 7.14", fontsize=10)
    fig.suptitle(f"Non-deterministic planning: {planner} / {objective} / {region}", fontsize=11)
    fig.tight_layout()
    _save(fig, out)
    return Artifact(title="Fig 7.13 / 7.14: non-determinism of the planner", path=out,
                    caption=f"Successes per repetition over the same {per_rep} test grasps: mean {mean:.1f}, "
                            f"median {median:.1f}, min {lo}, max {hi}.",
                    data={"counts": counts.tolist(), "reps": reps.tolist(), "mean": mean, "median": median,
                          "std": float(counts.std()), "attempts_per_rep": per_rep,
                          "group": (planner, objective, region)})


# ---- Fig 7.26 --------------------------------------------------------------------------------------------
def saturation(attempts, out: str, planner=None, objective=None, region=None, first: int = 1, iz=None,
               weights=None, m=None) -> Artifact:
    """Fig 7.26: the map after the first ``first`` repetition(s) (OR over reps < first) next to the map after all
    repetitions, as heatmaps of one level (default: the best level of the full map), with the region's average
    path reachability of each (overlapping boxes merged by the reducer)."""
    import pyarrow.compute as pc

    from binpick_core.reachability.placement import best_level
    from binpick_core.reachability.reduce import build_map
    plt = _plt()
    if planner is None or objective is None or region is None:
        p, o, r = _default_group(m, region) if m is not None else groups(attempts, region)[0]
        planner, objective, region = planner or p, objective or o, region or r
    a = attempts.filter(pc.and_(pc.and_(pc.equal(attempts["planner"], planner),
                                        pc.equal(attempts["objective"], objective)),
                                pc.equal(attempts["region"], region)))
    nrep = len(set(a["rep"].to_pylist()))
    if nrep <= first:
        raise ValueError(f"saturation: needs more than {first} repetition(s), the group has {nrep}")
    w = weights or {}
    m1 = build_map(a.filter(pc.less(a["rep"], first)), w)
    mn = build_map(a, w)
    if iz is None:
        iz = best_level(mn, planner, objective, region)["iz"]
    avg1 = float(100 * np.mean(m1["reachable"].to_numpy(zero_copy_only=False)))
    avgn = float(100 * np.mean(mn["reachable"].to_numpy(zero_copy_only=False)))
    g1, gn = level_grid(m1, planner, objective, region, iz), level_grid(mn, planner, objective, region, iz)
    fig, axes = plt.subplots(1, 2, figsize=(2 * max(3.5, 0.42 * g1.shape[1] + 1.5), max(3.2, 0.42 * g1.shape[0] + 1.4)))
    draw_heatmap(axes[0], g1, f"{first} repetition{'s' if first > 1 else ''}: average {avg1:.2f} %")
    im = draw_heatmap(axes[1], gn, f"{nrep} repetitions: average {avgn:.2f} %")
    fig.colorbar(im, ax=list(axes), shrink=0.8)
    fig.suptitle(f"Saturation over repetitions, {planner} / {objective} / {region}, level iz={iz} (Fig 7.26)",
                 fontsize=10)
    _save(fig, out)
    return Artifact(title="Fig 7.26: one repetition vs all repetitions", path=out,
                    caption=f"Average path reachability {avg1:.2f} % after {first} repetition(s), {avgn:.2f} % after "
                            f"{nrep} (OR over repetitions).",
                    data={"avg_first": avg1, "avg_all": avgn, "first": first, "repetitions": nrep, "iz": int(iz),
                          "level_first": float(np.nanmean(g1)), "level_all": float(np.nanmean(gn)),
                          "group": (planner, objective, region)})


# ---- Table 7.2 -------------------------------------------------------------------------------------------
def level_table(m, attempts, planner=None, objective=None, region=None) -> Artifact:
    """Table 7.2: per level, average path reachability of the left voxel (box 1) and the right voxel (box 0),
    each over all its own test grasps (a face shared by both boxes counts in both: unmerged saturated attempts),
    and of the total merged map (shared grasps once — so the total is not the mean of left and right)."""
    import pyarrow.compute as pc

    from binpick_core.reachability.reduce import saturate
    if planner is None or objective is None or region is None:
        p, o, r = _default_group(m, region)
        planner, objective, region = planner or p, objective or o, region or r
    c = table_columns(m)
    s = group_mask(c, planner, objective, region)
    recorded = recorded_regions(table_config(m)).get(region)
    boxes_cfg = getattr(recorded, "boxes", None)  # (a boxes region's boxes; None: not recorded)
    a = attempts.filter(pc.and_(pc.and_(pc.equal(attempts["planner"], planner),
                                        pc.equal(attempts["objective"], objective)),
                                pc.equal(attempts["region"], region)))
    sat = table_columns(saturate(a), ["box", "iz", "z", "success_count"])
    boxes = sorted(set(sat["box"].tolist()))
    if len(boxes) != 2 or (boxes_cfg is not None and len(boxes_cfg) != 2):
        raise ValueError(f"level_table: needs a boxes region with 2 boxes, {region} has {len(boxes)}")
    rows = []
    for iz in sorted(set(c["iz"][s].tolist())):
        t = s & (c["iz"] == iz)
        row = {"iz": int(iz), "z": float(np.mean(c["z"][t].astype(float)))}
        for name, b in (("left", 1), ("right", 0)):
            u = (sat["box"] == b) & (sat["iz"] == iz)
            row[f"{name}_pct"] = float(100 * (sat["success_count"][u] > 0).mean()) if u.any() else float("nan")
        row["total_pct"] = float(100 * c["reachable"][t].astype(bool).mean())
        row["grasps"] = int(t.sum())
        rows.append(row)
    rows.sort(key=lambda r: -r["z"])
    lines = ["| level z [m] | left (box 1) [%] | right (box 0) [%] | total [%] |", "|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['z']:+.3f} | {r['left_pct']:.2f} | {r['right_pct']:.2f} | {r['total_pct']:.2f} |")
    return Artifact(title="Table 7.2: average path reachability per level, left/right voxel and total",
                    caption=f"{planner} / {objective} / {region}. Total over the merged map (the shared face once).",
                    rows=rows, markdown="\n".join(lines), data={"group": (planner, objective, region)})


# ---- Fig 7.21 --------------------------------------------------------------------------------------------
def ik_vs_path(m, out: str, planner=None, objective=None, region=None, iz=None) -> Artifact:
    """Fig 7.21: the path-reachability map (a) next to the IK map (b) of one level (default: the best level). The
    IK map of the thesis ignores collisions: ``ik_exists`` (a branch inside the joint limits). When the sweep ran
    the ``IK`` pseudo-planner, its collision-free IK map is drawn as a third panel."""
    from binpick_core.reachability.placement import best_level
    plt = _plt()
    if planner is None or objective is None or region is None:
        p, o, r = _default_group(m, region)
        planner, objective, region = planner or p, objective or o, region or r
    if iz is None:
        iz = best_level(m, planner, objective, region)["iz"]
    c = table_columns(m, ["planner", "objective", "region", "iz", "z"])
    zlev = float(np.mean(c["z"][group_mask(c, planner, objective, region) & (c["iz"] == iz)].astype(float)))
    panels = [(f"(a) path reachability\n{planner} / {objective}", level_grid(m, planner, objective, region, iz))]
    panels.append(("(b) IK map\njoint limits, no collision check", level_grid(m, planner, objective, region, iz,
                                                                           "ik_exists")))
    ik_groups = [g for g in groups(m, region, include_ik=True) if g[0] == IK]
    if ik_groups:
        g = next((k for k in ik_groups if k[1] == objective), ik_groups[0])
        panels.append((f"(c) collision-free IK\n(planner {IK})", level_grid(m, IK, g[1], region, iz)))
    sh = panels[0][1].shape
    fig, axes = plt.subplots(1, len(panels), figsize=(len(panels) * max(4.2, 0.42 * sh[1] + 1.6),
                                                      max(3.6, 0.42 * sh[0] + 1.8)))
    avgs = {}
    for ax, (title, g) in zip(np.ravel(axes), panels):
        avgs[title] = float(np.nanmean(g))
        im = draw_heatmap(ax, g, f"{title}\naverage {avgs[title]:.1f} %")
    fig.colorbar(im, ax=list(np.ravel(axes)), shrink=0.8)
    fig.suptitle(f"Path reachability map vs IK map, region {region}, z = {zlev:+.3f} m (Fig 7.21)", fontsize=10)
    _save(fig, out)
    keys = list(avgs)
    return Artifact(title="Fig 7.21: path reachability map vs IK map", path=out,
                    caption="The path map is the more conservative estimate of the accessible workspace.",
                    data={"averages": avgs, "path_avg": avgs[keys[0]], "ik_avg": avgs[keys[1]],
                          "ik_free_avg": avgs[keys[2]] if len(keys) > 2 else None, "iz": int(iz), "z": zlev,
                          "group": (planner, objective, region)})


# ---- Fig 7.20 --------------------------------------------------------------------------------------------
def combined_levels(m, out_dir: str, planner=None, objective=None, region=None) -> Artifact:
    """Fig 7.20: per-level heatmaps of the merged map of one group (the sheet with all levels when > 1)."""
    import pyarrow.compute as pc

    from results.figures import level_heatmaps
    if planner is None or objective is None or region is None:
        p, o, r = _default_group(m, region)
        planner, objective, region = planner or p, objective or o, region or r
    sub = m.filter(pc.and_(pc.and_(pc.equal(m["planner"], planner), pc.equal(m["objective"], objective)),
                           pc.equal(m["region"], region)))
    paths = level_heatmaps(sub, out_dir)
    sheet = [p for p in paths if os.path.basename(p).startswith("levels_")]
    return Artifact(title="Fig 7.20: path reachability map, all levels", path=(sheet or paths)[0], paths=paths,
                    caption=f"{planner} / {objective} / {region}: % reachable orientations per point and level "
                            "(overlapping boxes merged, the best of coinciding test grasps kept).",
                    data={"group": (planner, objective, region), "levels": len(paths) - len(sheet)})


# ---- Table 7.3 / B.1 -------------------------------------------------------------------------------------
def orientation_table(m, attempts=None, planner=None, objective=None, region=None, iz="best") -> Artifact:
    """Table 7.3 / B.1 on the best level: per orientation, % path reachable per voxel (box) and in total."""
    import pyarrow.compute as pc

    from binpick_core.reachability import placement
    from binpick_core.reachability.reduce import saturate
    if planner is None or objective is None or region is None:
        p, o, r = _default_group(m, region)
        planner, objective, region = planner or p, objective or o, region or r
    per_box = None
    if attempts is not None:
        a = attempts.filter(pc.and_(pc.and_(pc.equal(attempts["planner"], planner),
                                            pc.equal(attempts["objective"], objective)),
                                    pc.equal(attempts["region"], region)))
        per_box = saturate(a)
    level = placement.best_level(m, planner, objective, region) if iz == "best" else None
    rows, md = placement.orientation_table(m, planner, objective, region, iz=iz, per_box_table=per_box)
    where = f"level z = {level['z']:+.3f} m" if level else ("all levels" if iz is None else f"level iz={iz}")
    return Artifact(title="Table 7.3 / B.1: path reachability per approach direction", rows=rows, markdown=md,
                    caption=f"{planner} / {objective} / {region}, {where}: % of the points where the orientation is "
                            "path reachable; 'comes' = the side the gripper approaches from.",
                    data={"group": (planner, objective, region), "level": level})


# ---- §7.4 placement --------------------------------------------------------------------------------------
def placement_study(m, out: str, planner=None, objective=None, region=None, current_bin=None, **kw) -> Artifact:
    """§7.4: the best level (highest average, Table 7.2 total), the automated bin placement on it
    (``binpick_core.reachability.placement.place_bin``; rule in its doc) and the Eq 8.1–8.3 transform from the current bin
    (``current_bin``: a BinSpec/dict; default the map config's cell bin). Figure: the level map in base
    coordinates with the current and the new bin, the base and the keep-away circle."""
    from matplotlib.patches import Circle, Polygon

    from binpick_core.reachability import placement
    from binpick_core.cell.build import BinSpec
    plt = _plt()
    if planner is None or objective is None or region is None:
        p, o, r = _default_group(m, region)
        planner, objective, region = planner or p, objective or o, region or r
    if current_bin is None:
        cell = recorded_cell_spec(table_config(m))
        current_bin = cell.bin if cell is not None else BinSpec()  # (no record: the thesis bin)
    pl, levels = placement.place_from_map(m, planner, objective, region, **kw)
    tr = bin_transform(current_bin, pl)
    lm = placement.LevelMap.from_map(m, planner, objective, region, pl.level_iz)
    fig, ax = plt.subplots(figsize=(7, 6))
    # the field the score uses: bilinear interpolation over the mapped area, with the map's points on top
    x0, x1, y0, y1 = lm.extent()
    fx = np.linspace(x0, x1, 241) if x1 > x0 else np.array([x0])
    fy = np.linspace(y0, y1, 241) if y1 > y0 else np.array([y0])
    FX, FY = np.meshgrid(fx, fy, indexing="ij")
    field_ = lm.interpolate(FX, FY)
    im = ax.imshow(field_.T, origin="lower", extent=(x0, x1, y0, y1), cmap="RdYlGn", vmin=0, vmax=100,
                   interpolation="nearest", aspect="equal")
    GX, GY = np.meshgrid(lm.xs, lm.ys, indexing="ij")
    ok = np.isfinite(lm.values)
    ax.scatter(GX[ok], GY[ok], s=10, c="black", zorder=3)
    if ok.sum() <= 400:
        for x, y, v in zip(GX[ok], GY[ok], lm.values[ok]):
            ax.annotate(f"{v:.0f}", (x, y), textcoords="offset points", xytext=(3, 3), fontsize=6)
    fig.colorbar(im, ax=ax, label="% reachable orientations (interpolated)")
    cur = current_bin.corners()
    ax.add_patch(Polygon(cur[:, :2], closed=True, fill=False, ec="black", ls="--", lw=1.5, label="current bin"))
    ax.add_patch(Polygon(pl.corners()[:, :2], closed=True, fill=False, ec="blue", lw=2.2,
                         label=f"new bin ({pl.score:.1f} %)"))
    ax.add_patch(Circle((0, 0), pl.params["min_base_distance"], fill=False, ec="grey", ls=":",
                        label=f"keep-away {pl.params['min_base_distance']:.2f} m"))
    ax.plot([0], [0], "k^", ms=8, label="robot base")
    r0 = pl.params["min_base_distance"]
    allx = np.r_[x0, x1, -r0, r0, cur[:, 0]]
    ally = np.r_[y0, y1, -r0, r0, cur[:, 1]]
    ax.set_xlim(allx.min() - 0.05, allx.max() + 0.05)
    ax.set_ylim(ally.min() - 0.05, ally.max() + 0.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (base frame)")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.12), ncol=4, frameon=False)
    ax.set_title(f"Bin placement on level z = {pl.level_z:+.3f} m, {planner}/{objective}/{region}", fontsize=10)
    fig.tight_layout()
    _save(fig, out)
    rows = [{"quantity": "level z [m] (best average)", "value": f"{pl.level_z:+.3f}"},
            {"quantity": "bin centre (inner bottom) [m]", "value": ", ".join(f"{v:.3f}" for v in pl.center)},
            {"quantity": "bin yaw [deg]", "value": f"{math.degrees(pl.yaw):.1f}"},
            {"quantity": "covered path reachability [%]", "value": f"{pl.score:.2f}"},
            {"quantity": "nearest bin point to base axis [m]", "value": f"{pl.base_distance:.3f}"},
            {"quantity": "Eq 8.1 alpha [deg]", "value": f"{tr['alpha_deg']:.2f}"},
            {"quantity": "Eq 8.2 p [m]", "value": ", ".join(f"{v:.3f}" for v in tr["p"])}]
    md = "| quantity | value |\n|---|---|\n" + "\n".join(f"| {r['quantity']} | {r['value']} |" for r in rows)
    return Artifact(title="§7.4: bin placement from the map", path=out, rows=rows, markdown=md,
                    caption=f"Rule: {pl.rule}.",
                    data={"placement": pl.to_dict(), "region_config": pl.region(), "cell_bin": pl.cell_bin(),
                          "overrides": hydra_overrides(pl), "levels": levels, "transform": {
                              k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in tr.items()},
                          "group": (planner, objective, region)})
