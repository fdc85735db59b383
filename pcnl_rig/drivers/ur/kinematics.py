"""UR5 kinematics: forward kinematics from joint angles and a warm-started numerical inverse.

Standard Denavit–Hartenberg parameters of the UR5 (CB3 and e-Series UR5 share the nominal values); a real arm's
calibration differs by fractions of a millimetre, which is why the facade reports the controller's own
``actual_TCP_pose`` and offers forward kinematics as a cross-check.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pcnl_rig.errors import RigError
from pcnl_rig.records import Pose, rotvec_to_matrix

#: UR5 DH parameters (m, rad).
UR5_D = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
UR5_A = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
UR5_ALPHA = (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0)
#: A comfortable "elbow up, tool down" configuration used to seed the inverse.
UR5_HOME_Q = (0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0)

_CA = np.cos(UR5_ALPHA)
_SA = np.sin(UR5_ALPHA)
_A = np.asarray(UR5_A)
_D = np.asarray(UR5_D)


def fast_rotvec(r: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix, robust near 0 and π, cheap enough for every control cycle."""
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    s2 = float(np.sqrt(w @ w))  # 2 sin θ
    c = (float(r[0, 0] + r[1, 1] + r[2, 2]) - 1.0) / 2.0
    angle = float(np.arctan2(s2 / 2.0, c))
    if angle < 1e-6:
        return w / 2.0
    if angle < 3.0:
        return w * (angle / s2)
    # Near π the antisymmetric part vanishes: take the axis from the symmetric part, the sign from w.
    b = (r + r.T) / 2.0 - c * np.eye(3)
    j = int(np.argmax(np.diag(b)))
    k = b[:, j] / np.sqrt(max(b[j, j] * (1.0 - c), 1e-300))
    k /= float(np.linalg.norm(k))
    if float(k @ w) < 0:
        k = -k
    return k * angle


def pose_to_matrix(pose: Pose | Sequence[float]) -> np.ndarray:
    """4×4 homogeneous transform of a pose (position + rotation vector)."""
    p = pose.as_list() if isinstance(pose, Pose) else list(pose)
    t = np.eye(4)
    t[:3, :3] = rotvec_to_matrix(np.asarray(p[3:6], dtype=float))
    t[:3, 3] = p[:3]
    return t


def matrix_to_pose(t: np.ndarray) -> Pose:
    """Pose of a 4×4 homogeneous transform."""
    rv = fast_rotvec(t[:3, :3])
    return Pose(float(t[0, 3]), float(t[1, 3]), float(t[2, 3]), float(rv[0]), float(rv[1]), float(rv[2]))


def _frames(q: Sequence[float] | np.ndarray) -> np.ndarray:
    """Base → joint-i frames (i = 0 … 6) as a 7×4×4 array, so Jacobian columns come from one pass."""
    qa = np.asarray(q, dtype=float)
    ct, st = np.cos(qa), np.sin(qa)
    a = np.zeros((6, 4, 4))
    a[:, 0, 0] = ct
    a[:, 0, 1] = -st * _CA
    a[:, 0, 2] = st * _SA
    a[:, 0, 3] = _A * ct
    a[:, 1, 0] = st
    a[:, 1, 1] = ct * _CA
    a[:, 1, 2] = -ct * _SA
    a[:, 1, 3] = _A * st
    a[:, 2, 1] = _SA
    a[:, 2, 2] = _CA
    a[:, 2, 3] = _D
    a[:, 3, 3] = 1.0
    frames = np.empty((7, 4, 4))
    frames[0] = np.eye(4)
    for i in range(6):
        frames[i + 1] = frames[i] @ a[i]
    return frames


