"""An exact filter in front of coal: cheap proofs that a pair is apart, coal only on the pairs left.

:class:`FilteredChecker` gives the same verdict as :class:`~binpick_core.collision.CollisionChecker` (coal: hulls
first, then meshes) at every state, because it only ever skips a pair with a *proof* that the pair is apart:

* **Sphere covers** (:func:`sphere_cover`), built from each geometry's own data with enclosure by construction:
  a mesh's triangles are grouped, and each group's sphere has radius = the largest distance from its centre to a
  vertex of the group's triangles (a sphere holding a triangle's three vertices holds the triangle: both are
  convex); a box or cylinder is cut into sub-boxes, each inside the sphere through its corners; anything else is
  its local AABB cut the same way. A pair is apart when every sphere of one cover is farther than the sum of the
  radii (+ ``MARGIN``) from every sphere of the other; a fixed box obstacle is tested exactly as a box.
* **Certificate tables** (:class:`Certificates`) for pairs whose relative pose depends on at most two revolute
  joints (read from the kinematic tree, so any robot): over cells of those joints (``CELL_WIDTH`` rad), a cell is
  *proven free* when coal's hull (else mesh) distance at its centre exceeds the largest distance any point of the pair can
  travel inside the cell (Σ over the joints of the reach from the joint's axis × half the cell width: a point at
  distance ρ from an axis moves ≤ ρ·|Δq| when the joint turns by Δq). This clears pairs the spheres cannot
  separate, e.g. on the UR5 upper arm–base, forearm–wrist 2, which sit ~1.4 cm apart in most poses. Cells are
  proven lazily, the first time a state falls in them, and cached on disk by cell hash like the ACM.

What is left (a few % of states, a few pairs each) goes to coal exactly as the exact checker does it, per pair:
hull test, then the mesh test if the hulls touch. The tests are compiled (binpick_core/filter_kernels.py, numba).
"""

from __future__ import annotations

import atexit
import hashlib
import io
import os
import time
import weakref

import numpy as np
from scipy.spatial import cKDTree

from .collision import CollisionChecker, cache_root
from .files import write_atomic

MARGIN = 1e-5  # m: a pair is cleared only when apart by more (FK round-off, coal's tolerances are ≪ this)
CERT_EPS = 1e-5  # m: extra slack on a certificate (GJK's distance tolerance is 1e-9 relative)
CELL_WIDTH = 0.01  # rad, certificate cells
TABLE_SAMPLES = 400  # uniform states to decide which tables pay
TABLE_PAYS = 0.05  # ... a table where the spheres flag a free pair in at least this fraction of them
MESH_TRY = 0.03  # m: a cell is tried on the meshes only when the hulls overlap by less
MESH_SPHERES = 64  # spheres per mesh cover
GROUPS = 8  # a cover's spheres are tested in this many groups first
MAX_EDGE = 0.01  # m, mesh triangles are cut into pieces with edges at most this long before grouping
BOX_PIECE = 0.03  # m, largest side of the sub-boxes a primitive is cut into
MAX_CELLS_PER_JOINT = 4096
_FORMAT = 2  # certificate file format / proof version: bump when the proof changes


def _mesh_arrays(geom):
    V = np.asarray(geom.vertices(), float).reshape(-1, 3)
    T = np.array([[geom.tri_indices(i)[j] for j in range(3)] for i in range(geom.num_tris)], int).reshape(-1, 3)
    return V, T


def _split_triangles(V, T, max_edge=MAX_EDGE):
    """Corners (t × 3 × 3) of the triangles of a mesh, each cut into m² congruent triangles with edges ≤
    ``max_edge`` (the pieces tile the triangle exactly: a long thin triangle would otherwise need a sphere half
    its length)."""
    P = V[T]
    L = np.linalg.norm(P - np.roll(P, 1, axis=1), axis=2).max(1)
    m_of = np.maximum(1, np.ceil(L / max_edge).astype(int))
    out = []
    for m in np.unique(m_of):
        tri = P[m_of == m]
        bary = []  # barycentric weights (of corners b, c) of every piece's corners
        for i in range(m):
            for j in range(m - i):
                bary.append([(i, j), (i + 1, j), (i, j + 1)])
                if i + j < m - 1:
                    bary.append([(i + 1, j), (i + 1, j + 1), (i, j + 1)])
        w = np.array(bary, float) / m  # pieces × 3 × 2
        u, v = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
        out.append((tri[:, None, None, 0] + w[None, ..., 0, None] * u[:, None, None] + w[None, ..., 1, None] * v[:, None, None])
                   .reshape(-1, 3, 3))
    return np.concatenate(out)


