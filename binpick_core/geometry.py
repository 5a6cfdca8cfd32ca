"""Rotations, quaternions and the rotation distance: the one home for the geometry that grasps, the map, the
ranking and placement share. Quaternions are (x, y, z, w) everywhere (as in ROS/Eigen storage order)."""

from __future__ import annotations

import numpy as np

from . import BinpickError


# ---- elementary rotations -------------------------------------------------------------------------------------
def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


# ---- URDF poses ----------------------------------------------------------------------------------------------
def rpy_matrix(rpy) -> np.ndarray:
    """URDF convention: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def pose_matrix(xyz=(0, 0, 0), rpy=(0, 0, 0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(rpy)
    T[:3, 3] = xyz
    return T


# ---- quaternions and the geodesic distance --------------------------------------------------------------------------------------------
def quat_to_matrix(q) -> np.ndarray:
    """(..., 4) quaternions (x, y, z, w), normalised here → (..., 3, 3) rotation matrices."""
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quat(R) -> np.ndarray:
    """(..., 3, 3) rotation matrices → (..., 4) unit quaternions (x, y, z, w), w ≥ 0 (Shepperd's method)."""
    R = np.asarray(R, float)
    shp = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    q = np.empty((len(R), 4))
    tr = R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2]
    diag = np.stack([R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], 1)
    k = np.where(tr > diag.max(1), 3, diag.argmax(1))
    for case in range(4):
        s = k == case
        if not s.any():
            continue
        m = R[s]
        if case == 3:
            t = np.sqrt(np.maximum(1.0 + tr[s], 1e-300)) * 2
            q[s] = np.stack([(m[:, 2, 1] - m[:, 1, 2]) / t, (m[:, 0, 2] - m[:, 2, 0]) / t,
                             (m[:, 1, 0] - m[:, 0, 1]) / t, 0.25 * t], 1)
        else:
            i, j, l = case, (case + 1) % 3, (case + 2) % 3
            t = np.sqrt(np.maximum(1.0 + m[:, i, i] - m[:, j, j] - m[:, l, l], 1e-300)) * 2
            v = np.empty((s.sum(), 4))
            v[:, i] = 0.25 * t
            v[:, j] = (m[:, j, i] + m[:, i, j]) / t
            v[:, l] = (m[:, l, i] + m[:, i, l]) / t
            v[:, 3] = (m[:, l, j] - m[:, j, l]) / t
            q[s] = v
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= np.where(q[:, 3:4] < 0, -1.0, 1.0)
    return q.reshape(shp + (4,))


def geodesic_distance(Ra, Rb) -> np.ndarray:
    """φ2 (Eq 8.8): the angle of ``Ra Rbᵀ``, i.e. ‖log(Ra Rbᵀ)‖ (2-norm), in [0, π]; broadcasts over leading axes.

    Computed as atan2(‖vee(M − Mᵀ)‖/2, (tr M − 1)/2) with M = Ra Rbᵀ, accurate near 0 and near π (arccos of
    the trace alone loses half the digits there)."""
    Ra, Rb = np.asarray(Ra, float), np.asarray(Rb, float)
    M = np.einsum("...ij,...kj->...ik", Ra, Rb)
    w = np.stack([M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]], -1)
    c = (M[..., 0, 0] + M[..., 1, 1] + M[..., 2, 2] - 1.0) / 2.0
    return np.arctan2(np.linalg.norm(w, axis=-1) / 2.0, c)


def quat_angle(qa, qb) -> np.ndarray:
    """The same angle from unit quaternions (x, y, z, w): 2·atan2(|vec(qa ⊗ qb⁻¹)|, |w(qa ⊗ qb⁻¹)|)."""
    qa, qb = np.asarray(qa, float), np.asarray(qb, float)
    ax, ay, az, aw = qa[..., 0], qa[..., 1], qa[..., 2], qa[..., 3]
    bx, by, bz, bw = qb[..., 0], qb[..., 1], qb[..., 2], qb[..., 3]
    w = ax * bx + ay * by + az * bz + aw * bw
    # vector part: b_w·a_v − a_w·b_v − a_v × b_v
    vx = bw * ax - aw * bx - (ay * bz - az * by)
    vy = bw * ay - aw * by - (az * bx - ax * bz)
    vz = bw * az - aw * bz - (ax * by - ay * bx)
    return 2.0 * np.arctan2(np.sqrt(vx * vx + vy * vy + vz * vz), np.abs(w))


