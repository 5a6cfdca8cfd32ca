"""Compiled kernel of the exact collision filter (binpick_core/collision/exact_filter.py): chain FK and the per-pair tests.

numba, cached on disk in a folder that proves itself (binpick_core/collision/kernel_cache.py): compiled once per
machine (seconds), then loaded in a fraction of a second by every worker. The kernel only ever *clears* a pair when
a conservative test proves it apart; every other pair is handed back to coal, so the verdicts are coal's — as long
as the tests are conservative, which tests/test_exact_filter.py checks against coal on > 20k states.

All data comes in a few flat arrays (constants ``F``/``I``, scratch ``S``/``SI``) with the offsets of their parts
(``LF``, ``LI``, ``LS``, ``LSI``; laid out by ``FilteredChecker._pack``) and is indexed by hand: numba's call cost
grows with the number of array arguments (35 arrays: ~8 µs per call from Python), and so does taking views of a
packed array inside the kernel (~30 ns each).
"""

from __future__ import annotations

import numpy as np

from .kernel_cache import KERNELS


KERNELS.open()  # before numba may load any of the kernels below: the cache proves itself or is rebuilt
njit = KERNELS.njit

# parts of F (floats), I (ints), S (float scratch), SI (int scratch), in FilteredChecker._pack's order
F_PR, F_PT, F_AXIS, F_BS_C, F_BS_R, F_SPH_C, F_SPH_R, F_BOX_R, F_BOX_T, F_BOX_H, F_LO1, F_LO2, F_W, F_MARGIN, \
    F_GRP_C, F_GRP_R = range(16)
I_PARENTS, I_IQ, I_GJOINT, I_SPH_START, I_SPH_END, I_BOX_OF, I_PA, I_PB, I_PTAB, I_J1, I_J2, I_N1, I_N2, I_OFF, \
    I_GRP_START, I_GRP_END, I_GEO_G0, I_GEO_G1 = range(18)
S_R, S_T, S_SPH_W, S_BOX_WR, S_BOX_WT, S_GRP_W, S_BW, S_TMP = range(8)
SI_DONE, SI_FLAGGED, SI_UPAIR, SI_UCELL, SI_GDONE = range(5)
FIRST_BOUNDS = 64  # clearance_bounds orders this many of the smallest bounds


@njit(inline="always")
def _to_world(S, oR, ot, j, X, ox, out, oo):
    """out[oo:oo+3] = R_j · X[ox:ox+3] + t_j (R, t of joint j in S at oR, ot)."""
    r = oR + 9 * j
    for a in range(3):
        out[oo + a] = (S[r + 3 * a] * X[ox] + S[r + 3 * a + 1] * X[ox + 1] + S[r + 3 * a + 2] * X[ox + 2]
                       + S[ot + 3 * j + a])


@njit(inline="always")
def _spheres_apart(X, o1, r1, Y, o2, r2, margin):
    r = r1 + r2 + margin
    d0, d1, d2 = X[o1] - Y[o2], X[o1 + 1] - Y[o2 + 1], X[o1 + 2] - Y[o2 + 2]
    return d0 * d0 + d1 * d1 + d2 * d2 > r * r


@njit(inline="always")
def _point_box_dist2(X, op, S, oR, ot, F, oh):
    """Squared distance from point X[op:op+3] to the oriented box with rotation S[oR:oR+9] (row-major), centre
    S[ot:ot+3], half sides F[oh:oh+3]."""
    d2 = 0.0
    p0, p1, p2 = X[op] - S[ot], X[op + 1] - S[ot + 1], X[op + 2] - S[ot + 2]
    for a in range(3):
        u = p0 * S[oR + a] + p1 * S[oR + 3 + a] + p2 * S[oR + 6 + a]
        e = abs(u) - F[oh + a]
        if e > 0.0:
            d2 += e * e
    return d2


