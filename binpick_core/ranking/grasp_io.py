"""A detector's grasps as the re-ranking (binpick_core/ranking/ranker.py) takes them in: the grasp type, TCP frames,
quadrants, the move from another bin placement, and grasp files (CSV / Parquet).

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

Quadrants (bin frame: origin at the inner-bottom centre, x along the short side, y along the long side):
N = y ≥ 0, S = y < 0, E = x ≥ 0, W = x < 0; ``NE NW SE SW``.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field, replace

import numpy as np

from .. import BinpickError, geometry
from ..files import read_text_file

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
            if np.abs(d[i]).max() > MAX_COORD:
                raise BinpickError(f"grasps {labels[i]}: d (grasp point) {d[i].tolist()} is farther than "
                                   f"{MAX_COORD:g} m from the base; give it in metres, in the robot's base frame")
            if not np.all(np.isfinite(v[i])):
                raise BinpickError(f"grasps {labels[i]}: v (approach vector) must be 3 finite numbers, got {v[i].tolist()}")
            if np.abs(v[i]).max() > 1e6:  # (its norm would overflow)
                raise BinpickError(f"grasps {labels[i]}: v (approach vector) {v[i].tolist()} is absurdly long; "
                                   f"give a direction (its length does not matter)")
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


MAX_FIELD = 1000  # characters of one CSV field: numbers and quadrant labels are short
MAX_COORD = 1000.0  # m: a grasp point farther from the base is no grasp of a cell (millimetres given as metres?)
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
    import io
    name = os.path.basename(path)
    text = read_text_file(path, "grasps")  # UTF-8, with or without a BOM; anything else is one line
    rd = csv.reader(io.StringIO(text, newline=""))
    try:
        try:
            header = [h.strip().lower() for h in next(rd)]
        except StopIteration:
            raise BinpickError(f"grasps: {name} is empty; it needs a header row") from None
        if len(set(header)) != len(header):
            raise BinpickError(f"grasps: {name}: repeated column names in the header {header}")
        cols = {h: [] for h in header}
        labels = []
        for row in rd:
            if not row or all(not c.strip() for c in row):
                continue
            line = rd.line_num
            if len(row) != len(header):
                raise BinpickError(f"grasps {name} row {len(labels) + 1} (line {line}): has "
                                   f"{len(row)} fields, the header has {len(header)}")
            for h, c in zip(header, row):
                if len(c) > MAX_FIELD:
                    raise BinpickError(f"grasps {name} row {len(labels) + 1} (line {line}): column {h} holds "
                                       f"{len(c):,} characters; a grasp file holds numbers and short labels")
                cols[h].append(c.strip())
            labels.append(f"row {len(labels) + 1} (line {line})")
    except csv.Error as e:  # a field beyond csv's own limit, a NUL byte
        raise BinpickError(f"grasps {name} line {rd.line_num}: not a CSV row ({e}); a grasp file holds numbers and "
                           f"short labels") from None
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