def _cluster(points, k, iterations=12, sample=4000):
    """k-means labels of ``points`` (farthest-point start, centres fitted on a regular subsample: deterministic)."""
    k = min(k, len(points))
    fit = points[::max(1, len(points) // sample)]
    centres = [fit[0]]
    d = np.linalg.norm(fit - fit[0], axis=1)
    for _ in range(1, k):
        centres.append(fit[int(np.argmax(d))])
        d = np.minimum(d, np.linalg.norm(fit - centres[-1], axis=1))
    C = np.array(centres)
    for _ in range(iterations):
        lab = cKDTree(C).query(fit)[1]
        for c in range(k):
            if np.any(lab == c):
                C[c] = fit[lab == c].mean(0)
    return cKDTree(C).query(points)[1]  # (any labelling keeps the covers exact: radii come from the members)


def _enclosing(P):
    """A sphere holding every point of P: the better of two centres, radius = the largest distance to a point."""
    best = None
    for c in (P.mean(0), 0.5 * (P.min(0) + P.max(0))):
        r = float(np.sqrt(((P - c) ** 2).sum(1).max()))
        if best is None or r < best[1]:
            best = (c, r)
    c, r = best
    return c, r * (1 + 1e-12) + 1e-12  # rounding of the norm must not shrink it


def _box_pieces(lo, hi, keep=None):
    """Spheres through the corners of the sub-boxes of [lo, hi] (sides ≤ BOX_PIECE); ``keep(blo, bhi)`` may drop
    sub-boxes that miss the shape."""
    n = np.maximum(1, np.ceil((hi - lo) / BOX_PIECE).astype(int))
    step = (hi - lo) / n
    out = []
    for i in range(n[0]):
        for j in range(n[1]):
            for k in range(n[2]):
                blo = lo + step * np.array([i, j, k])
                bhi = blo + step
                if keep is None or keep(blo, bhi):
                    out.append((0.5 * (blo + bhi), float(np.linalg.norm(0.5 * (bhi - blo))) * (1 + 1e-12)))
    return out


def sphere_cover(geom, n_mesh=MESH_SPHERES):
    """Spheres (centres k × 3, radii k) in the geometry's own frame whose union holds the geometry."""
    import coal
    if isinstance(geom, coal.BVHModelBase):
        P = _split_triangles(*_mesh_arrays(geom))  # t × 3 corners × 3
        lab = _cluster(P.mean(1), n_mesh)
        S = [_enclosing(P[lab == c].reshape(-1, 3)) for c in np.unique(lab)]
    elif isinstance(geom, coal.Sphere):
        S = [(np.zeros(3), float(geom.radius) * (1 + 1e-12))]
    elif isinstance(geom, coal.Box):
        h = np.asarray(geom.halfSide, float)
        S = _box_pieces(-h, h)
    elif isinstance(geom, coal.Cylinder):
        r, hl = float(geom.radius), float(geom.halfLength)

        def meets_disc(blo, bhi):  # the sub-box's closest point to the axis is inside the radius
            return np.linalg.norm(np.clip(0.0, blo[:2], bhi[:2])) <= r
        S = _box_pieces(np.array([-r, -r, -hl]), np.array([r, r, hl]), meets_disc)
    else:  # any other shape lies in its local AABB
        geom.computeLocalAABB()
        S = _box_pieces(np.asarray(geom.aabb_local.min_, float), np.asarray(geom.aabb_local.max_, float))
    return np.array([c for c, _ in S], float).reshape(-1, 3), np.array([r for _, r in S], float)


def cover_encloses(geom, centres, radii, n_inside=0) -> bool:
    """Independent check of a cover: every vertex of a mesh (the corners of a box, points of a cylinder) lies
    in some sphere. Used by the tests; the construction is the proof."""
    import coal
    if isinstance(geom, coal.BVHModelBase):
        P = _mesh_arrays(geom)[0]
    elif isinstance(geom, coal.Box):
        h = np.asarray(geom.halfSide, float)
        g = np.linspace(-1, 1, 7)
        P = np.array([[x, y, z] for x in g for y in g for z in g]) * h
    elif isinstance(geom, coal.Cylinder):
        r, hl = float(geom.radius), float(geom.halfLength)
        a = np.linspace(0, 2 * np.pi, 64, endpoint=False)
        P = np.array([[rr * np.cos(t), rr * np.sin(t), z] for rr in (0, r / 2, r) for t in a
                      for z in np.linspace(-hl, hl, 5)])
    else:
        return True
    d = np.linalg.norm(P[:, None] - centres[None], axis=2) - radii[None]
    return bool(np.all(d.min(1) <= 0.0))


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
                                   [(list(r[1]), r[3].tolist(), round(r[4], 12)) for r in rows])).encode())
        self.path = cache_root(cache_dir) / f"certificates_{cell.hash}_{key.hexdigest()[:12]}.npz"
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
        try:
            with np.load(self.path) as z:
                disk = z["states"]
            if disk.shape == self.states.shape and disk.dtype == np.int8 and disk.max(initial=0) <= 2:
                self.states[:] = np.where(self.states == 0, disk, self.states)
        except FileNotFoundError:
            pass
        except Exception:  # a damaged cache is recomputed, not trusted
            pass
        self._publish()

    def save(self):
        """Merge this process's cells into the cache file (atomically)."""
        if not self._unsaved:
            return
        self._load()
        buf = io.BytesIO()
        np.savez_compressed(buf, states=self.states, names=np.array(self.names))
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


