"""One self-contained HTML report of a sweep: every thesis figure and table its data supports.

    python -m results.report <sweep root> [--out report.html] [--ik-seed-study auto|on|off] [--ik-path PLANNER]
                                          [--redraw]

Reads ``config.json``, ``run.json``, ``map.parquet`` and the shards of ``<sweep root>``, writes the PNGs to
``<out dir>/report_assets/`` and embeds them (base64) in ONE page (default ``<sweep root>/report.html``), then
prints its path. Sections the data cannot support are listed as skipped with the reason (e.g. Table 7.2 needs
a boxes region with 2 boxes, Fig 7.13 ≥ 2 repetitions); a section that fails is listed as failed with the
error, and the rest of the report is still written. ``build_report(root, out=None)`` is the same for callers
(the sweep driver); ``report_assets/report.json`` lists the sections made, skipped and failed. Figures and
tables drawn for the same map, config and code are reused (results/report_cache.py; ``--redraw``: draw all).
"""

from __future__ import annotations

import argparse
import base64
import html
import json
import os
import sys
import time
import traceback
from dataclasses import dataclass, field

import numpy as np

from binpick_core import BinpickError, checked_number
from binpick_core.files import write_text_atomic
from binpick_core.log import warn
from binpick_core.reachability.map import table_metadata
from binpick_core.planning.planner import check_planner
from results import thesis as th
from results import thesis_ch7 as ch7
from results import thesis_ch8 as ch8
from results.cli import run_checked
from results.report_cache import ReportCache, report_key
from results.view import report_link


def _md_table(md: str) -> str:
    """A markdown pipe table as HTML (the format our tables produce)."""
    lines = [l.strip() for l in md.strip().splitlines() if l.strip()]
    if not lines:
        return ""
    rows = [[c.strip() for c in l.strip("|").split("|")] for l in lines if not set(l) <= set("|-: ")]

    def cell(c, tag):
        c = html.escape(c)
        if c.startswith("**") and c.endswith("**"):
            c = f"<b>{c[2:-2]}</b>"
        return f"<{tag}>{c}</{tag}>"

    out = ["<table>", "<tr>" + "".join(cell(c, "th") for c in rows[0]) + "</tr>"]
    out += ["<tr>" + "".join(cell(c, "td") for c in r) + "</tr>" for r in rows[1:]]
    return "\n".join(out + ["</table>"])


def _img(path: str) -> str:
    with open(path, "rb") as f:
        b64 = base64.b64encode(f.read()).decode()
    return f'<img src="data:image/png;base64,{b64}" alt="{html.escape(os.path.basename(path))}">'


def _pre(text: str) -> str:
    return f"<pre>{html.escape(text)}</pre>"


CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,sans-serif;max-width:1250px;margin:1.5em auto;padding:0 1em;color:#222}
h1{font-size:1.5em} h2{font-size:1.2em;border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.8em}
h3{font-size:1.02em;margin-bottom:.3em} img{max-width:100%;border:1px solid #eee}
table{border-collapse:collapse;font-size:.85em;margin:.5em 0} td,th{border:1px solid #ccc;padding:.2em .5em;text-align:right}
th{background:#f3f3f3} td:first-child,th:first-child{text-align:left}
pre{background:#f7f7f7;padding:.6em;overflow-x:auto;font-size:.8em} .cap{color:#555;font-size:.9em}
.skip{color:#777} .fail{color:#b00}
"""


class _Report:
    def __init__(self, cache=None):
        self.cache = cache  # results.report_cache.ReportCache: what run() made for this map before
        self.parts: list[str] = []
        self.toc: list[tuple[str, str]] = []
        self.skipped: list[tuple[str, str]] = []
        self.failed: list[tuple[str, str]] = []
        self.made: list[str] = []

    def h2(self, title):
        anchor = f"s{len(self.toc)}"
        self.toc.append((anchor, title))
        self.parts.append(f'<h2 id="{anchor}">{html.escape(title)}</h2>')

    def add(self, s):
        self.parts.append(s)

    def artifact(self, a: th.Artifact, heading=None):
        self.made.append(a.title)
        self.parts.append(f"<h3>{html.escape(heading or a.title)}</h3>")
        if a.caption:
            self.parts.append(f'<p class="cap">{html.escape(a.caption)}</p>')
        if a.path:
            self.parts.append(_img(a.path))
        if a.markdown:
            self.parts.append(_md_table(a.markdown))

    def skip(self, title, reason):
        self.skipped.append((title, reason))
        self.parts.append(f'<p class="skip"><b>{html.escape(title)}</b>: skipped — {html.escape(reason)}</p>')

    def run(self, title, fn, heading=None):
        """Call fn() -> Artifact | None (or take what it made for this map from the cache); a failure is reported,
        not raised."""
        kept = self.cache.get(title) if self.cache else None
        if kept:
            a, parts = kept
            self.parts += parts
        else:
            a = self._call(title, fn)
        if a is not None:
            self.artifact(a, heading)
        return a

    def _call(self, title, fn):
        start, before = len(self.parts), self.cache.files() if self.cache else {}
        try:
            a = fn()
        except Exception as e:  # noqa: BLE001 - the report must still be written
            msg = f"{type(e).__name__}: {e}"
            self.failed.append((title, msg))
            self.parts.append(f'<p class="fail"><b>{html.escape(title)}</b>: failed — {html.escape(msg)}</p>')
            warn(f"report: {title} failed ({msg.splitlines()[0][:200] if msg else type(e).__name__}); the report "
                 f"shows it as failed" + (f"\n{traceback.format_exc()}" if os.environ.get("BINPICK_DEBUG") else ""))
            return None
        if self.cache:
            self.cache.put(title, a, self.parts[start:], before)
        return a


def _region_kind(record, region) -> tuple:
    """(type, number of boxes) of a recorded region ((None, 0): not recorded)."""
    r = record.regions.get(region) if record is not None else None
    return (None, 0) if r is None else (r.type, len(getattr(r, "boxes", ())))


@dataclass
class Sweep:
    """What the report's sections read: the sweep's files, loaded once, and what earlier sections found."""
    root: str
    assets: str
    record: object  # tasks.spec.SweepRecord, None for a hand-built folder without config.json
    run: dict
    m: object  # the map table
    attempts: object
    meta: dict
    options: dict
    best: dict = field(default_factory=dict)  # region -> (planner, objective, region) of the best pair (§8.1)

    @staticmethod
    def load(root: str, assets: str, options: dict) -> "Sweep":
        import pyarrow.parquet as pq

        from results.reduce import load_attempts
        from tasks.spec import SweepRecord
        run_path = os.path.join(root, "run.json")
        record = SweepRecord.read(root)  # config.json, else the map's metadata
        run = json.load(open(run_path)) if os.path.isfile(run_path) else {}
        m = pq.read_table(os.path.join(root, "map.parquet"))
        meta = table_metadata(m)
        partial = options.get("allow_partial")  # default: a map reduced with reduce.allow_partial reports so too
        partial = meta.get("partial") == "true" if partial is None else partial
        return Sweep(root, assets, record, run, m, load_attempts(root, allow_partial=partial), meta, options)

    @property
    def sw(self):
        """The grid section (``tasks.settings.SweepSection``), None without a record."""
        return self.record.settings.sweep if self.record is not None else None

    def weights(self) -> dict | None:
        """The reducer's weights as recorded (None without a record: the map's)."""
        from binpick_core.typed import to_dict
        return to_dict(self.record.settings.weights) if self.record is not None else None

    def regions(self) -> list:
        """The sweep's regions (without a record: the map's)."""
        return list(self.sw.regions) if self.sw is not None else th.regions(self.m)

    @property
    def reps(self) -> list:
        return sorted(set(self.attempts["rep"].to_pylist()))

    def asset(self, name: str) -> str:
        return os.path.join(self.assets, name)


class Section:
    """One part of the report: ``applies`` says whether it appears at all, ``render`` writes it (and lists as
    skipped what the data cannot support)."""
    title = ""

    def applies(self, s: Sweep) -> bool:
        return True

    def render(self, s: Sweep, R: _Report) -> None:
        raise NotImplementedError


def _budget(record) -> str:
    """The budget label of a recorded sweep."""
    from binpick_core.planning.planner import budget_label
    if record is None:
        return "unknown (no config.json)"
    return budget_label(record.settings.planning, record.settings.sweep.planners)


class SweepFacts(Section):
    title = "Sweep"

    def render(self, s, R):
        sw, run = s.sw, s.run
        facts = [("sweep id", s.meta.get("sweep_id", os.path.basename(s.root.rstrip("/")))),
                 ("root", os.path.abspath(s.root)), ("planners", ", ".join(sw.planners if sw else ())),
                 ("objectives", ", ".join(sw.objectives if sw else ())), ("regions", ", ".join(s.regions())),
                 ("repetitions", str(len(s.reps))), ("planning budget", _budget(s.record)),
                 ("attempts", str(s.attempts.num_rows)), ("map rows", str(s.m.num_rows)),
                 ("complete", f"NO: PARTIAL map, {s.meta.get('missing_chunks')} of {s.meta.get('chunks')} chunks "
                  f"missing" if s.meta.get("partial") == "true" else "yes")]
        if run:
            runs = run.get("invocations") or [run]
            facts += [("wall time [s]", f"{run.get('wall_time_s', float('nan')):.1f}" +
                       (f" (last invocation); {run.get('total_wall_time_s', float('nan')):.1f} over all {len(runs)}"
                        if len(runs) > 1 else "")),
                      ("chunks computed / reused", f"{run.get('computed_chunks')} / {run.get('reused_chunks')}"),
                      ("nodes", ", ".join(run.get("nodes") or []) or "–")]
        R.add(_md_table("| item | value |\n|---|---|\n" + "\n".join(f"| {k} | {v} |" for k, v in facts)))


class Summary(Section):
    title = "Summary"

    def render(self, s, R):
        from results.reduce import summarize
        R.add(_pre(summarize(s.m)))


def _path_regions(m) -> list:
    return [r for r in th.regions(m) if th.groups(m, r)]


class PlannersAndObjectives(Section):
    """Ch. 8.1: the best pair per region, Fig 8.1, 8.2, 8.4 and 8.8."""
    title = "Planners and objectives (ch. 8.1)"

    def render(self, s, R):
        m, A = s.m, s.asset
        regions = _path_regions(m)
        if not regions:
            R.skip("Best planner, Fig 8.1, 8.2, 8.4, 8.8", "the sweep has only the IK pseudo-planner (no paths)")
        for reg in regions:
            b = R.run(f"Best planner ({reg})", lambda: th.best_planner(m, reg),
                      f"Best planner and objective, region {reg}")
            if b:
                s.best[reg] = (b.data["planner"], b.data["objective"], reg)
        if regions:
            R.run("Fig 8.1", lambda: ch8.reachability_bars(m, A("fig8_1_reachability.png")))
        for reg in regions:
            if not any(st["reachable"] for st in th.planner_stats(m, reg)):
                R.skip(f"Fig 8.2 / 8.4 / 8.8 ({reg})", "no reachable test grasp, so no path metrics")
                continue
            R.run(f"Fig 8.2 ({reg})", lambda: ch8.metric_boxplots(m, A(f"fig8_2_boxplots_{reg}.png"), reg),
                  f"Fig 8.2: box plots, region {reg}")
            R.run(f"Fig 8.4 ({reg})", lambda: ch8.exec_vs_length(s.attempts, A(f"fig8_4_exec_vs_length_{reg}.png"), reg),
                  f"Fig 8.4: execution time vs path length, region {reg}")
            if reg in s.best:
                g = s.best[reg]
                R.run(f"Fig 8.8 ({reg})", lambda: ch8.histograms(m, A(f"fig8_8_histograms_{reg}.png"), *g),
                      f"Fig 8.8: histograms, {' / '.join(g)}")


class ReachabilityMaps(Section):
    """Ch. 7.3–7.5: Fig 7.20, 7.21, 7.13/7.14, 7.26, Tables 7.2 and 7.3 on each region's best pair."""
    title = "Path-reachability maps (ch. 7.3–7.5)"

    def render(self, s, R):
        m, A, attempts = s.m, s.asset, s.attempts
        for reg in th.regions(m):
            g = s.best.get(reg)
            ik_only = [k for k in th.groups(m, reg, include_ik=True) if k[0] == th.IK]
            if g is None and ik_only:
                g = ik_only[0]
            if g is None:
                continue
            label = " / ".join(g)
            R.run(f"Fig 7.20 ({reg})", lambda: ch7.combined_levels(m, os.path.join(s.assets, f"levels_{reg}"), *g),
                  f"Fig 7.20: path reachability map, {label}")
            if g[0] != th.IK:
                R.run(f"Fig 7.21 ({reg})", lambda: ch7.ik_vs_path(m, A(f"fig7_21_ik_vs_path_{reg}.png"), *g),
                      f"Fig 7.21: path map vs IK map, region {reg}")
            if len(s.reps) >= 2:
                R.run(f"Fig 7.13/7.14 ({reg})",
                      lambda: ch7.nondeterminism(attempts, A(f"fig7_13_nondeterminism_{reg}.png"), *g),
                      f"Fig 7.13 / 7.14: non-determinism, {label}")
                R.run(f"Fig 7.26 ({reg})", lambda: ch7.saturation(attempts, A(f"fig7_26_saturation_{reg}.png"), *g,
                                                                  weights=s.weights()),
                      f"Fig 7.26: 1 vs {len(s.reps)} repetitions, {label}")
            else:
                R.skip(f"Fig 7.13/7.14, Fig 7.26 ({reg})", "need ≥ 2 repetitions; the sweep has 1")
            kind, nbox = _region_kind(s.record, reg)
            if kind == "boxes" and nbox == 2:
                R.run(f"Table 7.2 ({reg})", lambda: ch7.level_table(m, attempts, *g))
            else:
                R.skip(f"Table 7.2 ({reg})", f"needs a boxes region with 2 boxes (voxels); {reg} is "
                                             f"{kind}{f' with {nbox} box(es)' if kind == 'boxes' else ''}")
            R.run(f"Table 7.3 ({reg})", lambda: ch7.orientation_table(m, attempts, *g),
                  f"Table 7.3 / B.1: approach directions, {label}")


class BinPlacement(Section):
    """§7.4 and Eq 8.1–8.3: where the bin should stand, on a boxes region's best pair."""
    title = "Bin placement (§7.4, Eq 8.1–8.3)"

    def render(self, s, R):
        for reg in th.regions(s.m):
            kind, _ = _region_kind(s.record, reg)
            if kind != "boxes":
                R.skip(f"Placement ({reg})", "needs a boxes region that maps more than the bin (a bin region maps "
                                             "only the bin's own area)")
                continue
            g = s.best.get(reg)
            if g is None:
                R.skip(f"Placement ({reg})", "no path-planner map for the region")
                continue
            try:
                a = ch7.placement_study(s.m, s.asset(f"placement_{reg}.png"), *g)
            except BinpickError as e:
                R.skip(f"Placement ({reg})", str(e))
                continue
            except Exception as e:  # noqa: BLE001 - the report must still be written
                R.failed.append((f"Placement ({reg})", f"{type(e).__name__}: {e}"))
                R.add(f'<p class="fail">Placement ({html.escape(reg)}) failed: {html.escape(str(e))}</p>')
                continue
            R.artifact(a, f"Bin placement on {' / '.join(g)}")
            self._details(a.data, R)

    @staticmethod
    def _details(d: dict, R: _Report) -> None:
        R.add("<p>Region config (<code>regions.&lt;name&gt;</code>) and <code>cell.bin</code> override:</p>")
        R.add(_pre(json.dumps({"region": d["region_config"], "cell.bin": d["cell_bin"]}, indent=1)))
        R.add("<p>Command-line overrides:</p>" + _pre(" ".join(d["overrides"])))
        T = np.asarray(d["transform"]["T"])
        R.add(f"<p>Transform current → new bin (Eq 8.2: T = T1·T2, α = {d['transform']['alpha_deg']:.2f}°, "
              f"corner residual {d['transform']['corner_residual']:.2e} m):</p>"
              + _pre(np.array2string(T, precision=4, suppress_small=True)))
        R.add(_md_table("| level z [m] | average [%] |\n|---|---|\n" +
                        "\n".join(f"| {r['z']:+.3f} | {r['mean']:.2f} |" for r in d["levels"])))


class IKSeedStudy(Section):
    """Table 7.1, on the first region when it is small enough (or on every k-th grasp when asked)."""
    title = "IK seed study (Table 7.1)"

    def render(self, s, R):
        mode, max_grasps = s.options["ik_seed_study"], s.options["ik_max_grasps"]
        names = s.regions()
        if s.record is None or not names:
            R.skip("Table 7.1", "no config.json in the sweep root")
            return
        n = s.record.spec.n_grasps(names[0])
        if mode == "off":
            R.skip("Table 7.1", "disabled (--ik-seed-study off)")
        elif mode == "auto" and (n is None or n > max_grasps):
            R.skip("Table 7.1", f"region {names[0]} has {n} test grasps > {max_grasps}; pass --ik-seed-study on "
                                f"(uses every k-th grasp)")
        else:
            from results.ik_seed_study import ik_seed_study_for_sweep
            R.run("Table 7.1", lambda: ik_seed_study_for_sweep(s.record, names[0], max_grasps=max_grasps,
                                                               planner=s.options["ik_path_planner"],
                                                               time_limit=s.sw.time_limit))


class CellPicture(Section):
    title = "Cell"

    def render(self, s, R):
        if s.record is None:
            R.skip("3-D viewer, cell picture", "the sweep records no cell (no config.json): nothing to draw")
            return
        R.run("3-D viewer", lambda: R.add(report_link(s.root, s.asset("viewer.html"))))  # static meshcat page, offline
        if not s.options["cell_picture"]:
            R.skip("Cell picture", "disabled")
            return

        def cell_fig():
            from results.cell_figure import render_cell
            from tasks.shipment import recorded_cell
            cell = recorded_cell(s.root, s.record.cell)
            p = render_cell(cell, q=cell.scan(s.record.settings.scan), out=s.asset("cell.png"), dpi=80,
                            regions=s.record.regions)
            return th.Artifact(title="The cell at its scan configuration", path=p,
                               caption=f"{cell.spec.name}, cell hash {cell.hash}, drawn from the collision model.")
        R.run("Cell picture", cell_fig)


class Configuration(Section):
    title = "Configuration"

    def render(self, s, R):
        R.add(_pre(json.dumps(s.record.to_json() if s.record is not None else {}, indent=1, sort_keys=True,
                              default=str)))


class PackageVersions(Section):
    title = "Package versions"

    def render(self, s, R):
        try:
            vers = json.loads(s.meta.get("versions", "{}"))
        except ValueError:
            vers = {}
        R.add(_md_table("| package | version |\n|---|---|\n" +
                        "\n".join(f"| {k} | {v} |" for k, v in sorted(vers.items())))
              if vers else "<p>(not recorded in the map)</p>")


class RunLog(Section):
    title = "run.json"

    def applies(self, s):
        return bool(s.run)

    def render(self, s, R):
        R.add(_pre(json.dumps(s.run, indent=1)))


SECTIONS = (SweepFacts(), Summary(), PlannersAndObjectives(), ReachabilityMaps(), BinPlacement(), IKSeedStudy(),
            CellPicture(), Configuration(), PackageVersions(), RunLog())


def _skipped_and_failed(R: _Report) -> None:
    if R.skipped or R.failed:
        R.h2("Skipped and failed sections")
        R.add(_md_table("| section | status | reason |\n|---|---|---|\n" +
                        "\n".join(f"| {t} | skipped | {r.replace('|', '/')} |" for t, r in R.skipped) +
                        ("\n" if R.skipped and R.failed else "") +
                        "\n".join(f"| {t} | failed | {r.replace('|', '/')} |" for t, r in R.failed)))


def build_report(root, out: str | None = None, ik_seed_study: str = "auto", ik_max_grasps: int = 3000,
                 ik_path_planner: str | None = None, cell_picture: bool = True, allow_partial: bool | None = None,
                 reuse: bool = True) -> str:
    """Write the HTML report of the sweep in ``root``; returns its path. ``ik_seed_study``: ``on``, ``off`` or
    ``auto`` (on when the first region has ≤ ``ik_max_grasps`` test grasps; otherwise every k-th grasp is used
    when ``on``). ``ik_path_planner`` adds the IK + Path row of Table 7.1 (plans, slower). ``reuse``: take the
    figures and tables drawn for this very map, config and code before (results/report_cache.py)."""
    t0 = time.time()
    root = os.fspath(root)
    out = os.path.abspath(out or os.path.join(root, "report.html"))
    assets = os.path.join(os.path.dirname(out), "report_assets")
    os.makedirs(assets, exist_ok=True)
    options = {"ik_seed_study": ik_seed_study, "ik_max_grasps": ik_max_grasps, "ik_path_planner": ik_path_planner,
               "cell_picture": cell_picture, "allow_partial": allow_partial}
    s = Sweep.load(root, assets, options)
    R = _Report(ReportCache(assets, report_key(root, options)) if reuse else None)
    for section in SECTIONS:
        if section.applies(s):
            R.h2(section.title)
            section.render(s, R)
    _skipped_and_failed(R)
    title = f"binpick sweep {s.meta.get('sweep_id', '')}"
    toc = "<ul>" + "".join(f'<li><a href="#{a}">{html.escape(t)}</a></li>' for a, t in R.toc) + "</ul>"
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{CSS}</style></head><body><h1>{html.escape(title)}</h1>"
            f"<p class='cap'>Report generated {time.strftime('%Y-%m-%d %H:%M:%S')} in {time.time() - t0:.1f} s "
            f"from {html.escape(os.path.abspath(root))}. Figure and table numbers refer to the seed thesis "
            f"(Gravdahl 2019, ch. 7–8).</p>{toc}{''.join(R.parts)}</body></html>")
    write_text_atomic(out, page)
    # what the page holds, for machines and tests
    write_text_atomic(os.path.join(assets, "report.json"),
                      json.dumps({"path": out, "made": R.made, "skipped": R.skipped, "failed": R.failed}, indent=1))
    return out


def main(argv=None) -> int:
    from results.reduce import local_sweep
    ap = argparse.ArgumentParser(prog="python -m results.report", description=__doc__.splitlines()[0])
    ap.add_argument("root", help="sweep folder (<output_root>/<sweep id>)")
    ap.add_argument("--out", default=None, help="HTML file (default <root>/report.html)")
    ap.add_argument("--ik-seed-study", choices=("auto", "on", "off"), default="auto")
    ap.add_argument("--ik-max-grasps", type=int, default=3000)
    ap.add_argument("--ik-path", default=None, metavar="PLANNER", help="add the IK + Path row of Table 7.1")
    ap.add_argument("--no-cell", action="store_true", help="leave out the cell picture")
    ap.add_argument("--allow-partial", action="store_true", help="report a sweep with missing shards anyway")
    ap.add_argument("--redraw", action="store_true", help="draw every figure again (default: reuse those drawn "
                                                          "for this map, config and code)")
    a = ap.parse_args(argv)

    def run(a):
        a.root = local_sweep(a.root)  # an s3:// sweep: its local copy
        if not os.path.isfile(os.path.join(a.root, "map.parquet")):
            raise BinpickError(f"root: {a.root} has no map.parquet; give a sweep folder (<output_root>/<sweep id>)")
        checked_number(a.ik_max_grasps, "--ik-max-grasps", integer=True, minimum=1)
        if a.ik_path is not None:
            try:
                check_planner(a.ik_path)
            except BinpickError as e:
                raise BinpickError(f"--ik-path: {str(e).split(': ', 1)[1]}") from None
        return build_report(a.root, a.out, a.ik_seed_study, a.ik_max_grasps, a.ik_path, not a.no_cell,
                            a.allow_partial or None, reuse=not a.redraw)

    path, code = run_checked(run, a)
    if path:
        print(path)
    return code


if __name__ == "__main__":
    sys.exit(main())