@njit(inline="always")
def _boxes_apart(S, oRa, ota, F, oha, oRb, otb, ohb, margin, W, ow):
    """Separating-axis test of two oriented boxes (rotations row-major in S, half sides in F): apart by more
    than ``margin`` along one of the 15 axes (exact for boxes). W[ow:ow+21]: scratch."""
    oC, oA, oT = ow, ow + 9, ow + 18
    for i in range(3):
        W[oT + i] = ((S[otb] - S[ota]) * S[oRa + i] + (S[otb + 1] - S[ota + 1]) * S[oRa + 3 + i]
                     + (S[otb + 2] - S[ota + 2]) * S[oRa + 6 + i])
        for j in range(3):
            c = S[oRa + i] * S[oRb + j] + S[oRa + 3 + i] * S[oRb + 3 + j] + S[oRa + 6 + i] * S[oRb + 6 + j]
            W[oC + 3 * i + j] = c
            W[oA + 3 * i + j] = abs(c) + 1e-12
    for i in range(3):  # a's axes
        rb = F[ohb] * W[oA + 3 * i] + F[ohb + 1] * W[oA + 3 * i + 1] + F[ohb + 2] * W[oA + 3 * i + 2]
        if abs(W[oT + i]) > F[oha + i] + rb + margin:
            return True
    for j in range(3):  # b's axes
        ra = F[oha] * W[oA + j] + F[oha + 1] * W[oA + 3 + j] + F[oha + 2] * W[oA + 6 + j]
        if abs(W[oT] * W[oC + j] + W[oT + 1] * W[oC + 3 + j] + W[oT + 2] * W[oC + 6 + j]) > ra + F[ohb + j] + margin:
            return True
    for i in range(3):  # cross products a_i × b_j (not unit: the margin scales with their length)
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            ra = F[oha + i1] * W[oA + 3 * i2 + j] + F[oha + i2] * W[oA + 3 * i1 + j]
            rb = F[ohb + j1] * W[oA + 3 * i + j2] + F[ohb + j2] * W[oA + 3 * i + j1]
            proj = abs(W[oT + i2] * W[oC + 3 * i1 + j] - W[oT + i1] * W[oC + 3 * i2 + j])
            s2 = 1.0 - W[oC + 3 * i + j] * W[oC + 3 * i + j]
            if s2 > 1e-9 and proj > ra + rb + margin * np.sqrt(s2):
                return True
    return False


@njit()
def chain_fk(q, F, LF, I, LI, S, LS):
    """World rotation and origin of every joint of a chain of revolute joints (joint 0: the world) into S."""
    nj = LI[I_PARENTS + 1] - LI[I_PARENTS] + 1
    oR, ot = LS[S_R], LS[S_T]
    for a in range(9):
        S[oR + a] = 1.0 if a % 4 == 0 else 0.0
    for a in range(3):
        S[ot + a] = 0.0
    rot = np.empty(9)
    loc = np.empty(9)
    for j in range(1, nj):
        p = I[LI[I_PARENTS] + j - 1]
        ang = q[I[LI[I_IQ] + j - 1]]
        ax = LF[F_AXIS] + 3 * (j - 1)
        x, y, z = F[ax], F[ax + 1], F[ax + 2]
        c, s = np.cos(ang), np.sin(ang)
        C = 1.0 - c
        rot[0], rot[1], rot[2] = c + x * x * C, x * y * C - z * s, x * z * C + y * s
        rot[3], rot[4], rot[5] = y * x * C + z * s, c + y * y * C, y * z * C - x * s
        rot[6], rot[7], rot[8] = z * x * C - y * s, z * y * C + x * s, c + z * z * C
        pr = LF[F_PR] + 9 * (j - 1)
        for a in range(3):
            for b in range(3):
                loc[3 * a + b] = F[pr + 3 * a] * rot[b] + F[pr + 3 * a + 1] * rot[3 + b] + F[pr + 3 * a + 2] * rot[6 + b]
        pt = LF[F_PT] + 3 * (j - 1)
        rp, rj = oR + 9 * p, oR + 9 * j
        for a in range(3):
            S[ot + 3 * j + a] = (S[ot + 3 * p + a] + S[rp + 3 * a] * F[pt] + S[rp + 3 * a + 1] * F[pt + 1]
                                 + S[rp + 3 * a + 2] * F[pt + 2])
            for b in range(3):
                S[rj + 3 * a + b] = (S[rp + 3 * a] * loc[b] + S[rp + 3 * a + 1] * loc[3 + b]
                                     + S[rp + 3 * a + 2] * loc[6 + b])