_REVOLUTE = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"}


class FilteredChecker(CollisionChecker):
    """:class:`CollisionChecker` with the exact filter in front of :meth:`in_collision` (same verdicts)."""

    def __init__(self, cell, cache_dir=None, lazy=False):
        super().__init__(cell)
        from . import filter_kernels as fk
        self._kern = fk
        pin, gos = self._pin, cell.mesh_model.geometryObjects
        ng = len(gos)
        self.geom_joint = np.array([go.parentJoint for go in gos], np.int64)
        centres, radii, start, end, reach = [], [], [], [], []
        groups, geo_g = [], []  # (centre, radius, first sphere, end sphere); per geometry its group range
        self.box_of = np.full(ng, -1, np.int64)
        boxes = []
        import coal
        for g, go in enumerate(gos):
            M, geom = go.placement, go.geometry
            box = None
            if isinstance(geom, coal.Box):  # boxes are tested as boxes (exact)
                box = np.asarray(geom.halfSide, float)
            elif g in cell.static_geoms and isinstance(geom, coal.Cylinder):  # a fixed cylinder: its box
                box = np.array([geom.radius, geom.radius, geom.halfLength], float)
            if box is not None:
                self.box_of[g] = len(boxes)
                boxes.append((M.rotation, M.translation, box))  # in the joint's frame
                C, r = np.asarray(M.translation, float)[None], np.array([float(np.linalg.norm(box))])
            else:
                C, r = sphere_cover(geom)
                C = C @ M.rotation.T + M.translation  # into the joint's frame
                lab = _cluster(C, GROUPS) if len(r) > GROUPS else np.zeros(len(r), int)
                order = np.argsort(lab, kind="stable")  # spheres of a group contiguous
                C, r, lab = C[order], r[order], lab[order]
                for h in np.unique(lab):
                    m = lab == h
                    gc = C[m].mean(0)
                    groups.append((gc, float(np.max(np.linalg.norm(C[m] - gc, axis=1) + r[m])) * (1 + 1e-12),
                                   sum(len(x) for x in radii) + int(np.flatnonzero(m)[0]),
                                   sum(len(x) for x in radii) + int(np.flatnonzero(m)[-1]) + 1))
            geo_g.append((geo_g[-1][1] if geo_g else 0, len(groups)))
            start.append(sum(len(x) for x in radii))
            centres.append(C)
            radii.append(r)
            end.append(start[-1] + len(r))
            reach.append(float(np.max(np.linalg.norm(C, axis=1) + r)))
        self.sph_c, self.sph_r = np.vstack(centres), np.concatenate(radii)
        self.grp_c = np.array([g[0] for g in groups], float).reshape(-1, 3)
        self.grp_r = np.array([g[1] for g in groups], float)
        self.grp_start = np.array([g[2] for g in groups], np.int64)
        self.grp_end = np.array([g[3] for g in groups], np.int64)
        self.geo_g0 = np.array([g[0] for g in geo_g], np.int64)
        self.geo_g1 = np.array([g[1] for g in geo_g], np.int64)
        self.sph_start, self.sph_end = np.array(start, np.int64), np.array(end, np.int64)
        self.covers = {g: (centres[g], radii[g]) for g in range(ng) if self.box_of[g] < 0}
        self.bs_c = np.empty((ng, 3))
        self.bs_r = np.empty(ng)
        for g in range(ng):  # bounding sphere of the cover (of a box: the sphere through its corners)
            c, R = centres[g], radii[g]
            mid = 0.5 * ((c - R[:, None]).min(0) + (c + R[:, None]).max(0))
            self.bs_c[g], self.bs_r[g] = mid, float(np.max(np.linalg.norm(c - mid, axis=1) + R)) * (1 + 1e-12)
        self.box_R = np.array([b[0] for b in boxes], float).reshape(-1, 3, 3)
        self.box_t = np.array([b[1] for b in boxes], float).reshape(-1, 3)
        self.box_h = np.array([b[2] for b in boxes], float).reshape(-1, 3)
        self.pa = np.array([a for a, _ in self.pairs], np.int64)
        self.pb = np.array([b for _, b in self.pairs], np.int64)
        self.certs = Certificates(cell, self, self.pairs, reach, cache_dir, lazy)
        atexit.register(_save_certificates, weakref.ref(self.certs))
        self._pack()
        self._clearance_data = tuple(np.ascontiguousarray(x, dt) for x, dt in (
            (self._sphere_joint, np.int64), (self._sphere_centre, float), (self._env_sphere, np.int64),
            (self._env_radius, float), (self._env_lo, float), (self._env_hi, float)))
        self._keep_paying_tables()
        self.flagged_states = 0  # states that needed coal on some pair
        self.flagged_pairs = 0

    def _keep_paying_tables(self, samples=TABLE_SAMPLES):
        """Use a table only for pairs the spheres often fail to separate although they are apart: on ``samples``
        seeded uniform states, with the tables off, count per pair "flagged but free" (coal). Proving cells
        costs ~10–100 µs each, so a table must save coal calls often to pay (UR5: base–upper arm, upper
        arm–pedestal, forearm–wrist 2 and a few more out of 22 candidates)."""
        ptab = self._I[self._LI[1 + 7]:self._LI[1 + 8]]  # I's part 8: the pair -> table map
        assert len(ptab) == len(self.pairs)
        cand = ptab.copy()
        ptab[:] = -1
        free = np.zeros(len(self.pairs), int)
        pin, cell = self._pin, self.cell
        for q in np.random.default_rng(0).uniform(cell.lower, cell.upper, (samples, self.model.nq)):
            nf, _ = self.flag(q)
            if not nf:
                continue
            pin.updateGeometryPlacements(self.model, self.data, cell.mesh_model, self.mesh_data, q)
            for k in self._flagged[:nf].tolist():
                if cand[k] >= 0 and not pin.computeCollision(cell.mesh_model, self.mesh_data, k):
                    free[k] += 1
        keep = (cand >= 0) & (free >= TABLE_PAYS * samples)
        ptab[keep] = cand[keep]
        self.certs.tab_of_pair[:] = np.where(keep, cand, -1)
        self.tables_used = [self.certs.names[t] for t in cand[keep]]

    def _pack(self):
        """Lay the kernel's arrays out as filter_kernels.check_packed reads them."""
        nj, ng, np_ = self.model.njoints, len(self.geom_joint), len(self.pairs)
        if self._chain is not None:
            parents, iq, PR, Pt, K, _ = self._chain
            axis = np.array([[k[2, 1], k[0, 2], k[1, 0]] for k in K], float)
        else:  # joint transforms from pinocchio (see flag)
            parents, iq = [-1] * (nj - 1), [0] * (nj - 1)
            PR, Pt, axis = np.zeros((nj - 1, 3, 3)), np.zeros((nj - 1, 3)), np.zeros((nj - 1, 3))
        c = self.certs
        floats = [PR, Pt, axis, self.bs_c, self.bs_r, self.sph_c, self.sph_r, self.box_R, self.box_t, self.box_h,
                  c.lo1, c.lo2, c.w, [MARGIN], self.grp_c, self.grp_r]
        ints = [parents, iq, self.geom_joint, self.sph_start, self.sph_end, self.box_of, self.pa, self.pb,
                c.tab_of_pair, c.j1, c.j2, c.n1, c.n2, c.off, self.grp_start, self.grp_end, self.geo_g0,
                self.geo_g1]
        nb, ns = len(self.box_h), len(self.sph_r)
        scratch = [nj * 9, nj * 3, ns * 3, nb * 9, nb * 3, len(self.grp_r) * 3, ng * 3, 24]
        iscratch = [ng, np_, np_, np_]

        def flat(parts, dtype):
            parts = [np.asarray(x, dtype).ravel() for x in parts]
            return (np.concatenate(parts) if parts else np.zeros(0, dtype),
                    np.concatenate([[0], np.cumsum([len(x) for x in parts])]).astype(np.int64))
        self._F, self._LF = flat(floats, float)
        self._I, self._LI = flat(ints, np.int64)
        self._S, self._LS = np.zeros(sum(scratch)), np.concatenate([[0], np.cumsum(scratch)]).astype(np.int64)
        self._SI = np.zeros(sum(iscratch), np.int64)
        self._LSI = np.concatenate([[0], np.cumsum(iscratch)]).astype(np.int64)
        self._Rt = self._S[:nj * 9].reshape(nj, 3, 3), self._S[nj * 9:nj * 12].reshape(nj, 3)
        L = self._LS  # fixed geometry (joint 0: its frame is the world) is placed once, here
        box_wR, box_wt = self._S[L[3]:L[4]].reshape(nb, 3, 3), self._S[L[4]:L[5]].reshape(nb, 3)
        bw = self._S[L[6]:L[7]].reshape(ng, 3)
        for g in np.flatnonzero(self.geom_joint == 0):
            bw[g] = self.bs_c[g]
            if self.box_of[g] >= 0:
                box_wR[self.box_of[g]], box_wt[self.box_of[g]] = self.box_R[self.box_of[g]], self.box_t[self.box_of[g]]
        self._flagged = self._SI[ng:ng + np_]
        self._upair, self._ucell = self._SI[ng + np_:ng + 2 * np_], self._SI[ng + 2 * np_:]

    def flag(self, q):
        """(number of flagged pairs, number of unknown certificate cells) at q; the pairs are in ``_flagged``,
        the cells in ``_upair`` / ``_ucell``."""
        if self._chain is None:
            R, t = self._Rt
            self._pin.forwardKinematics(self.model, self.data, q)
            R[0], t[0] = np.eye(3), 0.0
            for j in range(1, self.model.njoints):
                R[j], t[j] = self.data.oMi[j].rotation, self.data.oMi[j].translation
        return self._kern.check_packed(q, self._F, self._LF, self._I, self._LI, self._S, self._LS, self._SI,
                                       self._LSI, self.certs.kernel, self._chain is not None)

    def in_collision(self, q) -> bool:
        """Exact (the same verdict as :meth:`CollisionChecker.in_collision`): coal only on the flagged pairs."""
        self.checks += 1
        q = np.asarray(q, dtype=float)
        nf, nu = self.flag(q)
        return self._finish(q, nf, nu)

    def _finish(self, q, nf, nu) -> bool:
        """Prove the unknown certificate cells met at q, then run coal on the ``nf`` flagged pairs."""
        for u in range(nu):
            self.certs.prove(int(self._upair[u]), int(self._ucell[u]), q)
        if nf == 0:
            return False
        pin = self._pin
        self.flagged_states += 1
        self.flagged_pairs += nf
        cell = self.cell
        pin.updateGeometryPlacements(self.model, self.data, cell.hull_model, self.hull_data, q)
        meshes_placed = False
        for k in self._flagged[:nf].tolist():
            if pin.computeCollision(cell.hull_model, self.hull_data, k):
                if not meshes_placed:  # (the joint placements of data are those of q)
                    pin.updateGeometryPlacements(self.model, self.data, cell.mesh_model, self.mesh_data)
                    meshes_placed = True
                if pin.computeCollision(cell.mesh_model, self.mesh_data, k):
                    return True
        return False

    def _clearance_bounds(self, Q):
        """The same bounds as the exact checker's, compiled (FK, bounding spheres against the obstacles' AABBs,
        the order): the `clearance` objective asks for them on every motion it costs."""
        if self._chain is None:
            return super()._clearance_bounds(Q)
        return self._kern.clearance_bounds(Q, self._F, self._LF, self._I, self._LI, self._S, self._LS,
                                           *self._clearance_data, self.FK_SLACK)

    def motion_in_collision(self, a, b, n) -> bool:
        """OMPL's DiscreteMotionValidator in one call: ``b``, then the interior states ``a + (b − a)·k/n`` in its
        order, up to the first in collision; the kernel runs through the states that need no Python."""
        Q = _motion_states(np.asarray(a, float), np.asarray(b, float), int(n))
        kern, i = self._kern, 0
        while True:
            i, nf, nu = kern.motion_scan(Q, i, self._F, self._LF, self._I, self._LI, self._S, self._LS, self._SI,
                                         self._LSI, self.certs.kernel, self._chain is not None)
            if i < 0:
                self.checks += len(Q)
                return False
            if self._chain is None:  # (no compiled FK: per state, as in_collision)
                return any(self.in_collision(q) for q in Q)
            if self._finish(Q[i], nf, nu):
                self.checks += i + 1
                return True
            i += 1


