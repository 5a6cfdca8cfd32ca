"""Inverse kinematics for TCP poses given in the cell's base frame.

UR arms: every analytic branch from ``ur-analytic-ik`` (up to 8), after checking on random configurations that
the solver's FK equals pinocchio's between the matching frames (so the URDF's ``base_link`` = Rz(π)·``base``
offset and the TCP offset are taken care of, and a wrong robot model is detected). Other robots, or
``robot.ik: numeric``: damped least-squares on pinocchio's FK (seeded; several restarts find several branches).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import BinpickError

_UR_MODELS = ("ur3", "ur3e", "ur5", "ur5e", "ur10", "ur10e", "ur16e")


@dataclass(frozen=True)
class IKResult:
    branches: tuple  # all solutions inside the joint limits
    valid: tuple  # those that are also collision-free

    @property
    def outcome(self) -> str | None:
        """None when some valid branch exists, else the thesis's failure outcome."""
        if not self.branches:
            return "no_ik"
        if not self.valid:
            return "goal_in_collision"
        return None


def wrap_into_limits(Q, lower, upper, ref):
    """Shift every joint of every row of Q (n × nq) by a multiple of 2π into [lower, upper], choosing the
    value nearest to ``ref``. Returns the wrapped rows that fit and their row indices."""
    Q = np.atleast_2d(np.asarray(Q, float))
    two_pi = 2 * np.pi
    k = np.round((ref - Q) / two_pi)  # nearest representative to ref ...
    W = Q + two_pi * k
    W = np.where(W > upper + 1e-12, W - two_pi, W)  # ... pulled inside the limits when it falls out
    W = np.where(W < lower - 1e-12, W + two_pi, W)
    ok = np.all((W >= lower - 1e-12) & (W <= upper + 1e-12), axis=1)
    return W[ok], np.flatnonzero(ok)


