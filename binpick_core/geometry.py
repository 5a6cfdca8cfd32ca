"""Rotations, quaternions and the rotation distance: the one home for the geometry that grasps, the map, the
ranking and placement share. Quaternions are (x, y, z, w) everywhere (as in ROS/Eigen storage order)."""

from __future__ import annotations

import numpy as np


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