_ORDERS: dict = {}


def ompl_order(n: int) -> np.ndarray:
    """Fractions k/n of the interior states OMPL's DiscreteMotionValidator checks, in its order: a FIFO queue of
    index ranges, starting with [1, n − 1], each range's midpoint first, then its two halves."""
    if n not in _ORDERS:
        out, queue, head = [], [(1, n - 1)] if n >= 2 else [], 0
        while head < len(queue):
            lo, hi = queue[head]
            head += 1
            mid = (lo + hi) // 2
            out.append(mid / n)  # (double) mid / (double) nd, as OMPL
            if lo < mid:
                queue.append((lo, mid - 1))
            if hi > mid:
                queue.append((mid + 1, hi))
        _ORDERS[n] = np.array(out, float)
    return _ORDERS[n]


def _motion_states(a, b, n):
    t = ompl_order(n)
    Q = np.empty((len(t) + 1, len(a)))
    Q[0] = b  # OMPL checks the end state first
    Q[1:] = a + (b - a) * t[:, None]  # RealVectorStateSpace::interpolate: from + (to − from)·t
    return Q


# Planners that call checkMotion(s1, s2, lastValid): the ompl 2.0.1 bindings forward that call to a Python
# validator's two-argument checkMotion and never fill lastValid, which changes these planners (docs/performance.md).
USES_LAST_VALID = frozenset({"KPIECE1", "LBKPIECE1", "BKPIECE1"})