@njit(inline="always")
def _place_group(F, LF, I, LI, S, LS, SI, LSI, g, h):
    """World centres of the spheres of group h of geometry g's cover, once per state (a state refines few)."""
    if SI[LSI[SI_GDONE] + h] == 0:
        j, oR, ot = I[LI[I_GJOINT] + g], LS[S_R], LS[S_T]
        for s in range(I[LI[I_GRP_START] + h], I[LI[I_GRP_END] + h]):
            _to_world(S, oR, ot, j, F, LF[F_SPH_C] + 3 * s, S, LS[S_SPH_W] + 3 * s)
        SI[LSI[SI_GDONE] + h] = 1


@njit()
def check_packed(q, F, LF, I, LI, S, LS, SI, LSI, tables, run_fk):
    """The pairs (indices into the active pairs, in SI's flagged part) no cheap test proves apart at q, and the
    certificate cells consulted but not yet computed (SI's upair/ucell parts). Returns (n flagged, n unknown).
    (One long function on purpose: numba compiles it into one loop nest with no call per pair or sphere.)

    A geometry is a box (box_of[g] ≥ 0, its box in its joint's frame) or a cover of spheres in groups (each
    group's sphere holds its spheres). Tests, cheapest first, each a proof of separation by more than the margin:
    the pair's bounding spheres (a bounding sphere against a box), the certificate table of the pair's joints,
    then box–box (separating axes), spheres–box or spheres–spheres (groups first)."""
    if run_fk:
        chain_fk(q, F, LF, I, LI, S, LS)
    ng = LI[I_GJOINT + 1] - LI[I_GJOINT]
    npairs = LI[I_PA + 1] - LI[I_PA]
    margin = F[LF[F_MARGIN]]
    oR, ot = LS[S_R], LS[S_T]
    oBW, oTMP = LS[S_BW], LS[S_TMP]
    gj, box_of = LI[I_GJOINT], LI[I_BOX_OF]
    oXR, oXt, oXh = LS[S_BOX_WR], LS[S_BOX_WT], LF[F_BOX_H]
    done, gdone = LSI[SI_DONE], LSI[SI_GDONE]
    # world bounding spheres and boxes of the moving geometry (fixed geometry was placed once by _pack)
    for g in range(ng):
        SI[done + g] = 0
        j = I[gj + g]
        if j == 0:
            continue
        _to_world(S, oR, ot, j, F, LF[F_BS_C] + 3 * g, S, oBW + 3 * g)
        bi = I[box_of + g]
        if bi >= 0:
            _to_world(S, oR, ot, j, F, LF[F_BOX_T] + 3 * bi, S, oXt + 3 * bi)
            r, br = oR + 9 * j, LF[F_BOX_R] + 9 * bi
            for x in range(3):
                for y in range(3):
                    S[oXR + 9 * bi + 3 * x + y] = (S[r + 3 * x] * F[br + y] + S[r + 3 * x + 1] * F[br + 3 + y]
                                                   + S[r + 3 * x + 2] * F[br + 6 + y])
    nf = 0
    nu = 0
    oBR = LF[F_BS_R]
    oSw, oSr = LS[S_SPH_W], LF[F_SPH_R]
    oGw, oGr, oGc = LS[S_GRP_W], LF[F_GRP_R], LF[F_GRP_C]
    oPA, oPB, oPT = LI[I_PA], LI[I_PB], LI[I_PTAB]  # (hoisted: the compiler cannot prove I and SI apart)
    for k in range(npairs):
        a, b = I[oPA + k], I[oPB + k]  # (a box, if any, is on b's side: FilteredChecker.__init__)
        ba, bb = I[box_of + a], I[box_of + b]
        # 1. bounding spheres (a's against b's box when b is one)
        if bb >= 0:
            r = F[oBR + a] + margin
            if _point_box_dist2(S, oBW + 3 * a, S, oXR + 9 * bb, oXt + 3 * bb, F, oXh + 3 * bb) > r * r:
                continue
        elif _spheres_apart(S, oBW + 3 * a, F[oBR + a], S, oBW + 3 * b, F[oBR + b], margin):
            continue
        # 2. certificate table
        ti = I[oPT + k]
        if ti >= 0:
            w = F[LF[F_W] + ti]
            i1 = int(np.floor((q[I[LI[I_J1] + ti]] - F[LF[F_LO1] + ti]) / w))
            n2 = I[LI[I_N2] + ti]
            ok = 0 <= i1 < I[LI[I_N1] + ti]
            i2 = 0
            if I[LI[I_J2] + ti] >= 0:
                i2 = int(np.floor((q[I[LI[I_J2] + ti]] - F[LF[F_LO2] + ti]) / w))
                ok = ok and 0 <= i2 < n2
            if ok:
                cell = i1 * n2 + i2
                state = tables[I[LI[I_OFF] + ti] + cell]
                if state == 1:
                    continue
                if state == 0 and nu < npairs:
                    SI[LSI[SI_UPAIR] + nu] = k
                    SI[LSI[SI_UCELL] + nu] = cell
                    nu += 1
        # 3. the pair's own representations
        if ba >= 0:  # two boxes
            if _boxes_apart(S, oXR + 9 * ba, oXt + 3 * ba, F, oXh + 3 * ba, oXR + 9 * bb, oXt + 3 * bb, oXh + 3 * bb,
                            margin, S, oTMP):
                continue
            SI[LSI[SI_FLAGGED] + nf] = k
            nf += 1
            continue
        for g in (a, b):  # world centres of the covers' groups, once per state (their spheres: when refined)
            if SI[done + g] == 0 and I[box_of + g] < 0:
                j = I[gj + g]
                for h in range(I[LI[I_GEO_G0] + g], I[LI[I_GEO_G1] + g]):
                    _to_world(S, oR, ot, j, F, oGc + 3 * h, S, oGw + 3 * h)
                    SI[gdone + h] = 0
                SI[done + g] = 1
        apart = True
        if bb >= 0:
            for h in range(I[LI[I_GEO_G0] + a], I[LI[I_GEO_G1] + a]):
                r = F[oGr + h] + margin
                if _point_box_dist2(S, oGw + 3 * h, S, oXR + 9 * bb, oXt + 3 * bb, F, oXh + 3 * bb) > r * r:
                    continue
                _place_group(F, LF, I, LI, S, LS, SI, LSI, a, h)
                for s in range(I[LI[I_GRP_START] + h], I[LI[I_GRP_END] + h]):
                    r = F[oSr + s] + margin
                    if _point_box_dist2(S, oSw + 3 * s, S, oXR + 9 * bb, oXt + 3 * bb, F, oXh + 3 * bb) <= r * r:
                        apart = False
                        break
                if not apart:
                    break
        else:
            for h in range(I[LI[I_GEO_G0] + a], I[LI[I_GEO_G1] + a]):
                if _spheres_apart(S, oGw + 3 * h, F[oGr + h], S, oBW + 3 * b, F[oBR + b], margin):
                    continue
                for e in range(I[LI[I_GEO_G0] + b], I[LI[I_GEO_G1] + b]):
                    if _spheres_apart(S, oGw + 3 * h, F[oGr + h], S, oGw + 3 * e, F[oGr + e], margin):
                        continue
                    _place_group(F, LF, I, LI, S, LS, SI, LSI, a, h)
                    _place_group(F, LF, I, LI, S, LS, SI, LSI, b, e)
                    for s in range(I[LI[I_GRP_START] + h], I[LI[I_GRP_END] + h]):
                        if _spheres_apart(S, oSw + 3 * s, F[oSr + s], S, oGw + 3 * e, F[oGr + e], margin):
                            continue
                        for u in range(I[LI[I_GRP_START] + e], I[LI[I_GRP_END] + e]):
                            if not _spheres_apart(S, oSw + 3 * s, F[oSr + s], S, oSw + 3 * u, F[oSr + u], margin):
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
        SI[LSI[SI_FLAGGED] + nf] = k
        nf += 1
    return nf, nu


