"""Re-rank a detector's grasps with a path-reachability map (seed §8.2, Algorithm 7; the §9.2 extension).

Detector input (seed §8.2.1): per bin quadrant, an ordered list of pairs ``(d, v)``: a point ``d`` and a vector
``v``. **Convention:** ``v`` is the *outward surface normal* at ``d`` (it points away from the part, towards the
gripper); the TCP frame's z axis is ``−v``: the approach *into* the part, as in the test grasps.

Frame completion (§8.2.1, the thesis fixed the tool x axis): ``z = −v/|v|``; ``x`` = the reference axis
``x_ref`` (default base +x: the tool x of the test grasps' "straight down" orientation) projected on the plane
normal to ``z`` and normalised; if ``x_ref`` is within 0.06° of ``±z`` (projection shorter than 1e-3), base
+y is projected instead; ``y = z × x``. Deterministic, continuous away from that cone.

Bin transform (Eq 8.1–8.3): grasps detected in an old bin placement are moved into the mapped (new) one by
``T_new = T1 · T2 · T_old · T_tp^ee``: T2 = Rz(α) about the *base* z axis with α the signed angle between the
bins' short-side vectors (Eq 8.1), T1 = translation by p = (a corner of the new bin) − Rz(α)·(the same corner of
the old one), the same for every corner (one implementation: :func:`binpick_core.geometry.bin_transform`, shared
with placement); ``T_tp^ee`` (post-multiplied: it acts on the grasp's own frame) maps an end-effector pose to the
tool point; the identity when grasps are already TCP frames.

Cost (Eq 8.9 and the §9.2 proposal, normalised as the issue states):

    J' = χ·φ1/φ1_max + ψ·φ2/π + α·φ3 + β·φ4 + δ·φ5        (+inf when the matched test grasp is unreachable)

with φ3, φ4, φ5 the map's log-min-max normalised path length, planning time and execution time of the matched
test grasp. χ = ψ = 0 (the default) gives Eq 8.9 and the thesis's sequential match exactly.

Trust: a grasp is *untrusted* when its point lies outside the mapped region, φ1 > ``tolerance`` or φ2 >
``angle_tolerance`` (default ``auto``: the map's orientation spacing, the largest angle between a test orientation
and its nearest neighbour at the same point — a grasp farther from every test orientation than that is not
vouched for; None: off); its map values are reported but flagged. ``untrusted``: ``demote`` (default: after every
trusted grasp of finite cost, before the unreachable ones; the grasps outside the mapped region after every grasp
inside it), ``keep`` (ordered by cost like any other: with χ = ψ = 0 this is Algorithm 7 verbatim) or ``drop``
(left out of the ranking). Ties in cost keep the detector's order (a stable sort); unreachable grasps come last,
in detector order.

Goal check (``goal_check``, default ``auto``: on when the map carries its cell): each grasp's *own* pose is
checked as the planner would — every IK branch inside the joint limits, each collision-checked at the goal
(:class:`GoalCheck`). A grasp whose pose has no collision-free branch is unreachable whatever its matched test
grasp says (``goal`` = ``no_ik`` / ``goal_in_collision``). With the goal check, ``reachable`` is the goal
check's verdict: held-out poses whose goal is free were found reachable by planning (docs/certification.md), and
the map supplies the path cost J' of the matched test grasp (``map_reachable``); a free goal whose matched test
grasp is unreachable has no map cost and is ranked after those with one.

Quadrants (bin frame: origin at the inner-bottom centre, x along the short side, y along the long side):
N = y ≥ 0, S = y < 0, E = x ≥ 0, W = x < 0; ``NE NW SE SW``.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field, replace

import numpy as np

from . import BinpickError, checked_number, geometry
from .files import write_atomic
from .goal_check import GOAL_OK, GOAL_UNCHECKED, GoalCheck  # noqa: F401  (GoalCheck: imported from here in docs)
from .map import ReachabilityMap, quat_angle

QUADRANTS = ("NW", "NE", "SW", "SE")
_X_REF = (1.0, 0.0, 0.0)
_FALLBACK = (0.0, 1.0, 0.0)


# ---- geometry helpers ---------------------------------------------------------------------------------------
def complete_frames(d, v, x_ref=_X_REF) -> np.ndarray:
    """(n, 4, 4) TCP frames from points d (n, 3) and outward normals v (n, 3): z = −v/|v|, x from ``x_ref``
    (see the module doc). Inputs must already be validated (finite, non-zero v)."""
    d = np.asarray(d, float).reshape(-1, 3)
    z = -np.asarray(v, float).reshape(-1, 3)
    z = z / np.linalg.norm(z, axis=1, keepdims=True)
    xr = np.asarray(x_ref, float)
    xr = xr / np.linalg.norm(xr)
    x = xr - (z @ xr)[:, None] * z
    nx = np.linalg.norm(x, axis=1)
    bad = nx < 1e-3
    if bad.any():
        fb = np.asarray(_FALLBACK) if abs(xr @ np.asarray(_FALLBACK)) < 0.9 else np.array([0.0, 0.0, 1.0])
        x[bad] = fb - (z[bad] @ fb)[:, None] * z[bad]
        nx[bad] = np.linalg.norm(x[bad], axis=1)
    x /= nx[:, None]
    y = np.cross(z, x)
    T = np.zeros((len(d), 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3], T[:, 3, 3] = x, y, z, d, 1.0
    return T


def bin_transform(old, new, tol: float = 1e-3) -> np.ndarray:
    """T = T1·T2 of Eq 8.2 (4×4, :func:`binpick_core.geometry.bin_transform`) moving grasps from the ``old`` bin
    placement into the ``new`` one; placements that are not the same bin moved in the plane (corners more than
    ``tol`` apart after it) are refused."""
    return geometry.bin_transform(old, new, tol)["T"]


def transform_grasps(T_grasps, old, new, T_tp_ee=None) -> np.ndarray:
    """Eq 8.3: T1·T2·T_grasp·T_tp^ee for every grasp (n, 4, 4)."""
    return geometry.transform_grasp(bin_transform(old, new), np.asarray(T_grasps, float).reshape(-1, 4, 4), T_tp_ee)


def quadrant_of(points, bin_spec) -> np.ndarray:
    """Quadrant labels (module doc) of base-frame points for a bin."""
    p = np.asarray(points, float).reshape(-1, 3)
    inv = np.linalg.inv(bin_spec.pose)
    local = p @ inv[:3, :3].T + inv[:3, 3]
    ns = np.where(local[:, 1] >= 0, "N", "S")
    ew = np.where(local[:, 0] >= 0, "E", "W")
    return np.char.add(ns, ew).astype(object)


# ---- grasp input ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Grasps:
    """A detector's grasps: ``d`` (n, 3) points and ``v`` (n, 3) outward normals in the base frame, the quadrant
    of each (or None) and its detector rank (1 = best, within its quadrant). ``labels`` name the rows in errors.
    Build with :meth:`from_arrays` (validates) or :func:`read_grasps`."""
    d: np.ndarray
    v: np.ndarray
    quadrant: np.ndarray | None
    rank: np.ndarray
    labels: tuple = ()
    extra: dict = field(default_factory=dict)  # more per-row columns (passed through to the output)

    def __len__(self) -> int:
        return len(self.d)

    @staticmethod
    def from_arrays(d, v, quadrant=None, rank=None, labels=None, extra=None) -> "Grasps":
        n_hint = len(d) if hasattr(d, "__len__") else 0
        labels = tuple(labels) if labels is not None else tuple(f"row {i + 1}" for i in range(n_hint))
        d = _rows3(d, "d (grasp point)", labels)
        v = _rows3(v, "v (approach vector)", labels)
        n = len(d)
        if len(v) != n:
            raise BinpickError(f"grasps: d has {n} rows but v has {len(v)}; give one v per d")
        if len(labels) != n:
            labels = tuple(f"row {i + 1}" for i in range(n))
        for i in range(n):
            if not np.all(np.isfinite(d[i])):
                raise BinpickError(f"grasps {labels[i]}: d (grasp point) must be 3 finite numbers, got {d[i].tolist()}")
            if not np.all(np.isfinite(v[i])):
                raise BinpickError(f"grasps {labels[i]}: v (approach vector) must be 3 finite numbers, got {v[i].tolist()}")
            if np.linalg.norm(v[i]) < 1e-9:
                raise BinpickError(f"grasps {labels[i]}: v (approach vector) has zero length, got {v[i].tolist()}")
        q = None
        if quadrant is not None:
            q = np.empty(n, object)
            quadrant = list(quadrant)
            if len(quadrant) != n:
                raise BinpickError(f"grasps: {len(quadrant)} quadrant labels for {n} grasps")
            for i, s in enumerate(quadrant):
                lab = str(s).strip().upper() if s is not None else ""
                if lab not in QUADRANTS:
                    raise BinpickError(f"grasps {labels[i]}: quadrant {s!r} is not one of {list(QUADRANTS)}")
                q[i] = lab
        if rank is None:
            r = _file_order_ranks(q, n)
        else:
            rank = list(rank)
            if len(rank) != n:
                raise BinpickError(f"grasps: {len(rank)} ranks for {n} grasps")
            r = np.empty(n, np.int64)
            seen = {}
            for i, x in enumerate(rank):
                try:
                    fx = float(x)
                except (TypeError, ValueError):
                    fx = float("nan")
                if not math.isfinite(fx) or fx != int(fx) or fx < 1:
                    raise BinpickError(f"grasps {labels[i]}: rank must be an integer ≥ 1, got {x!r}")
                r[i] = int(fx)
                k = (q[i] if q is not None else None, r[i])
                if k in seen:
                    raise BinpickError(f"grasps {labels[i]}: rank {r[i]} repeats {seen[k]}"
                                       + (f" in quadrant {q[i]}" if q is not None else ""))
                seen[k] = labels[i]
        extra = {k: np.asarray(val) for k, val in (extra or {}).items()}
        return Grasps(d=d, v=v, quadrant=q, rank=r, labels=labels, extra=extra)

    def poses(self, x_ref=_X_REF) -> np.ndarray:
        """(n, 4, 4) TCP frames (z = −v)."""
        return complete_frames(self.d, self.v, x_ref)

    def with_quadrants(self, bin_spec) -> "Grasps":
        """Fill in missing quadrants from the points (in ``bin_spec``'s frame)."""
        if self.quadrant is not None:
            return self
        q = quadrant_of(self.d, bin_spec)
        rank = np.empty(len(self), np.int64)  # the same order, renumbered 1.. within each quadrant
        for lab in QUADRANTS:
            sel = np.flatnonzero(q == lab)
            rank[sel[np.lexsort((sel, self.rank[sel]))]] = np.arange(1, len(sel) + 1)
        return replace(self, quadrant=q, rank=rank)

    def transformed(self, old, new) -> "Grasps":
        """The same grasps moved from the ``old`` bin placement into the ``new`` one (Eq 8.1–8.3)."""
        T = bin_transform(old, new)
        return replace(self, d=self.d @ T[:3, :3].T + T[:3, 3], v=self.v @ T[:3, :3].T)

    def subset(self, idx) -> "Grasps":
        idx = np.asarray(idx, np.int64)
        return Grasps(self.d[idx], self.v[idx], None if self.quadrant is None else self.quadrant[idx],
                      self.rank[idx], tuple(self.labels[i] for i in idx) if self.labels else (),
                      {k: v[idx] for k, v in self.extra.items()})


def _rows3(a, what, labels) -> np.ndarray:
    try:
        arr = np.asarray(a, dtype=float)
    except (TypeError, ValueError):
        for i, r in enumerate(a):
            try:
                x = np.asarray(r, dtype=float)
                if x.shape != (3,):
                    raise ValueError
            except (TypeError, ValueError):
                lab = labels[i] if i < len(labels) else f"row {i + 1}"
                raise BinpickError(f"grasps {lab}: {what} must be 3 numbers, got {r!r}") from None
        raise BinpickError(f"grasps: {what} must be an (n, 3) array of numbers") from None
    if arr.ndim == 1 and arr.size == 0:
        return arr.reshape(0, 3)
    if arr.ndim == 2 and arr.shape[1] != 3 and len(arr):
        raise BinpickError(f"grasps {labels[0] if labels else 'row 1'}: {what} must be 3 numbers, got "
                           f"{arr[0].tolist()} (array shape {arr.shape}, expected (n, 3))")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise BinpickError(f"grasps: {what} must have shape (n, 3), got {arr.shape}")
    return arr


def _file_order_ranks(q, n) -> np.ndarray:
    r = np.empty(n, np.int64)
    count = {}
    for i in range(n):
        k = q[i] if q is not None else None
        count[k] = count.get(k, 0) + 1
        r[i] = count[k]
    return r


_D_COLS = ("dx", "dy", "dz")
_V_COLS = ("vx", "vy", "vz")


def read_grasps(path) -> Grasps:
    """Read a grasp file, CSV or Parquet, one grasp per row. Columns: ``dx dy dz`` (point, m, base frame) and
    ``vx vy vz`` (outward normal) — or, in Parquet, list columns ``d`` and ``v`` of 3 numbers; optional
    ``quadrant`` (NE NW SE SW; computed from d when absent) and ``rank`` (detector rank, 1 = best within its
    quadrant; file order when absent). Other columns are passed through. Errors name the row (and CSV line)."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise BinpickError(f"grasps: file {path!r} does not exist")
    ext = os.path.splitext(path)[1].lower()
    if ext == ".csv":
        cols, labels = _read_csv(path)
    elif ext in (".parquet", ".pq"):
        cols, labels = _read_parquet(path)
    else:
        raise BinpickError(f"grasps: {path!r}: unknown file type {ext!r}; give a .csv or .parquet file")
    name = os.path.basename(path)
    labels = [f"{name} {lab}" for lab in labels]
    n = len(labels)
    if "d" in cols and "v" in cols:
        d, v = cols.pop("d"), cols.pop("v")
    else:
        missing = [c for c in _D_COLS + _V_COLS if c not in cols]
        if missing:
            raise BinpickError(f"grasps: {name}: missing column(s) {missing}; a grasp file needs dx dy dz vx vy vz "
                               "(and optionally quadrant, rank)")
        d = _numeric_rows([cols.pop(c) for c in _D_COLS], "d (grasp point)", labels)
        v = _numeric_rows([cols.pop(c) for c in _V_COLS], "v (approach vector)", labels)
    quadrant = cols.pop("quadrant", None)
    if quadrant is not None and all(q in (None, "") for q in quadrant):
        quadrant = None
    rank = cols.pop("rank", None)
    if n == 0:
        raise BinpickError(f"grasps: {name} holds no grasp rows")
    return Grasps.from_arrays(d, v, quadrant, rank, labels, extra={k: np.asarray(c, object) for k, c in cols.items()})


def _numeric_rows(columns, what, labels) -> np.ndarray:
    n = len(labels)
    out = np.empty((n, 3))
    for j, col in enumerate(columns):
        for i, x in enumerate(col):
            try:
                out[i, j] = float(x) if x is not None and x != "" else float("nan")
            except (TypeError, ValueError):
                raise BinpickError(f"grasps {labels[i]}: {what} must be 3 numbers, got {x!r} in column "
                                   f"{'xyz'[j]}") from None
    return out


def _read_csv(path):
    with open(path, newline="") as f:
        rd = csv.reader(f)
        try:
            header = [h.strip().lower() for h in next(rd)]
        except StopIteration:
            raise BinpickError(f"grasps: {os.path.basename(path)} is empty; it needs a header row") from None
        if len(set(header)) != len(header):
            raise BinpickError(f"grasps: {os.path.basename(path)}: repeated column names in the header {header}")
        cols = {h: [] for h in header}
        labels = []
        for row in rd:
            if not row or all(not c.strip() for c in row):
                continue
            line = rd.line_num
            if len(row) != len(header):
                raise BinpickError(f"grasps {os.path.basename(path)} row {len(labels) + 1} (line {line}): has "
                                   f"{len(row)} fields, the header has {len(header)}")
            for h, c in zip(header, row):
                cols[h].append(c.strip())
            labels.append(f"row {len(labels) + 1} (line {line})")
    return cols, labels


def _read_parquet(path):
    import pyarrow.parquet as pq
    try:
        t = pq.read_table(path)
    except Exception as e:
        raise BinpickError(f"grasps: cannot read {os.path.basename(path)} as Parquet: {e}") from None
    cols = {c.lower(): t[c].to_pylist() for c in t.column_names}
    labels = [f"row {i + 1}" for i in range(t.num_rows)]
    for k in ("d", "v"):
        if k in cols:
            vals = cols[k]
            for i, x in enumerate(vals):
                if x is None or not hasattr(x, "__len__") or len(x) != 3:
                    raise BinpickError(f"grasps {os.path.basename(path)} {labels[i]}: {k} must be a list of 3 "
                                       f"numbers, got {x!r}")
            cols[k] = [[float("nan") if y is None else y for y in x] for x in vals]
    return cols, labels


# ---- ranking ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RankSettings:
    """Weights and trust rules. ``alpha``/``beta``/``delta`` None → the map's weights (1 when absent)."""
    chi: float = 0.0
    psi: float = 0.0
    alpha: float | None = None
    beta: float | None = None
    delta: float | None = None
    tolerance: float = 0.05  # m: φ1 beyond this → untrusted
    angle_tolerance: float | str | None = "auto"  # rad: φ2 beyond this → untrusted (auto: the map's spacing)
    goal_check: str = "auto"  # on | off | auto (on when the map carries its cell config)
    phi1_max: float | None = None  # m: φ1 normaliser of J'; None → tolerance
    match: str = "auto"  # auto (joint iff χ or ψ > 0) | sequential | joint
    untrusted: str = "demote"  # demote | keep | drop
    candidates: int = 16  # test points considered by the joint match
    x_ref: tuple = _X_REF  # frame completion reference axis

    def __post_init__(self):
        for f in ("chi", "psi", "alpha", "beta", "delta"):  # the project's one rule for numbers (no booleans)
            if getattr(self, f) is not None:
                checked_number(getattr(self, f), f"ranking.{f}", minimum=0)
        t = self.tolerance
        if isinstance(t, bool) or not (isinstance(t, (int, float)) and t > 0):  # inf allowed: trust every match
            raise BinpickError(f"ranking.tolerance: must be > 0 m (inf: trust every match), got {t!r}")
        if self.angle_tolerance not in (None, "auto"):
            checked_number(self.angle_tolerance, "ranking.angle_tolerance", above=0)
        if self.goal_check not in ("auto", "on", "off"):
            raise BinpickError(f"ranking.goal_check: {self.goal_check!r} is not one of auto, on, off")
        if self.phi1_max is not None:
            checked_number(self.phi1_max, "ranking.phi1_max", above=0)
        if self.phi1_max is None and not math.isfinite(self.tolerance) and self.chi > 0:
            raise BinpickError("ranking.phi1_max: with an infinite tolerance and χ > 0, give phi1_max")
        if self.match not in ("auto", "sequential", "joint"):
            raise BinpickError(f"ranking.match: {self.match!r} is not one of auto, sequential, joint")
        if self.untrusted not in ("demote", "keep", "drop"):
            raise BinpickError(f"ranking.untrusted: {self.untrusted!r} is not one of demote, keep, drop")
        checked_number(self.candidates, "ranking.candidates", integer=True, minimum=1)
        xr = np.asarray(self.x_ref, float)
        if xr.shape != (3,) or not np.all(np.isfinite(xr)) or np.linalg.norm(xr) < 1e-9:
            raise BinpickError(f"ranking.x_ref: must be a non-zero 3-vector, got {self.x_ref!r}")

    @property
    def mode(self) -> str:
        if self.match != "auto":
            return self.match
        return "joint" if (self.chi > 0 or self.psi > 0) else "sequential"

    @property
    def phi1_norm(self) -> float:
        return float(self.phi1_max if self.phi1_max is not None else self.tolerance)


@dataclass(frozen=True)
class Scores:
    """Per input grasp (input order): the match and its cost parts."""
    grasp_id: np.ndarray  # matched test grasp
    row: np.ndarray
    phi1: np.ndarray
    phi2: np.ndarray
    phi3: np.ndarray
    phi4: np.ndarray
    phi5: np.ndarray
    reachable: np.ndarray  # predicted: the goal check's verdict when on, else the matched test grasp's
    cost: np.ndarray  # J' (+inf when unreachable or the matched test grasp has no path cost)
    match_cost: np.ndarray  # χ·φ1/φ1_max + ψ·φ2/π
    outside_region: np.ndarray
    beyond_tolerance: np.ndarray  # φ1 > tolerance (or φ2 > angle_tolerance)
    map_reachable: np.ndarray  # the matched test grasp's reachability (OR over repetitions)
    goal: np.ndarray  # the goal check of the grasp's own pose: ok | no_ik | goal_in_collision | unchecked

    @property
    def trusted(self) -> np.ndarray:
        return ~(self.outside_region | self.beyond_tolerance)


COLUMNS = ("quadrant", "new_rank", "detector_rank", "cost", "reachable", "map_reachable", "goal", "trusted",
           "outside_region",
           "beyond_tolerance", "matched_grasp_id", "phi1", "phi2", "phi3", "phi4", "phi5", "match_cost",
           "dx", "dy", "dz", "vx", "vy", "vz")


@dataclass(frozen=True)
class Ranking:
    """The re-ranked list. ``order`` indexes the input grasps (new order: by quadrant, then new rank); the
    per-grasp arrays below are in that new order. Dropped grasps (``untrusted='drop'``) are in ``dropped``."""
    order: np.ndarray
    new_rank: np.ndarray  # 1 = try first, within its quadrant
    grasps: Grasps  # in the new order
    scores: Scores  # in the new order
    dropped: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def __len__(self) -> int:
        return len(self.order)

    def columns(self) -> dict:
        s, g = self.scores, self.grasps
        n = len(self.order)
        out = {"quadrant": (g.quadrant if g.quadrant is not None else np.full(n, "", object)),
               "new_rank": self.new_rank, "detector_rank": g.rank, "cost": s.cost, "reachable": s.reachable,
               "map_reachable": s.map_reachable, "goal": s.goal,
               "trusted": s.trusted, "outside_region": s.outside_region, "beyond_tolerance": s.beyond_tolerance,
               "matched_grasp_id": s.grasp_id, "phi1": s.phi1, "phi2": s.phi2, "phi3": s.phi3, "phi4": s.phi4,
               "phi5": s.phi5, "match_cost": s.match_cost,
               "dx": g.d[:, 0], "dy": g.d[:, 1], "dz": g.d[:, 2], "vx": g.v[:, 0], "vy": g.v[:, 1], "vz": g.v[:, 2]}
        for k, v in g.extra.items():
            if k not in out:
                out[k] = v
        return out

    def to_table(self):
        import pyarrow as pa
        cols = self.columns()
        arrays = {}
        for k, v in cols.items():
            v = np.asarray(v)
            arrays[k] = pa.array(v.tolist() if v.dtype == object else v)
        return pa.table(arrays)

    def quadrant(self, q: str) -> "Ranking":
        """The re-ranked list of one quadrant."""
        sel = np.flatnonzero(self.grasps.quadrant == q) if self.grasps.quadrant is not None else np.arange(len(self))
        return Ranking(self.order[sel], self.new_rank[sel], self.grasps.subset(sel), _take(self.scores, sel))


def _take(s: Scores, idx) -> Scores:
    return Scores(**{f: getattr(s, f)[idx] for f in Scores.__dataclass_fields__})


def orientation_spacing(rmap: ReachabilityMap) -> float | None:
    """The map's orientation spacing [rad]: the largest angle from a test orientation to its nearest other
    orientation at the same point (None when points have a single orientation)."""
    Qp = rmap._pad_quat  # points × slots × 4 (NaN padding)
    if Qp.shape[1] < 2:
        return None
    ang = quat_angle(Qp[:, :, None, :], Qp[:, None, :, :])  # points × slots × slots
    k = np.arange(Qp.shape[1])
    ang[:, k, k] = np.inf
    ang = np.where(np.isnan(ang), np.inf, ang)
    nearest = ang.min(2)
    nearest = nearest[np.isfinite(nearest)]
    return float(nearest.max()) if len(nearest) else None


class Ranker:
    """Scores and re-ranks grasps against one map (see the module doc)::

        rmap = load_map("outputs/<id>/map.parquet")
        ranking = Ranker(rmap).rank(read_grasps("grasps.csv"))

    ``goal_checker``: a :class:`GoalCheck` to use (else built from the map's cell when ``goal_check`` asks for one).
    """

    def __init__(self, rmap: ReachabilityMap, settings: RankSettings | None = None, goal_checker=None, **kw):
        self.map = rmap
        s = settings or RankSettings()
        if kw:
            s = replace(s, **kw)
        w = rmap.weights
        s = replace(s, **{k: w[k] for k in ("alpha", "beta", "delta") if getattr(s, k) is None})
        if s.angle_tolerance == "auto":
            s = replace(s, angle_tolerance=orientation_spacing(rmap))
        self.settings = s
        if s.goal_check == "off":
            goal_checker = None
        elif goal_checker is None and (s.goal_check == "on" or rmap.config.get("cell")):
            goal_checker = GoalCheck.for_map(rmap)
        self.goal_check = goal_checker

    def score_poses(self, T) -> Scores:
        """Match and cost for (n, 4, 4) TCP poses, in input order."""
        T = np.asarray(T, float).reshape(-1, 4, 4)
        s = self.settings
        m = self.map.match(T[:, :3, 3], T[:, :3, :3], s.mode, s.chi, s.psi, s.phi1_norm, s.candidates)
        phi = self.map.phi[m.row]
        map_reach = self.map.reachable[m.row]
        match_cost = s.chi * m.phi1 / s.phi1_norm + s.psi * m.phi2 / math.pi
        J = match_cost + s.alpha * phi[:, 0] + s.beta * phi[:, 1] + s.delta * phi[:, 2]
        beyond = m.phi1 > s.tolerance
        if s.angle_tolerance is not None:
            beyond |= m.phi2 > s.angle_tolerance
        if self.goal_check is not None:
            goal = self.goal_check(T)
            reach = goal == GOAL_OK
        else:
            goal, reach = np.full(len(T), GOAL_UNCHECKED, object), map_reach
        return Scores(grasp_id=m.grasp_id, row=m.row, phi1=m.phi1, phi2=m.phi2, phi3=phi[:, 0], phi4=phi[:, 1],
                      phi5=phi[:, 2], reachable=reach, cost=np.where(reach & map_reach, J, np.inf),
                      match_cost=match_cost, outside_region=~m.inside, beyond_tolerance=beyond,
                      map_reachable=map_reach, goal=goal)

    def score(self, grasps: Grasps) -> Scores:
        return self.score_poses(grasps.poses(self.settings.x_ref))

    def rank(self, grasps: Grasps, by_quadrant: bool = True, scores: Scores | None = None) -> Ranking:
        """Re-rank: within each quadrant (if the grasps have quadrants and ``by_quadrant``), by
        (unreachable last, [untrusted after trusted, outside the region after inside], no map cost after a
        cost, cost J', detector rank, input order)."""
        n = len(grasps)
        sc = scores if scores is not None else self.score(grasps)
        untrusted = ~sc.trusted
        keep = np.ones(n, bool)
        if self.settings.untrusted == "drop":
            keep = ~untrusted
        demote = self.settings.untrusted == "demote"
        tier = (untrusted.astype(np.int64) + sc.outside_region) if demote else np.zeros(n, np.int64)
        if by_quadrant and grasps.quadrant is not None:
            qkey = np.array([QUADRANTS.index(q) for q in grasps.quadrant])
        else:
            qkey = np.zeros(n, np.int64)
        unreachable = ~sc.reachable
        nocost = ~np.isfinite(sc.cost)
        cost = np.where(nocost, 0.0, sc.cost)
        order = np.lexsort((np.arange(n), grasps.rank, cost, nocost, tier, unreachable, qkey))
        dropped = order[~keep[order]]
        order = order[keep[order]]
        qo = qkey[order]
        new_rank = np.ones(len(order), np.int64)
        if len(order):
            start = np.r_[0, np.flatnonzero(np.diff(qo)) + 1]
            new_rank = np.arange(len(order)) - np.repeat(start, np.diff(np.r_[start, len(order)])) + 1
        return Ranking(order=order, new_rank=new_rank, grasps=grasps.subset(order), scores=_take(sc, order),
                       dropped=dropped)


def rank(rmap: ReachabilityMap, grasps: Grasps, by_quadrant: bool = True, **settings) -> Ranking:
    """One-call re-ranking: ``rank(load_map(path), read_grasps(file), chi=0.5)``."""
    return Ranker(rmap, RankSettings(**settings)).rank(grasps, by_quadrant)


def write_ranking(ranking: Ranking, path) -> None:
    """Write the re-ranked list as CSV or Parquet (by the file extension); columns as :data:`COLUMNS` first."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    t = ranking.to_table()
    if ext in (".parquet", ".pq"):
        import pyarrow.parquet as pq
        write_atomic(path, lambda f: pq.write_table(t, f))
    elif ext == ".csv":
        def write_csv(f):
            w = csv.writer(f)
            w.writerow(t.column_names)
            cols = [t[c].to_pylist() for c in t.column_names]
            for row in zip(*cols):
                w.writerow(["" if x is None else x for x in row])  # floats as repr: inf, nan round-trip
        write_atomic(path, write_csv, text=True)
    else:
        raise BinpickError(f"out: {path!r}: unknown file type {ext!r}; give a .csv or .parquet file")