def motion_validator(si, checker: FilteredChecker, count=None):
    """A Python MotionValidator making one :meth:`FilteredChecker.motion_in_collision` call per motion, with the
    same verdicts as OMPL's DiscreteMotionValidator (same states, same order). ``count(n)`` is told the number of
    states OMPL's validator would have checked (up to the first in collision): the attempt's effort stays the
    same (``weights.phi4: checks``)."""
    from ompl import base as ob
    space, nq = si.getStateSpace(), checker.model.nq

    class PerMotion(ob.MotionValidator):
        def checkMotion(self, s1, s2, *_):
            before = checker.checks
            hit = checker.motion_in_collision(s1[0:nq], s2[0:nq], space.validSegmentCount(s1, s2))
            if count is not None:
                count(checker.checks - before)
            return not hit
    return PerMotion(si)


def _save_certificates(ref):
    certs = ref()
    if certs is not None:
        try:
            certs.save()
        except OSError:
            pass  # a read-only cache costs the next run time, not correctness


CHECKERS = {"exact": CollisionChecker, "filtered": FilteredChecker}


def has_tables(cell, cache_dir=None) -> bool:
    """Certificate tables of this cell are in the cache (written by :func:`prepare`, or shipped with the cell)."""
    return any(cache_root(cache_dir).glob(f"certificates_{cell.hash}_*.npz"))