class IKSolver:
    """One per thread. ``solve(T)`` -> IKResult for a 4×4 TCP pose in the base frame."""

    def __init__(self, cell, checker=None, method: str | None = None):
        import pinocchio as pin
        self._pin = pin
        self.cell = cell
        self.checker = checker
        self.data = cell.model.createData()
        self._tcp_inv = cell.tcp.inverse()
        self.ur_model = None  # (ur-analytic-ik module, base correction) when the analytic IK fits this arm
        method = method or cell.spec.robot.ik
        self.planned = list(cell.planned) if cell.planned else list(range(cell.nq))
        if method in ("auto", "analytic"):
            self.ur_model = self._match_ur_model()
            if self.ur_model is None and method == "analytic":
                raise BinpickError("cell.robot.ik: 'analytic' needs a UR arm whose FK matches ur-analytic-ik; "
                                   "use 'numeric' for this robot")
        self.method = "analytic" if self.ur_model else "numeric"

    # -- frames -------------------------------------------------------------------------------------------
    def _frame(self, name):
        return self.cell.model.getFrameId(name)

    def tip_pose(self, q) -> np.ndarray:
        """Tip frame (tool0) in the base frame."""
        pin = self._pin
        pin.framesForwardKinematics(self.cell.model, self.data, np.asarray(q, float))
        return (self.cell.base_pose.inverse() * self.data.oMf[self.cell.tip_frame_id]).homogeneous

    def fk(self, q) -> np.ndarray:
        """TCP in the base frame (pinocchio)."""
        return self.tip_pose(q) @ self.cell.tcp.homogeneous

    def _match_ur_model(self):
        """Find the ur-analytic-ik model and the fixed frame offsets that reproduce pinocchio's FK."""
        try:
            import ur_analytic_ik as uik
        except ImportError:
            return None
        if self.cell.nq != 6 or len(self.planned) != 6:  # the analytic solver moves all six joints
            return None
        rng = np.random.default_rng(0)
        qs = rng.uniform(-np.pi, np.pi, (8, 6))
        tips = [self.tip_pose(q) for q in qs]
        for name in _UR_MODELS:
            mod = getattr(uik, name, None)
            if mod is None:
                continue
            # tip_pose(q) = A · FK_ur(q) with a constant A (base offset, e.g. Rz(π)); tool0 coincides.
            A = tips[0] @ np.linalg.inv(mod.forward_kinematics(*qs[0]))
            if all(np.abs(A @ mod.forward_kinematics(*q) - T).max() < 1e-9 for q, T in zip(qs, tips)):
                return mod, np.linalg.inv(A)
        return None

    def analytic_all(self, T_tcp) -> tuple[np.ndarray, np.ndarray]:
        """Every analytic solution of each of the TCP poses T_tcp (n, 4, 4), unwrapped, as the module gives them:
        (solutions (m, 6), owner (m,)), pose ``owner[r]``'s in the module's order (pose by pose: the module has
        no batch call)."""
        mod, A_inv = self.ur_model
        tips = A_inv @ np.asarray(T_tcp, float).reshape(-1, 4, 4) @ self._tcp_inv.homogeneous
        sols = [mod.inverse_kinematics(np.ascontiguousarray(t)) for t in tips]
        return (np.array([q for s in sols for q in s], float).reshape(-1, 6),
                np.repeat(np.arange(len(tips)), [len(s) for s in sols]).astype(np.int64))

    # -- solving ------------------------------------------------------------------------------------------
    def solve(self, T_tcp, ref=None, check_collision: bool = True) -> IKResult:
        T_tcp = np.asarray(T_tcp, dtype=float)
        if T_tcp.shape != (4, 4) or not np.all(np.isfinite(T_tcp)):
            raise BinpickError(f"grasp pose: expected a finite 4×4 matrix, got shape {T_tcp.shape}")
        ref = self.cell.scan() if ref is None else np.asarray(ref, float)
        T_tip = T_tcp @ self._tcp_inv.homogeneous
        raw = self._analytic(T_tip) if self.ur_model else self.numeric_all(T_tip, ref)
        branches = []
        if len(raw):
            wrapped, _ = wrap_into_limits(np.array(raw), self.cell.lower, self.cell.upper, ref)
            for w in wrapped:
                if not any(np.abs(w - b).max() < 1e-9 for b in branches):
                    branches.append(w)
        valid = [q for q in branches if not check_collision or self.checker is None
                 or not self.checker.in_collision(q)]
        return IKResult(tuple(branches), tuple(valid))

    def _analytic(self, T_tip):
        mod, A_inv = self.ur_model
        sols = mod.inverse_kinematics(np.ascontiguousarray(A_inv @ T_tip))
        return [s for s in sols if np.all(np.isfinite(s))]

    def numeric(self, T_tip, seed, max_iter: int = 200, tol: float = 1e-10, damping: float = 1e-6):
        """Damped least squares on the SE(3) log error; returns q or None. ``T_tip`` is the tip frame pose."""
        pin = self._pin
        model, data = self.cell.model, self.data
        target = self.cell.base_pose * pin.SE3(T_tip)
        q = np.array(seed, dtype=float)
        fid = self.cell.tip_frame_id
        for _ in range(max_iter):
            pin.framesForwardKinematics(model, data, q)
            err = pin.log6(data.oMf[fid].actInv(target)).vector
            if np.linalg.norm(err) < tol:
                return q
            J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)[:, self.planned]  # the group's columns
            dq = np.zeros(model.nv)
            dq[self.planned] = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), err)
            q = pin.integrate(model, q, dq)
        return None

    def numeric_all(self, T_tip, ref, restarts: int | None = None, seed: int = 0):
        """Numeric IK from the reference and ``robot.ik_seeds`` seeded random restarts (uniform in the joint
        limits; locked joints stay put): every distinct solution found."""
        restarts = self.cell.spec.robot.ik_seeds if restarts is None else restarts
        rng = np.random.default_rng(seed)
        seeds = [ref] + list(rng.uniform(self.cell.lower, self.cell.upper, (restarts, self.cell.nq)))
        out = []
        for s in seeds:
            q = self.numeric(T_tip, s)
            if q is not None and not any(np.abs(_angdiff(q, b)).max() < 1e-6 for b in out):
                out.append(q)
        return out


def _angdiff(a, b):
    return (np.asarray(a) - np.asarray(b) + np.pi) % (2 * np.pi) - np.pi
