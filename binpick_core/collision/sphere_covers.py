"""Sphere covers of a geometry, enclosing it by construction (the exact filter's first test,
binpick_core/collision/exact_filter.py): a mesh's triangles are cut into small pieces, grouped, and each group's sphere
holds its pieces' corners (a sphere holding a triangle's three corners holds the triangle: both are convex); a
box, cylinder or any other shape is cut into sub-boxes, each inside the sphere through its corners."""

from __future__ import annotations

import numpy as np

MESH_SPHERES = 64  # spheres per mesh cover
MAX_EDGE = 0.01  # m, mesh triangles are cut into pieces with edges at most this long before grouping
BOX_PIECE = 0.03  # m, largest side of the sub-boxes a primitive is cut into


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
    from scipy.spatial import cKDTree  # (here: scipy.spatial takes a second to import, a dry run needs none of it)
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