@njit()
def motion_scan(Q, start, F, LF, I, LI, S, LS, SI, LSI, tables, run_fk):
    """:func:`check_packed` on the states Q[start:] in turn, up to the first that needs Python (coal on a flagged
    pair or a certificate to prove): (its index or -1, n flagged, n unknown)."""
    for i in range(start, Q.shape[0]):
        nf, nu = check_packed(Q[i], F, LF, I, LI, S, LS, SI, LSI, tables, run_fk)
        if nf > 0 or nu > 0:
            return i, nf, nu
    return -1, 0, 0


@njit()
def clearance_bounds(Q, F, LF, I, LI, S, LS, sph_joint, sph_centre, box_rotation, box_half, env_sphere, env_radius,
                     env_lo, env_hi, slack, box_slack):
    """CollisionChecker._clearance_bounds compiled: for every state of Q and robot–obstacle pair, the larger of
    |bounding sphere centre − obstacle AABB| − radius − slack and the distance of the geometry's box's world
    AABB to the obstacle's − box_slack (state-major), and the increasing order of the smallest (at least
    FIRST_BOUNDS of them, or all; the rest are all larger): a full sort was most of the time."""
    n, ns, ne = Q.shape[0], sph_joint.shape[0], env_sphere.shape[0]
    oR, ot = LS[S_R], LS[S_T]
    c = np.empty((ns, 3))
    e = np.zeros((ns, 3))
    bound = np.empty(n * ne)
    for i in range(n):
        chain_fk(Q[i], F, LF, I, LI, S, LS)
        for s in range(ns):
            j = sph_joint[s]
            _to_world(S, oR, ot, j, sph_centre[s], 0, c[s], 0)
            r = oR + 9 * j
            for a in range(3):  # half sides of the box's world AABB: Σ_b |(R_j · M)_ab|·h_b
                x = 0.0
                for b in range(3):
                    m = S[r + 3 * a] * box_rotation[s, 0, b] + S[r + 3 * a + 1] * box_rotation[s, 1, b] \
                        + S[r + 3 * a + 2] * box_rotation[s, 2, b]
                    x += abs(m) * box_half[s, b]
                e[s, a] = x
        for p in range(ne):
            g2 = 0.0
            b2 = 0.0
            sp = env_sphere[p]
            for a in range(3):
                x = c[sp, a]
                d = max(max(env_lo[p, a] - x, x - env_hi[p, a]), 0.0)
                g2 += d * d
                d = max(max(env_lo[p, a] - (x + e[sp, a]), (x - e[sp, a]) - env_hi[p, a]), 0.0)
                b2 += d * d
            bound[i * ne + p] = max(np.sqrt(g2) - env_radius[p] - slack, np.sqrt(b2) - box_slack)
    if bound.shape[0] <= FIRST_BOUNDS:
        return bound, np.argsort(bound)
    t = np.partition(bound, FIRST_BOUNDS)[FIRST_BOUNDS]  # the minimum search rarely needs more (~25 distances)
    first = np.flatnonzero(bound <= t)  # all of them: every other bound is larger (the loop goes on with those)
    return bound, first[np.argsort(bound[first])]