class UR5Kinematics:
    """Forward and inverse kinematics of a UR5 carrying a tool.

    :param tcp_offset: flange → TCP pose (x, y, z, rx, ry, rz), as set in the controller's installation.
    """

    def __init__(self, tcp_offset: Sequence[float] = (0.0,) * 6) -> None:
        self.tcp_offset = tuple(float(v) for v in tcp_offset)
        self._tool = pose_to_matrix(self.tcp_offset)
        self._jinv: np.ndarray | None = None
        self._jinv_age = 0

    def forward_matrix(self, q: Sequence[float] | np.ndarray) -> np.ndarray:
        """4×4 base → TCP transform at joint angles ``q`` (rad)."""
        return _frames(q)[-1] @ self._tool

    def forward(self, q: Sequence[float] | np.ndarray) -> Pose:
        """TCP pose at joint angles ``q`` (rad)."""
        return matrix_to_pose(self.forward_matrix(q))

    def jacobian(self, q: Sequence[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Geometric Jacobian (6×6, linear rows first) at ``q`` and the TCP transform."""
        frames = _frames(q)
        tcp = frames[-1] @ self._tool
        p_e = tcp[:3, 3]
        z = frames[:6, :3, 2]  # 6×3 joint axes
        r = p_e[None, :] - frames[:6, :3, 3]
        j = np.empty((6, 6))
        j[0] = z[:, 1] * r[:, 2] - z[:, 2] * r[:, 1]
        j[1] = z[:, 2] * r[:, 0] - z[:, 0] * r[:, 2]
        j[2] = z[:, 0] * r[:, 1] - z[:, 1] * r[:, 0]
        j[3:] = z.T
        return j, tcp

    def inverse(self, pose: Pose, seed: Sequence[float] = UR5_HOME_Q, *, tol: float = 1e-10,
                max_iter: int = 200) -> tuple[float, ...]:
        """Joint angles reaching ``pose``, found by damped Newton steps from ``seed``.

        Warm-started from the previous cycle's angles it converges in one or two steps and stays on the same
        branch (no elbow flips), which is what a controller's joint trajectory does for a straight line.

        :raises RigError: the pose is out of reach from this seed.
        """
        target = pose_to_matrix(pose)
        # From the given seed first; should that stall in a local minimum (a stretched arm, far from the seed), from
        # a fixed set of seeds around it (deterministic: the same pose always gives the same angles).
        for start in _seeds(seed):
            q = self._solve(target, start, tol, max_iter)
            if q is not None:
                return q
        raise RigError(f"inverse kinematics did not converge for pose {pose.as_list()} (out of reach?)")

    def _solve(self, target: np.ndarray, seed: np.ndarray, tol: float, max_iter: int) -> tuple[float, ...] | None:
        def error(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            j, tcp = self.jacobian(q)
            err = np.empty(6)
            err[:3] = target[:3, 3] - tcp[:3, 3]
            err[3:] = fast_rotvec(target[:3, :3] @ tcp[:3, :3].T)
            return err, j

        q = seed.copy()
        err, j = error(q)
        lam = 1e-6
        for _ in range(max_iter):
            cost = float(err @ err)
            if cost < tol * tol:
                return tuple(float(v) for v in q)
            # Levenberg–Marquardt: damping keeps steps bounded near singularities, and grows when a step does not
            # reduce the error (a plain damped Newton step can stall far from the seed).
            step = j.T @ np.linalg.solve(j @ j.T + lam * np.eye(6), err)
            norm = float(np.linalg.norm(step))
            if norm > 0.5:
                step *= 0.5 / norm
            q_new = q + step
            err_new, j_new = error(q_new)
            if float(err_new @ err_new) < cost:
                q, err, j = q_new, err_new, j_new
                lam = max(lam * 0.3, 1e-9)
            else:
                lam = min(lam * 10.0, 1e3)
        return None

    def track(self, target: np.ndarray, q_prev: Sequence[float] | np.ndarray, tol: float = 2e-9) -> tuple[float, ...]:
        """Joint angles for a 4×4 target close to the previous cycle's pose (chord Newton steps).

        A control cycle moves the TCP by micrometres, so the Jacobian of a few cycles ago is still an excellent
        approximation: reusing its factorisation makes a step one forward-kinematics pass.
        """
        q = np.array(q_prev, dtype=float)
        for it in range(8):
            if self._jinv is None or it >= 2 or self._jinv_age > 50:
                j, tcp = self.jacobian(q)
                self._jinv = np.linalg.inv(j)
                self._jinv_age = 0
            else:
                tcp = self.forward_matrix(q)
            err = np.empty(6)
            err[:3] = target[:3, 3] - tcp[:3, 3]
            err[3:] = fast_rotvec(target[:3, :3] @ tcp[:3, :3].T)
            if float(err @ err) < tol * tol:
                self._jinv_age += 1
                return tuple(q.tolist())
            q = q + self._jinv @ err
        return tuple(q.tolist())


def _seeds(seed: Sequence[float]) -> list[np.ndarray]:
    """The seed, then 24 fixed perturbations of it (±0.8 rad at most per joint)."""
    base = np.array(seed, dtype=float)
    offsets = np.random.default_rng(20261212).uniform(-0.8, 0.8, size=(24, 6))
    return [base, *(base + o for o in offsets)]

