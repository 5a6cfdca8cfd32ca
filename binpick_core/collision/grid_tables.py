"""Certificate tables of the exact filter (binpick_core/collision/exact_filter.py): per pair whose relative pose depends
on at most two revolute joints, cells of those joints proven free of collision by one coal distance and a
bound on how far the pair can move inside a cell; cached on disk by cell hash."""

from __future__ import annotations

import hashlib
import io

import numpy as np

from .acm import cache_root
from ..files import write_atomic

MARGIN = 1e-5  # m: a pair is cleared only when apart by more (FK round-off, coal's tolerances are ≪ this)
CERT_EPS = 1e-5  # m: extra slack on a certificate (GJK's distance tolerance is 1e-9 relative)
CELL_WIDTH = 0.01  # rad, certificate cells
MESH_TRY = 0.03  # m: a cell is tried on the meshes only when the hulls overlap by less
MAX_CELLS_PER_JOINT = 4096
_FORMAT = 2  # certificate file format / proof version: bump when the proof changes


def _ancestors(model, j):
    out = []
    while j > 0:
        out.append(j)
        j = model.parents[j]
    return out


def pair_joints(model, ja, jb):
    """Joints the relative pose of two bodies depends on (those on the tree path between them), each with the
    body whose side it is on (0: a, 1: b)."""
    A, B = _ancestors(model, ja), _ancestors(model, jb)
    return [(j, 0) for j in A if j not in B] + [(j, 1) for j in B if j not in A]


def _reach(model, k, j, cover_reach):
    """Bound on the distance from joint k's origin (on its axis) to any point of a body of joint j, in any
    configuration: the body's reach from its joint's origin plus the lengths of the joint offsets on the tree
    path between the two origins."""
    A, K = set(_ancestors(model, j)), set(_ancestors(model, k))
    return cover_reach + sum(float(np.linalg.norm(model.jointPlacements[c].translation)) for c in A ^ K)


def _turn_bound(model, js, ga, gb, reach_a, reach_b):
    """Bound on how far the pair's distance changes per rad of each of its joints, summed: turning joint k
    moves one side about k's axis relative to the other, and as the distance is the same when the *other* side
    turns back, the side nearer the axis bounds it (UR5 base–upper arm: the base, 0.2 m from the pan axis,
    instead of the arm's 0.6 m)."""
    return sum(min(_reach(model, k, ga, reach_a), _reach(model, k, gb, reach_b)) for k, _ in js)



def tables_version() -> str:
    """The code that proves the tables' cells and its libraries (the ACM's version covers pin and coal and the
    cell's geometry): a proof by other code is not trusted."""
    from pathlib import Path

    from ..files import source_hash
    from .acm import acm_version
    here = Path(__file__).resolve().parent
    return f"{acm_version()}|{source_hash([here / 'grid_tables.py', here / 'exact_filter.py'])}"