def make_checker(cell, kind: str = "filtered"):
    """The collision checker named by ``planning.checker``. ``filtered`` is the filter where it pays: where the
    cell's certificate tables exist; without them it would be slower than coal alone (the pairs they clear go
    to coal in most states: RRTConnect + length 33.5 vs 30.0 ms per attempt), so it is the exact checker,
    which gives the same verdicts."""
    if kind == "filtered" and has_tables(cell):
        checker = FilteredChecker(cell)
        if checker.certs.path.is_file():  # (not tables of another code version)
            return checker
    return CollisionChecker(cell) if kind == "filtered" else CHECKERS[kind](cell)


# When the certificate tables pay (measured with benchmarks/bench_filter.py on the UR5 cell): filling them costs
# ~35 CPU s (1.19 M cells), serially on the driver, while the workers wait; with them an attempt costs
# TABLE_SAVING less CPU than with the exact checker (RRTConnect + length, the cheapest pair: 30.9 -> 17.5 ms;
# others save 20-40 ms). On W cores they pay from W · FILL_CPU / TABLE_SAVING attempts (2 cores: ~5400; the
# default sweep, 3780, stays exact on a fresh machine, thesis_bin fills them).
FILL_CPU = 35.0  # s, estimate (the cell's tables are only known after building the covers, ~1 s)
TABLE_SAVING = 13e-3  # s per attempt