# ---- Eq 8.1–8.3: grasps from one bin placement into another ----------------------------------------------------
def _bin_corners(b) -> np.ndarray:
    c = np.asarray(b.corners() if hasattr(b, "corners") else b, float)
    if c.shape != (4, 3) or not np.all(np.isfinite(c)):
        raise BinpickError("bin: give a BinSpec (or a Placement) or its 4 inner-bottom corners (4×3, "
                           f"counter-clockwise from (−w/2, −l/2)), got shape {c.shape}")
    return c


def bin_transform(old, new, tol: float | None = None) -> dict:
    """The transform carrying grasps given in the ``old`` bin placement into the ``new`` one (seed §8.2.1).
    ``old``/``new``: anything with ``.corners()`` (BinSpec, Placement) or the 4 × 3 inner-bottom corners in
    ``BinSpec.corners()``'s order (corner 0 → 1 is a short side).

    Eq 8.1: α is the signed angle from the old short side s_o to the new one s_n about the base z axis:
    cos α = s_o·s_n / (|s_o||s_n|) with the sign of (s_o × s_n)·z, computed as atan2 of both (exact near 0 and
    π). T2 = Rz(α) (pre-multiplied: about the base z axis); T1 = translation by p = mean over the corners k of
    (n_k − Rz(α)·o_k), the translation between corresponding corners, the same for every k when the bins have
    the same size. Eq 8.2: T = T1·T2. Returns alpha [rad], alpha_deg, p, T1, T2, T (4×4) and corner_residual
    = max_k |T o_k − n_k| [m]; with ``tol`` a residual beyond it (not the same bin moved in the plane) is refused."""
    co, cn = _bin_corners(old), _bin_corners(new)
    so, sn = co[1] - co[0], cn[1] - cn[0]
    if np.linalg.norm(so[:2]) < 1e-9 or np.linalg.norm(sn[:2]) < 1e-9:
        raise BinpickError("bin: the short side of a bin has zero length in the base xy plane")
    alpha = float(np.arctan2(so[0] * sn[1] - so[1] * sn[0], so[0] * sn[0] + so[1] * sn[1]))
    T2 = np.eye(4)
    T2[:3, :3] = rot_z(alpha)
    p = (cn - co @ T2[:3, :3].T).mean(axis=0)
    T1 = np.eye(4)
    T1[:3, 3] = p
    T = T1 @ T2
    res = float(np.linalg.norm(co @ T[:3, :3].T + T[:3, 3] - cn, axis=1).max())
    if tol is not None and res > tol:
        raise BinpickError(f"bin: the two placements are not the same bin moved in the plane (corners differ by "
                           f"{res * 1000:.1f} mm after the transform); check sizes and corner order")
    return {"alpha": alpha, "alpha_deg": float(np.degrees(alpha)), "p": p, "T1": T1, "T2": T2, "T": T,
            "corner_residual": res}


def transform_grasp(transform, T_grasp, T_tp_ee=None) -> np.ndarray:
    """Eq 8.3: T1·T2·T_grasp·T_tp^ee for one grasp pose (4×4) or many (n, 4, 4). ``transform``: the dict of
    :func:`bin_transform` or its 4×4 T. ``T_tp_ee`` (post-multiplied: it acts in the grasp's own frame) turns
    end-effector (flange) poses into tool-point poses; None (the identity) when the grasps are TCP poses."""
    T = transform["T"] if isinstance(transform, dict) else np.asarray(transform, float)
    out = T @ np.asarray(T_grasp, float)
    if T_tp_ee is not None:
        out = out @ np.asarray(T_tp_ee, float)
    return out