class Certificates:
    """Lazily proven "free in this cell" bits per pair of ≤ 2 revolute joints, shared by the checker's kernel.

    States per cell (int8): 0 not yet computed, 1 proven free, 2 not proven. Only proofs are ever written, so
    files from concurrent workers are merged by taking any computed state."""

    def __init__(self, cell, checker, pairs, joint_frame_reach, cache_dir=None, lazy=False):
        import pinocchio as pin
        self.lazy = lazy
        self._pin = pin
        model = cell.model
        self.cell, self.model = cell, model
        self.data = model.createData()
        self.hull_data = pin.GeometryData(cell.hull_model)
        self.mesh_data = pin.GeometryData(cell.mesh_model)
        for gd in (self.hull_data, self.mesh_data):
            for req in gd.distanceRequests:
                req.gjk_tolerance = 1e-9
        self.tab_of_pair = np.full(len(pairs), -1, np.int64)
        rows, sizes = [], []
        gos = cell.mesh_model.geometryObjects
        for k, (a, b) in enumerate(pairs):
            js = pair_joints(model, gos[a].parentJoint, gos[b].parentJoint)
            if not 1 <= len(js) <= 2 or any(model.joints[j].shortname() not in _REVOLUTE for j, _ in js):
                continue
            idx = [model.joints[j].idx_q for j, _ in js]
            lo, hi = cell.lower[idx], cell.upper[idx]
            if not np.all(np.isfinite(lo) & np.isfinite(hi)):
                continue
            n = np.ceil((hi - lo) / CELL_WIDTH).astype(int)
            if np.any(n > MAX_CELLS_PER_JOINT):
                continue
            bound = _turn_bound(model, js, gos[a].parentJoint, gos[b].parentJoint, joint_frame_reach[a],
                                joint_frame_reach[b]) * CELL_WIDTH / 2
            self.tab_of_pair[k] = len(rows)
            rows.append((k, idx, lo, n, bound))
            sizes.append(int(np.prod(n)))
        self.rows = rows
        T = len(rows)
        self.j1 = np.array([r[1][0] for r in rows], np.int64)
        self.j2 = np.array([r[1][1] if len(r[1]) > 1 else -1 for r in rows], np.int64)
        self.lo1 = np.array([r[2][0] for r in rows], float)
        self.lo2 = np.array([r[2][1] if len(r[1]) > 1 else 0.0 for r in rows], float)
        self.w = np.full(T, CELL_WIDTH)
        self.n1 = np.array([r[3][0] for r in rows], np.int64)
        self.n2 = np.array([r[3][1] if len(r[1]) > 1 else 1 for r in rows], np.int64)
        self.off = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)[:T] if T else np.zeros(0, np.int64)
        self.states = np.zeros(int(sum(sizes)), np.int8)
        self.kernel = self.states  # what the kernel reads: see _publish
        self.bound = np.array([r[4] for r in rows], float)
        links = cell.geom_links
        self.names = [f"{links[pairs[r[0]][0]]}|{links[pairs[r[0]][1]]}" for r in rows]
        key = hashlib.sha256(repr((_FORMAT, CELL_WIDTH, CERT_EPS, MARGIN, self.names,
                                   [(list(r[1]), r[3].tolist(), round(r[4], 12)) for r in rows],
                                   tables_version())).encode())
        self.path = cache_root(cache_dir) / f"certificates_{cell.hash}_{key.hexdigest()[:12]}.npz"
        self.inputs = f"{cell.hash}|{key.hexdigest()}"  # what the tables are proofs of (carried by the file)
        self.computed = 0  # cells proven (or not) by this process
        self._unsaved = 0
        self._load()

    def _publish(self):
        """The states the kernel reads: lazily (``lazy``) the table itself, so a cell not yet computed is proven
        when a state meets it; else a copy where such a cell counts as "not proven" (the pair goes to the spheres
        and coal), so no attempt ever pays for a proof (10–100 µs a cell: a short run would be slower than
        exact). Tables are then filled once, where it pays, by :func:`prepare`."""
        self.kernel = self.states if self.lazy else np.where(self.states == 0, 2, self.states).astype(np.int8)

    def _load(self):
        disk = self.read_cached()
        self.loaded = disk is not None  # a cache file that proved itself was merged
        if disk is not None:
            self.states[:] = np.where(self.states == 0, disk, self.states)
        self._publish()

    def read_cached(self):
        """The states of the cache file if it proves itself — a readable npz of this shape, made from these
        inputs, its states equal to the hash it carries — else None: a damaged, truncated or edited table (e.g.
        every cell marked "proven") is recomputed, never trusted."""
        try:
            with np.load(self.path, allow_pickle=False) as z:
                disk, inputs, content = z["states"], str(z["inputs"]), str(z["content"])
        except Exception:  # missing, random bytes, truncated, an older format without the hashes
            return None
        ok = (disk.shape == self.states.shape and disk.dtype == np.int8 and inputs == self.inputs
              and content == _states_hash(disk, inputs) and disk.max(initial=0) <= 2)
        return disk if ok else None

    def save(self):
        """Merge this process's cells into the cache file (atomically)."""
        if not self._unsaved:
            return
        self._load()
        buf = io.BytesIO()
        np.savez_compressed(buf, states=self.states, names=np.array(self.names), inputs=np.array(self.inputs),
                            content=np.array(_states_hash(self.states, self.inputs)))
        write_atomic(self.path, lambda f: f.write(buf.getvalue()))
        self._unsaved = 0

    def fill(self, tables=None):
        """Prove every cell not yet computed of the used tables (in raster order, skipping those a neighbour's
        distance settled), then save: once per cell hash (:func:`prepare`)."""
        q = 0.5 * (self.cell.lower + self.cell.upper)
        for k in np.flatnonzero(self.tab_of_pair >= 0) if tables is None else tables:
            ti = int(self.tab_of_pair[k])
            n1, n2 = int(self.n1[ti]), int(self.n2[ti])
            fine = self.states[self.off[ti]:self.off[ti] + n1 * n2].reshape(n1, n2)
            for c in np.flatnonzero(fine.ravel() == 0).tolist():
                i1, i2 = divmod(c, n2)
                if not fine[i1, i2]:
                    self._settle(ti, int(k), i1, i2, q)
        self._unsaved = max(self._unsaved, 1)
        self.save()

    def _settle(self, ti, k, i1, i2, q):
        """Compute cell (i1, i2) of table ti (pair k) from one distance d at its centre (the other joints as in q:
        they do not move the pair), which also settles cells around it.

        A proof covers every cell up to m cells away in each joint when d − (2m + 1)·bound > CERT_EPS: from the
        centre, a point of such a cell is reached by turning each joint by ≤ (m + ½)·width, which moves it
        ≤ Σ ρ_j (m + ½)·width = (2m + 1)·bound. Where the pair is far apart one distance proves hundreds of
        cells. Where the hulls are deep in each other (the meshes are not tried), so are they in the cells
        around whose points move less than the excess: those are marked "not proven" too (which needs no proof:
        a wrong guess only loses cells)."""
        n1, n2 = int(self.n1[ti]), int(self.n2[ti])
        fine = self.states[self.off[ti]:self.off[ti] + n1 * n2].reshape(n1, n2)
        bound, two = float(self.bound[ti]), self.j2[ti] >= 0
        d = self._distance(k, self._centre(ti, q, i1 + 0.5, i2 + 0.5, CELL_WIDTH), bound)
        if d - bound > CERT_EPS:
            m, mark = max(0, int(((d - CERT_EPS) / bound - 1.0) // 2.0)), 1
            while m and not d - (2 * m + 1) * bound > CERT_EPS:  # (the floor may round up)
                m -= 1
        else:
            m, mark = (max(0, int(((-d - MESH_TRY) / bound - 1.0) // 2.0)) if d < -MESH_TRY else 0), 2
        block = fine[max(0, i1 - m):i1 + m + 1, max(0, i2 - m) if two else 0:i2 + m + 1 if two else 1]
        new = block == 0
        n = int(new.sum())
        if mark == 1:
            block[:] = 1  # (a proof also overrules "not proven")
        else:
            block[new] = 2
        self.computed += n
        self._unsaved += n

    def _distance(self, k, qc, bound, meshes: bool = True) -> float:
        """Coal's distance of pair k at qc on the hulls (cheap, a lower bound of the meshes'), or, where it does
        not exceed ``bound``, the hulls overlap by less than MESH_TRY and ``meshes``, on the meshes, which prove
        more where the hulls overlap (UR5 forearm–wrist 2: 77 % of planner states on the hulls, 99.7 % on the
        meshes)."""
        pin = self._pin
        d = -np.inf
        for gm, gd in ((self.cell.hull_model, self.hull_data), (self.cell.mesh_model, self.mesh_data))[:1 + meshes]:
            pin.updateGeometryPlacements(self.model, self.data, gm, gd, qc)
            pin.computeDistance(gm, gd, int(k))
            d = max(d, gd.distanceResults[int(k)].min_distance)
            if d - bound > CERT_EPS or d < -MESH_TRY:  # (hulls deep in each other: the meshes rarely prove it)
                break
        return d

    def _centre(self, ti, q, c1, c2, width):
        qc = np.array(q, float)
        qc[self.j1[ti]] = self.lo1[ti] + c1 * width
        if self.j2[ti] >= 0:
            qc[self.j2[ti]] = self.lo2[ti] + c2 * width
        return qc

    def prove(self, k, cell_index, q):
        """Compute the cell of pair k (index into the checker's pairs) the state q fell in (lazily)."""
        ti = int(self.tab_of_pair[k])
        i1, i2 = divmod(int(cell_index), int(self.n2[ti]))
        self._settle(ti, int(k), i1, i2, q)
        if self._unsaved >= 200000:
            self.save()


def _states_hash(states, inputs: str) -> str:
    return hashlib.sha256(inputs.encode() + b"\0" + np.ascontiguousarray(states, np.int8).tobytes()).hexdigest()


_REVOLUTE = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"}
