"""Query a path-reachability map: match a grasp frame to its test grasp (seed §8.2.2, Eq 8.6–8.8).

A :class:`ReachabilityMap` holds the rows of ONE (planner, objective, region) group of ``map.parquet``
(README, *Outputs*). Matching a grasp pose ``T_nn = [R_nn, d_nn]`` to a test grasp:

* **sequential** (the thesis, Algorithm 7): the test *point* nearest to ``d_nn`` in Euclidean distance
  ``φ1 = |d_nn − d_test|`` (Eq 8.7), then, among that point's orientations, the smallest geodesic distance
  ``φ2 = ‖log(R_nn R_testᵀ)‖ ∈ [0, π]`` (Eq 8.8; the 2-norm of the rotation vector = the rotation angle).
* **joint** (the extension proposed in §9.2): among the test points within ``φ1_max`` of ``d_nn`` (at most
  ``candidates`` of them, always including the nearest), the test grasp minimising
  ``χ·φ1/φ1_max + ψ·φ2/π``.

Ties (within 1e-9 m / 1e-9 rad) go to the lower test point (points are numbered by their lowest grasp id),
then to the lower grasp id — deterministic, and the same in the index and in the reference scan.

The test points are held in a k-d tree (``scipy.spatial.cKDTree``); only the matched point's orientations
(27 by default) are compared, not all test grasps. :func:`match_scan` is the thesis-style scan over all test
grasps, kept as the reference for the tests and the benchmark.

The *mapped region* is the hull of the test-point grid: each box of the region is fitted as an affine grid
``x = o + A·(ix, iy, iz)`` and extends half a grid step beyond its outermost points along every axis that has
more than one point. For a bin grid (cell-centred points) that is exactly the bin's inner bottom. Along an axis
with a single level (the bin map's height) the region says nothing; the φ1 tolerance (``ranking``) covers it.
If the rows do not form a grid (a hand-built map), the region is unknown and only the tolerance applies.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, replace

import numpy as np

from .. import BinpickError
from ..files import Storage, is_uri, split_file
from ..geometry import geodesic_distance, matrix_to_quat, quat_angle, quat_to_matrix

EPS_DIST = 1e-9  # m: distances this close are ties
EPS_ANG = 1e-9  # rad
REQUIRED = ("grasp_id", "x", "y", "z", "qx", "qy", "qz", "qw", "reachable", "phi3", "phi4", "phi5")
GROUP_KEYS = ("planner", "objective", "region")


# ---- the map table: its columns, groups and metadata (a map.parquet table or a shards' attempts table) -------
def table_columns(table, names=None) -> dict:
    """Columns of a pyarrow table (or a dict of sequences) as numpy arrays; ``names`` absent from it are left out."""
    have = table.column_names if hasattr(table, "column_names") else list(table)
    names = have if names is None else [n for n in names if n in have]
    if hasattr(table, "column_names"):
        return {k: table[k].to_numpy(zero_copy_only=False) for k in names}
    return {k: np.asarray(table[k]) for k in names}


def group_mask(cols: dict, planner=None, objective=None, region=None) -> np.ndarray:
    """Rows of one (planner, objective, region) group; a key given as None (or absent from ``cols``) matches all."""
    sel = np.ones(len(next(iter(cols.values()))), bool)
    for k, v in zip(GROUP_KEYS, (planner, objective, region)):
        if v is not None and k in cols:
            sel &= cols[k] == v
    return sel


def table_metadata(table) -> dict:
    """The schema metadata as str → str (sweep_id, cell_hash, weights, versions, config)."""
    meta = getattr(getattr(table, "schema", None), "metadata", None) or {}
    return {k.decode() if isinstance(k, bytes) else k: v.decode() if isinstance(v, bytes) else v
            for k, v in meta.items()}


def table_config(table) -> dict:
    """The sweep config the reducer stored in the metadata ({} if absent or unreadable)."""
    try:
        return json.loads(table_metadata(table).get("config", "{}"))
    except ValueError:
        return {}


# The core's readers of a map's recorded config (the whole record is ``tasks.spec.SweepRecord``; the core reads
# only the sections it knows, typed, from any config that holds them).
def recorded_regions(cfg: dict) -> dict:
    """name -> typed region of a recorded config ({} without regions)."""
    from .grasps import region_from_dict
    regions = cfg["regions"] if isinstance(cfg, dict) and isinstance(cfg.get("regions"), dict) else {}
    return {name: region_from_dict(r, f"regions.{name}") for name, r in regions.items()}


def recorded_cell_spec(cfg: dict):
    """The typed cell (``CellSpec``) of a recorded config, or None without one."""
    from ..cell.build import CellSpec
    return CellSpec.from_dict(cfg["cell"]) if isinstance(cfg, dict) and cfg.get("cell") else None


# ---- the map ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Match:
    """Per query grasp: the matched map row, its grasp id, φ1 [m], φ2 [rad], and whether it lies in the region."""
    row: np.ndarray
    grasp_id: np.ndarray
    phi1: np.ndarray
    phi2: np.ndarray
    inside: np.ndarray


@dataclass(frozen=True)
class _GridBox:
    origin: np.ndarray  # (3,)
    pinv: np.ndarray  # (k, 3): grid coordinates of the active axes from x − origin
    lo: np.ndarray  # (k,)
    hi: np.ndarray


class ReachabilityMap:
    """One (planner, objective, region) of a map, indexed for matching. Build with :func:`load_map` or
    :meth:`from_table` (any table with at least the columns of ``REQUIRED``; hand-built maps in tests)."""

    def __init__(self, cols: dict, meta: dict | None = None, key=(None, None, None)):
        from scipy.spatial import cKDTree

        n = len(cols["grasp_id"])
        if n == 0:
            raise BinpickError(f"map: no rows for planner={key[0]!r}, objective={key[1]!r}, region={key[2]!r}")
        self.planner, self.objective, self.region = key
        self.meta = dict(meta or {})
        order = np.argsort(np.asarray(cols["grasp_id"], np.int64), kind="stable")
        g = {k: np.asarray(v)[order] for k, v in cols.items()}
        self.grasp_id = g["grasp_id"].astype(np.int64)
        if len(np.unique(self.grasp_id)) != n:
            raise BinpickError("map: grasp_id values repeat within one (planner, objective, region)")
        self.xyz = np.stack([g["x"], g["y"], g["z"]], 1).astype(float)
        q = np.stack([g["qx"], g["qy"], g["qz"], g["qw"]], 1).astype(float)
        if not (np.all(np.isfinite(self.xyz)) and np.all(np.isfinite(q))) or np.any(np.linalg.norm(q, axis=1) < 1e-9):
            raise BinpickError("map: test-grasp positions and quaternions must be finite (and non-zero)")
        self.quat = q / np.linalg.norm(q, axis=1, keepdims=True)
        self.R = quat_to_matrix(self.quat)
        self.reachable = np.asarray(g["reachable"], bool)
        self.phi = np.stack([np.asarray(g[p], float) for p in ("phi3", "phi4", "phi5")], 1)
        if np.any(self.reachable & ~np.all(np.isfinite(self.phi), 1)):
            raise BinpickError("map: a reachable test grasp has a missing phi3/phi4/phi5")
        self.cost = np.asarray(g["cost"], float) if "cost" in g else np.where(self.reachable, self.phi.sum(1), np.inf)
        self.orientation_id = np.asarray(g.get("orientation_id", np.zeros(n)), np.int64)
        self.columns = g  # every column, in grasp-id order
        # unique test points (coinciding boxes were merged by the reducer; group by position, not point_id)
        key_xyz = np.round(self.xyz, 9)
        _, first, inv = np.unique(key_xyz, axis=0, return_index=True, return_inverse=True)
        inv = inv.reshape(-1)
        rank = np.argsort(np.argsort(first))  # points numbered by their lowest grasp id (rows are sorted)
        self.point_of_row = rank[inv]
        P = len(first)
        self.points = np.empty((P, 3))
        self.points[self.point_of_row] = self.xyz
        counts = np.bincount(self.point_of_row, minlength=P)
        self.point_rows = np.full((P, counts.max()), -1, np.int64)  # rows of each point, by grasp id
        slot = np.zeros(P, np.int64)
        for r, p in enumerate(self.point_of_row):
            self.point_rows[p, slot[p]] = r
            slot[p] += 1
        self._pad_quat = np.where((self.point_rows >= 0)[..., None], self.quat[np.maximum(self.point_rows, 0)], np.nan)
        self.tree = cKDTree(self.points)
        self._boxes = self._fit_region(g)

    # ---- construction --------------------------------------------------------------------------------
    @staticmethod
    def from_table(table, planner=None, objective=None, region=None) -> "ReachabilityMap":
        import pyarrow as pa
        if not isinstance(table, pa.Table):
            table = pa.table(table)
        missing = [c for c in REQUIRED if c not in table.column_names]
        if missing:
            raise BinpickError(f"map: missing column(s) {missing}; a map needs {list(REQUIRED)}")
        meta = table_metadata(table)
        cols = table_columns(table)
        want = {"planner": planner, "objective": objective, "region": region}
        sel = np.ones(table.num_rows, bool)
        key = []
        for k in GROUP_KEYS:
            if k not in cols:
                if want[k] is not None:
                    raise BinpickError(f"map: --{k} {want[k]!r} given but the map has no {k} column")
                key.append(None)
                continue
            vals = sorted(set(cols[k][sel].tolist()))
            v = want[k]
            if v is None:
                if len(vals) != 1:
                    raise BinpickError(f"map: holds several {k}s {vals}; choose one ({k}=...)")
                v = vals[0]
            elif v not in vals:
                raise BinpickError(f"map: no rows for {k}={v!r}; the map has {vals}")
            sel &= cols[k] == v
            key.append(v)
        cols = {c: np.asarray(v)[sel] for c, v in cols.items() if c not in GROUP_KEYS}
        return ReachabilityMap(cols, meta, tuple(key))

    # ---- metadata views ----------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.grasp_id)

    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def config(self) -> dict:
        try:
            return json.loads(self.meta.get("config", "{}"))
        except json.JSONDecodeError:
            return {}

    @property
    def weights(self) -> dict:
        """The map's α, β, δ (``weights`` metadata; 1 each when absent)."""
        try:
            w = json.loads(self.meta.get("weights", "{}")) or {}
        except json.JSONDecodeError:
            w = {}
        return {k: float(w.get(k, 1.0)) for k in ("alpha", "beta", "delta")}

    def phi4_source(self) -> str:
        """The planning effort φ4 normalises: ``n_checks`` (``weights.phi4: checks``) or ``planning_time``."""
        from ..columns import PHI4_MODES
        try:
            mode = (json.loads(self.meta.get("weights", "{}")) or {}).get("phi4", "time")
        except json.JSONDecodeError:
            mode = "time"
        return PHI4_MODES.get(mode, "planning_time")

    def phi_of(self, path_length, effort, execution_time) -> np.ndarray:
        """(n, 3) φ3, φ4, φ5 of planned metrics on this map's scale: Eq 8.5 with the map's own log-min and
        log-max over its reachable test grasps (not clipped: a plan cheaper than every test grasp is < 0)."""
        raw = np.column_stack([np.asarray(v, float) for v in (path_length, effort, execution_time)])
        out = np.empty_like(raw)
        for k, col in enumerate(("path_length", self.phi4_source(), "execution_time")):
            if col not in self.columns:
                raise BinpickError(f"map: no {col} column to put planned costs on the map's scale")
            v = np.asarray(self.columns[col], float)[self.reachable]
            lv = np.log(v[v > 0])
            lo, hi = (lv.min(), lv.max()) if lv.size else (0.0, 0.0)
            span = hi - lo if hi - lo > 1e-12 * max(1.0, abs(hi)) else np.inf  # all equal: φ = 0 (Eq 8.5 here)
            x = np.where(raw[:, k] > 0, raw[:, k], np.exp(lo))  # non-positive: the best, as Eq 8.5 in the reducer
            with np.errstate(invalid="ignore"):
                out[:, k] = (np.log(x) - lo) / span
        return out

    def region_spec(self):
        """The map's region as its config records it (a typed region, ``binpick_core.reachability.grasps``), or
        None for a map without one."""
        return recorded_regions(self.config).get(self.region) if self.region else None

    def cell_spec(self):
        """The cell its config records (``CellSpec``), or None for a hand-built map without one."""
        return recorded_cell_spec(self.config)

    def bin_spec(self):
        """The bin this map's region covers (from the map's config), or None for non-bin regions/no config."""
        from ..cell.build import BinSpec
        cfg, reg = self.config, self.region_spec()
        if reg is None or reg.type != "bin":
            return None
        cell = cfg["cell"] if isinstance(cfg.get("cell"), dict) else {}
        b = BinSpec.from_dict(cell["bin"] if "bin" in cell else None, "cell.bin")  # (the bin alone: any config)
        return replace(b, **{k: getattr(reg, k) for k in ("center", "yaw", "inner") if getattr(reg, k) is not None})

    def grid_spacing(self) -> float:
        """Largest nearest-neighbour distance between test points (the grid step; 0 for a single point)."""
        if self.n_points < 2:
            return 0.0
        d, _ = self.tree.query(self.points, k=2)
        return float(d[:, 1].max())

    # ---- region ------------------------------------------------------------------------------------------
    def _fit_region(self, g) -> list | None:
        if not all(k in g for k in ("ix", "iy", "iz")):
            return None
        idx = np.stack([g["ix"], g["iy"], g["iz"]], 1).astype(float)
        box = np.asarray(g.get("box", np.zeros(len(idx))), np.int64)
        out = []
        for b in np.unique(box):
            s = box == b
            I, X = idx[s], self.xyz[s]
            act = [k for k in range(3) if np.ptp(I[:, k]) > 0]
            if not act:
                continue  # a single point: no extent along any axis
            D = np.column_stack([np.ones(s.sum()), I[:, act]])
            coef, *_ = np.linalg.lstsq(D, X, rcond=None)
            if np.abs(D @ coef - X).max() > 1e-6 + 1e-6 * np.abs(X).max():
                return None  # not a grid: the region is unknown
            o, A = coef[0], coef[1:].T  # (3,), (3, k)
            out.append(_GridBox(o, np.linalg.pinv(A), I[:, act].min(0) - 0.5, I[:, act].max(0) + 0.5))
        return out or None

    @property
    def has_region(self) -> bool:
        return self._boxes is not None

    def inside(self, positions) -> np.ndarray:
        """True where a position lies in the mapped region (always True when the region is unknown)."""
        p = np.asarray(positions, float).reshape(-1, 3)
        if self._boxes is None:
            return np.ones(len(p), bool)
        ins = np.zeros(len(p), bool)
        tol = 1e-9
        for b in self._boxes:
            u = (p - b.origin) @ b.pinv.T
            ins |= np.all((u >= b.lo - tol) & (u <= b.hi + tol), axis=1)
        return ins

    # ---- matching ----------------------------------------------------------------------------------------
    def nearest_points(self, positions) -> tuple[np.ndarray, np.ndarray]:
        """(point index, φ1) of the nearest test point; ties → the lower point index."""
        p = np.asarray(positions, float).reshape(-1, 3)
        k = min(4, self.n_points)
        d, i = self.tree.query(p, k=k)
        d, i = d.reshape(len(p), k), i.reshape(len(p), k)
        tie = d <= d[:, :1] + EPS_DIST
        pt = np.where(tie, i, self.n_points).min(1)
        if k > 1:
            for r in np.flatnonzero(tie[:, -1]):  # k-way tie or more: ask for all of them
                cand = self.tree.query_ball_point(p[r], d[r, 0] + EPS_DIST)
                pt[r] = min(cand)
        phi1 = np.linalg.norm(p - self.points[pt], axis=1)
        return pt, phi1

    def match(self, positions, rotations, mode: str = "sequential", chi: float = 0.0, psi: float = 0.0,
              phi1_max: float = 0.05, candidates: int = 16) -> Match:
        """Match grasp frames (positions (n, 3), rotations (n, 3, 3)) to test grasps; see the module doc."""
        p = np.asarray(positions, float).reshape(-1, 3)
        q = matrix_to_quat(np.asarray(rotations, float).reshape(-1, 3, 3))
        if mode == "sequential":
            pt, phi1 = self.nearest_points(p)
            ang = quat_angle(q[:, None, :], self._pad_quat[pt])  # (n, m); NaN on padding
            ang = np.where(np.isnan(ang), np.inf, ang)
            j = np.argmax(ang <= ang.min(1, keepdims=True) + EPS_ANG, axis=1)  # first = lowest grasp id
            row = self.point_rows[pt, j]
            phi2 = ang[np.arange(len(p)), j]
        elif mode == "joint":
            if not (phi1_max > 0):
                raise BinpickError(f"ranking.phi1_max: must be > 0 for the joint match, got {phi1_max}")
            k = max(1, min(int(candidates), self.n_points))
            d, i = self.tree.query(p, k=k)
            d, i = d.reshape(len(p), k), i.reshape(len(p), k)
            keep = d <= phi1_max
            keep[:, 0] = True  # the nearest point always competes
            if chi > 0:  # bound: the nearest point's best score; a point whose χ·φ1/φ1_max alone exceeds it loses
                pq0 = self._pad_quat[i[:, 0]]  # (n, m, 4)
                a0 = 2.0 * np.arccos(np.minimum(np.abs(np.nan_to_num(pq0 @ q[:, :, None], nan=0.0))[..., 0], 1.0))
                a0 = np.where(self.point_rows[i[:, 0]] >= 0, a0, np.inf).min(1)
                bound = chi * d[:, 0] / phi1_max + psi * a0 / math.pi
                keep &= chi * d / phi1_max <= bound[:, None] + 1e-9
            k_eff = int(keep.sum(1).max())  # the kept columns form a prefix (sorted distances)
            d, i, keep = d[:, :k_eff], i[:, :k_eff], keep[:, :k_eff]
            rows = self.point_rows[i]  # (n, k, m)
            # selection on 2·arccos|q·q_test| (one batched product; exact ties stay ties), the winner's φ2 is
            # recomputed with the accurate formula below
            n, mm = len(p), rows.shape[2]
            pq = self._pad_quat[i].reshape(n, k_eff * mm, 4)
            dot = np.abs(np.nan_to_num((pq @ q[:, :, None])[..., 0], nan=0.0)).reshape(n, k_eff, mm)  # pad: π, masked
            ang = 2.0 * np.arccos(np.minimum(dot, 1.0))
            valid = keep[..., None] & (rows >= 0)
            dd = np.broadcast_to(d[..., None], ang.shape)
            score = np.where(valid, chi * dd / phi1_max + psi * ang / math.pi, np.inf)
            # lexicographic: score, then φ1, then φ2, then the lower grasp id
            rr = np.where(valid, rows, np.iinfo(np.int64).max)
            m = score <= score.min((1, 2), keepdims=True) + EPS_ANG
            dm = np.where(m, dd, np.inf)
            m &= dm <= dm.min((1, 2), keepdims=True) + EPS_DIST
            am = np.where(m, ang, np.inf)
            m &= am <= am.min((1, 2), keepdims=True) + EPS_ANG
            row = np.where(m, rr, np.iinfo(np.int64).max).reshape(len(p), -1).min(1)
            phi1 = np.linalg.norm(p - self.xyz[row], axis=1)
            phi2 = quat_angle(q, self.quat[row])
        else:
            raise BinpickError(f"ranking.match: {mode!r} is not one of sequential, joint")
        return Match(row=row, grasp_id=self.grasp_id[row], phi1=phi1, phi2=phi2, inside=self.inside(p))


