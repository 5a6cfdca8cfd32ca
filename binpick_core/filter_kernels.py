"""Compiled kernels of the exact collision filter (binpick_core/exact_filter.py): chain FK and the per-pair tests.

numba, cached on disk (``cache=True``): compiled once per machine (≈ seconds), then loaded in well under a second
by every worker. The kernels only ever *clear* a pair when a conservative test proves it apart; every other pair is
returned to the exact checker, so a bug here can cost time, never a verdict that the exact checker would not give —
as long as the tests are conservative, which tests/test_exact_filter.py checks against coal.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, fastmath=False)
def chain_fk(q, parents, iq, PR, Pt, axis, R, t):
    """World rotation ``R[j]`` and origin ``t[j]`` of every joint of a chain of revolute joints (j = 0: world)."""
    nj = R.shape[0]
    for a in range(3):
        for b in range(3):
            R[0, a, b] = 1.0 if a == b else 0.0
        t[0, a] = 0.0
    loc = np.empty((3, 3))
    rot = np.empty((3, 3))
    for j in range(1, nj):
        p = parents[j - 1]
        ang = q[iq[j - 1]]
        c, s = np.cos(ang), np.sin(ang)
        x, y, z = axis[j - 1, 0], axis[j - 1, 1], axis[j - 1, 2]
        C = 1.0 - c
        rot[0, 0] = c + x * x * C
        rot[0, 1] = x * y * C - z * s
        rot[0, 2] = x * z * C + y * s
        rot[1, 0] = y * x * C + z * s
        rot[1, 1] = c + y * y * C
        rot[1, 2] = y * z * C - x * s
        rot[2, 0] = z * x * C - y * s
        rot[2, 1] = z * y * C + x * s
        rot[2, 2] = c + z * z * C
        for a in range(3):
            for b in range(3):
                loc[a, b] = PR[j - 1, a, 0] * rot[0, b] + PR[j - 1, a, 1] * rot[1, b] + PR[j - 1, a, 2] * rot[2, b]
        for a in range(3):
            t[j, a] = t[p, a] + R[p, a, 0] * Pt[j - 1, 0] + R[p, a, 1] * Pt[j - 1, 1] + R[p, a, 2] * Pt[j - 1, 2]
            for b in range(3):
                R[j, a, b] = R[p, a, 0] * loc[0, b] + R[p, a, 1] * loc[1, b] + R[p, a, 2] * loc[2, b]


@njit(cache=True, inline="always")
def _to_world(R, t, j, c, out):
    for a in range(3):
        out[a] = R[j, a, 0] * c[0] + R[j, a, 1] * c[1] + R[j, a, 2] * c[2] + t[j, a]


@njit(cache=True, inline="always")
def _spheres_apart(c1, r1, c2, r2, margin):
    r = r1 + r2 + margin
    d2 = 0.0
    for x in range(3):
        e = c1[x] - c2[x]
        d2 += e * e
    return d2 > r * r


@njit(cache=True, inline="always")
def _point_box_dist2(p, bR, bt, bh):
    """Squared distance from world point p to an oriented box (rotation bR, centre bt, half sides bh)."""
    d2 = 0.0
    for a in range(3):
        u = (p[0] - bt[0]) * bR[0, a] + (p[1] - bt[1]) * bR[1, a] + (p[2] - bt[2]) * bR[2, a]
        e = abs(u) - bh[a]
        if e > 0.0:
            d2 += e * e
    return d2


@njit(cache=True, inline="always")
def _boxes_apart(Ra, ta, ha, Rb, tb, hb, margin, C, A, T):
    """Separating-axis test of two oriented boxes, apart by more than ``margin`` along some axis (exact for boxes:
    two boxes apart always have a separating axis among these 15). C, A, T: scratch."""
    for i in range(3):
        T[i] = (tb[0] - ta[0]) * Ra[0, i] + (tb[1] - ta[1]) * Ra[1, i] + (tb[2] - ta[2]) * Ra[2, i]
        for j in range(3):
            C[i, j] = Ra[0, i] * Rb[0, j] + Ra[1, i] * Rb[1, j] + Ra[2, i] * Rb[2, j]
            A[i, j] = abs(C[i, j]) + 1e-12
    for i in range(3):  # a's axes
        rb = hb[0] * A[i, 0] + hb[1] * A[i, 1] + hb[2] * A[i, 2]
        if abs(T[i]) > ha[i] + rb + margin:
            return True
    for j in range(3):  # b's axes
        ra = ha[0] * A[0, j] + ha[1] * A[1, j] + ha[2] * A[2, j]
        if abs(T[0] * C[0, j] + T[1] * C[1, j] + T[2] * C[2, j]) > ra + hb[j] + margin:
            return True
    for i in range(3):  # cross products a_i × b_j (not unit: the margin scales with their length)
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            ra = ha[i1] * A[i2, j] + ha[i2] * A[i1, j]
            rb = hb[j1] * A[i, j2] + hb[j2] * A[i, j1]
            proj = abs(T[i2] * C[i1, j] - T[i1] * C[i2, j])
            s2 = 1.0 - C[i, j] * C[i, j]
            if s2 > 1e-9 and proj > ra + rb + margin * np.sqrt(s2):
                return True
    return False


@njit(cache=True)
def flag_pairs(q, R, t, geom_joint, bs_c, bs_r, sph_start, sph_end, sph_c, sph_r, box_of, box_R, box_t, box_h,
               pa, pb, ptab, tab_j1, tab_j2, tab_lo1, tab_lo2, tab_w, tab_n1, tab_n2, tab_off, tables, margin,
               sph_w, sph_done, box_wR, box_wt, flagged, unknown_pair, unknown_cell,
               grp_c, grp_r, grp_start, grp_end, geo_g0, geo_g1, grp_w):
    """Indices (into the active pairs) of the pairs no cheap test proves apart at q, and the certificate cells
    consulted but not yet computed. Returns (number flagged, number unknown); results in ``flagged`` etc.

    A geometry is a box (``box_of[g]`` ≥ 0; its box in its joint's frame) or a cover of spheres in groups
    (``geo_g0[g]:geo_g1[g]``, each group's sphere holding its spheres ``grp_start:grp_end``). Tests, cheapest
    first, each a proof of separation by more than ``margin``: the pair's bounding spheres, the certificate table
    of the pair's two joints, then the exact pair test: box–box (separating axes), spheres–box, spheres–spheres."""
    ng = geom_joint.shape[0]
    pw = np.empty(3)
    bw = np.empty((ng, 3))
    sC, sA, sT = np.empty((3, 3)), np.empty((3, 3)), np.empty(3)
    for g in range(ng):
        _to_world(R, t, geom_joint[g], bs_c[g], pw)
        bw[g, 0], bw[g, 1], bw[g, 2] = pw[0], pw[1], pw[2]
        sph_done[g] = 0
        bi = box_of[g]
        if bi >= 0:
            j = geom_joint[g]
            _to_world(R, t, j, box_t[bi], pw)
            for x in range(3):
                box_wt[bi, x] = pw[x]
                for y in range(3):
                    box_wR[bi, x, y] = R[j, x, 0] * box_R[bi, 0, y] + R[j, x, 1] * box_R[bi, 1, y] + R[j, x, 2] * box_R[bi, 2, y]
    nf = 0
    nu = 0
    for k in range(pa.shape[0]):
        a, b = pa[k], pb[k]
        if box_of[a] >= 0 and box_of[b] < 0:  # keep a box on b's side
            a, b = b, a
        # 1. bounding spheres (a's against b's box when b is one)
        if box_of[b] >= 0:
            bi = box_of[b]
            r = bs_r[a] + margin
            if _point_box_dist2(bw[a], box_wR[bi], box_wt[bi], box_h[bi]) > r * r:
                continue
        else:
            r = bs_r[a] + bs_r[b] + margin
            d2 = 0.0
            for x in range(3):
                e = bw[a, x] - bw[b, x]
                d2 += e * e
            if d2 > r * r:
                continue
        # 2. certificate table
        ti = ptab[k]
        if ti >= 0:
            i1 = int(np.floor((q[tab_j1[ti]] - tab_lo1[ti]) / tab_w[ti]))
            i2 = 0
            ok = 0 <= i1 < tab_n1[ti]
            if tab_j2[ti] >= 0:
                i2 = int(np.floor((q[tab_j2[ti]] - tab_lo2[ti]) / tab_w[ti]))
                ok = ok and 0 <= i2 < tab_n2[ti]
            if ok:
                cell = i1 * tab_n2[ti] + i2
                state = tables[tab_off[ti] + cell]
                if state == 1:
                    continue
                if state == 0 and nu < unknown_pair.shape[0]:
                    unknown_pair[nu] = k
                    unknown_cell[nu] = cell
                    nu += 1
        # 3. the pair's exact representation
        if box_of[a] >= 0:  # both boxes
            ia, ib = box_of[a], box_of[b]
            if _boxes_apart(box_wR[ia], box_wt[ia], box_h[ia], box_wR[ib], box_wt[ib], box_h[ib], margin,
                            sC, sA, sT):
                continue
            flagged[nf] = k
            nf += 1
            continue
        for g in (a, b):  # world centres of the covers' groups and spheres, once per state
            if sph_done[g] == 0 and box_of[g] < 0:
                for h in range(geo_g0[g], geo_g1[g]):
                    _to_world(R, t, geom_joint[g], grp_c[h], pw)
                    grp_w[h, 0], grp_w[h, 1], grp_w[h, 2] = pw[0], pw[1], pw[2]
                for s in range(sph_start[g], sph_end[g]):
                    _to_world(R, t, geom_joint[g], sph_c[s], pw)
                    sph_w[s, 0], sph_w[s, 1], sph_w[s, 2] = pw[0], pw[1], pw[2]
                sph_done[g] = 1
        apart = True
        if box_of[b] >= 0:
            bi = box_of[b]
            for h in range(geo_g0[a], geo_g1[a]):
                r = grp_r[h] + margin
                if _point_box_dist2(grp_w[h], box_wR[bi], box_wt[bi], box_h[bi]) > r * r:
                    continue
                for s in range(grp_start[h], grp_end[h]):
                    r = sph_r[s] + margin
                    if _point_box_dist2(sph_w[s], box_wR[bi], box_wt[bi], box_h[bi]) <= r * r:
                        apart = False
                        break
                if not apart:
                    break
        else:
            for h in range(geo_g0[a], geo_g1[a]):
                if _spheres_apart(grp_w[h], grp_r[h], bw[b], bs_r[b], margin):
                    continue
                for e in range(geo_g0[b], geo_g1[b]):
                    if _spheres_apart(grp_w[h], grp_r[h], grp_w[e], grp_r[e], margin):
                        continue
                    for s in range(grp_start[h], grp_end[h]):
                        if _spheres_apart(sph_w[s], sph_r[s], grp_w[e], grp_r[e], margin):
                            continue
                        for u in range(grp_start[e], grp_end[e]):
                            if not _spheres_apart(sph_w[s], sph_r[s], sph_w[u], sph_r[u], margin):
                                apart = False
                                break
                        if not apart:
                            break
                    if not apart:
                        break
                if not apart:
                    break
        if apart:
            continue
        flagged[nf] = k
        nf += 1
    return nf, nu


@njit(cache=True)
def _part(X, L, i):
    return X[L[i]:L[i + 1]]


@njit(cache=True)
def check_packed(q, F, LF, I, LI, S, LS, SI, LSI, tables):
    """:func:`chain_fk` + :func:`flag_pairs` in one call on packed arrays (numba's call overhead grows with the
    number of array arguments: ~35 separate ones cost ~8 µs, more than the tests). The layout is built by
    ``exact_filter.FilteredChecker._pack``: F/I constant floats/ints, S/SI scratch, L* the offsets of each part."""
    nj = LI[1] - LI[0] + 1  # parents has nj - 1 entries
    ng = LI[3] - LI[2]
    nb = (LF[9] - LF[8]) // 3
    ns = LF[7] - LF[6]
    nh = LF[16] - LF[15]
    parents, iq = _part(I, LI, 0), _part(I, LI, 1)
    PR = _part(F, LF, 0).reshape((nj - 1, 3, 3))
    Pt = _part(F, LF, 1).reshape((nj - 1, 3))
    axis = _part(F, LF, 2).reshape((nj - 1, 3))
    R = _part(S, LS, 0).reshape((nj, 3, 3))
    t = _part(S, LS, 1).reshape((nj, 3))
    if parents.shape[0] > 0 and parents[0] >= 0:  # (parents[0] = -1: joint transforms given in R, t)
        chain_fk(q, parents, iq, PR, Pt, axis, R, t)
    return flag_pairs(q, R, t, _part(I, LI, 2), _part(F, LF, 3).reshape((ng, 3)), _part(F, LF, 4),
                      _part(I, LI, 3), _part(I, LI, 4), _part(F, LF, 5).reshape((ns, 3)), _part(F, LF, 6),
                      _part(I, LI, 5), _part(F, LF, 7).reshape((nb, 3, 3)), _part(F, LF, 8).reshape((nb, 3)),
                      _part(F, LF, 9).reshape((nb, 3)), _part(I, LI, 6), _part(I, LI, 7), _part(I, LI, 8),
                      _part(I, LI, 9), _part(I, LI, 10), _part(F, LF, 10), _part(F, LF, 11), _part(F, LF, 12),
                      _part(I, LI, 11), _part(I, LI, 12), _part(I, LI, 13), tables, F[LF[13]],
                      _part(S, LS, 2).reshape((ns, 3)), _part(SI, LSI, 0), _part(S, LS, 3).reshape((nb, 3, 3)),
                      _part(S, LS, 4).reshape((nb, 3)), _part(SI, LSI, 1), _part(SI, LSI, 2), _part(SI, LSI, 3),
                      _part(F, LF, 14).reshape((nh, 3)), _part(F, LF, 15), _part(I, LI, 14), _part(I, LI, 15),
                      _part(I, LI, 16), _part(I, LI, 17), _part(S, LS, 5).reshape((nh, 3)))