def prepare(cell, n_attempts: int, checker: str = "filtered", cache_dir=None, workers: int | None = None) -> dict:
    """Driver side, once per run, before any worker plans: fill the certificate tables of ``cell`` when a run
    of ``n_attempts`` attempts on ``workers`` parallel workers (default: this machine's cores) saves more wall
    time than filling them costs; this also compiles the kernel once (numba's cache), so that the workers only
    load it. The tables land in ``cache_root()`` as ``certificates_<cell hash>_<key>.npz``; a worker uses the
    filter only where they exist (:func:`make_checker`). Returns what it did."""
    workers = workers or os.cpu_count() or 1
    if checker != "filtered" or n_attempts * TABLE_SAVING <= workers * FILL_CPU:
        return {"tables": "not worth filling" if checker == "filtered" else "not used"}
    t0 = time.process_time()
    c = FilteredChecker(cell, cache_dir).certs
    used = c.tab_of_pair[c.tab_of_pair >= 0]
    todo = sum(int((c.states[c.off[t]:c.off[t] + c.n1[t] * c.n2[t]] == 0).sum()) for t in used)
    if todo or not c.path.is_file():
        c.fill()
    return {"tables": "filled" if todo else "complete", "cells": todo, "cpu_s": round(time.process_time() - t0, 1)}