def match_scan(rmap: ReachabilityMap, positions, rotations) -> Match:
    """Thesis-style Algorithm 7: for every grasp, φ1 and φ2 against *every* test grasp (one scan each), then
    the closest in φ1 and, among those, in φ2 (same tie rules as the index). The reference and the baseline."""
    p = np.asarray(positions, float).reshape(-1, 3)
    R = np.asarray(rotations, float).reshape(-1, 3, 3)
    rows, p1, p2 = [], [], []
    for k in range(len(p)):
        phi1 = np.linalg.norm(rmap.xyz - p[k], axis=1)
        phi2 = geodesic_distance(R[k], rmap.R)
        near = phi1 <= phi1.min() + EPS_DIST
        pt = rmap.point_of_row[near].min()  # lowest point among the tied nearest
        cand = rmap.point_of_row == pt
        a = np.where(cand, phi2, np.inf)
        r = int(np.flatnonzero(a <= a.min() + EPS_ANG)[0])
        rows.append(r), p1.append(phi1[r]), p2.append(phi2[r])
    rows = np.asarray(rows, np.int64)
    return Match(row=rows, grasp_id=rmap.grasp_id[rows], phi1=np.asarray(p1), phi2=np.asarray(p2),
                 inside=rmap.inside(p))


def map_groups(source) -> list[tuple]:
    """The (planner, objective, region) groups a map file or table holds."""
    table = _read(source)
    cols = [table[k].to_pylist() if k in table.column_names else [None] * table.num_rows for k in GROUP_KEYS]
    return sorted(set(zip(*cols)), key=lambda t: tuple(str(x) for x in t))


def _read(source):
    import pyarrow as pa
    import pyarrow.parquet as pq
    if isinstance(source, pa.Table):
        return source
    path = os.fspath(source)
    if is_uri(path):  # an object store's map (s3://...): read in place through pyarrow.fs
        folder, name = split_file(path, "map.parquet")
        storage = Storage(folder)
        try:
            with storage.open_input(name) as f:
                return pq.read_table(f)
        except FileNotFoundError:
            raise BinpickError(f"map: {storage.label(name)} does not exist; give a map.parquet (or its sweep "
                               f"folder)") from None
        except Exception as e:
            raise BinpickError(f"map: cannot read {storage.label(name)} as Parquet: {e}") from None
    if os.path.isdir(path):
        path = os.path.join(path, "map.parquet")
    if not os.path.isfile(path):
        raise BinpickError(f"map: {path!r} does not exist; give a map.parquet (or its sweep folder)")
    try:
        return pq.read_table(path)
    except Exception as e:
        raise BinpickError(f"map: cannot read {path!r} as Parquet: {e}") from None


def load_map(source, planner: str | None = None, objective: str | None = None,
             region: str | None = None) -> ReachabilityMap:
    """Load one (planner, objective, region) of a map (a ``map.parquet`` path, its sweep folder, or a table).
    A key may be omitted when the map holds a single value for it."""
    return ReachabilityMap.from_table(_read(source), planner, objective, region)
