"""The needle as a chain of N rigid segments joined by torsional spring–dampers, bending in one plane.

Springs sit at the mid-points of N equal segments (length l = L/N): a half segment at the base is held by the robot
(clamped), then N − 1 rigid bodies of length l and a last half segment ending at the tip.  This placement makes the
cantilever tip deflection F·L³/(3EI)·(1 − 1/(4N²)), against +1.5/N for springs at the segment starts.

Coordinates: θ (B, N), the small absolute angles of the N moving bodies.  The lateral displacement of the material
point at arc length s from the base is w(s) = J(s)·θ with J_i(s) = clip(s − x_i, 0, len_i).  Joint springs
k = E·I/l act on the relative angles; damping C = α·K.  The mass matrix holds every body's mass and rotary inertia.

:class:`LateralChain` steps the chain with backward Euler (unconditionally stable, and it never adds energy), with
the deflection subsystem's linear spring and damper inside the implicit matrix; the template grid's stiff contact
enters through a rank-one (Sherman–Morrison) update only while it touches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcnl_rig.model.batch import ParamBatch


@dataclass(frozen=True)
class ChainMatrices:
    """Mass, stiffness and damping matrices (B, N, N) and the geometry of a batch of needles."""

    mass: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    joint_s: np.ndarray     # (B, N) arc position of each joint from the base
    body_len: np.ndarray    # (B, N) length of each moving body
    length: np.ndarray      # (B,)
    ei: np.ndarray          # (B,)

    @property
    def n(self) -> int:
        return int(self.mass.shape[1])

    def jacobian(self, s: np.ndarray) -> np.ndarray:
        """(B, N): lateral displacement of the material point at arc ``s`` (B,) per unit of each body angle."""
        return np.clip(s[:, None] - self.joint_s, 0.0, self.body_len)

    def natural_frequencies_hz(self) -> np.ndarray:
        """(B, N) undamped bending frequencies, ascending."""
        from scipy.linalg import eigh

        out = np.empty(self.mass.shape[:2])
        for b in range(self.mass.shape[0]):
            w2 = eigh(self.stiffness[b], self.mass[b], eigvals_only=True)
            out[b] = np.sqrt(np.maximum(w2, 0.0)) / (2 * np.pi)
        return out

    def static_compliance(self, s_load: np.ndarray, s_obs: np.ndarray) -> np.ndarray:
        """(B,) lateral displacement at ``s_obs`` per newton of lateral load at ``s_load``."""
        ja, jo = self.jacobian(s_load), self.jacobian(s_obs)
        theta = np.linalg.solve(self.stiffness, ja[..., None])[..., 0]
        return np.einsum("bn,bn->b", jo, theta)


def chain_matrices(batch: ParamBatch) -> ChainMatrices:
    """The chain of every needle in the batch."""
    n = batch.base.needle.n_segments
    g = batch.get
    length = g("needle.length_m")
    do, di = g("needle.outer_diameter_m"), g("needle.inner_diameter_m")
    ei = g("needle.youngs_modulus_pa") * np.pi * (do**4 - di**4) / 64.0
    rho_a = g("needle.density_kg_m3") * np.pi * (do**2 - di**2) / 4.0
    seg = length / n
    idx = np.arange(n)
    joint_s = (idx[None, :] + 0.5) * seg[:, None]
    body_len = np.broadcast_to(seg[:, None], (batch.size, n)).copy()
    body_len[:, -1] *= 0.5
    m = rho_a[:, None] * body_len
    inertia = m * body_len**2 / 12.0
    # Centre-of-mass Jacobians: body i's CoM moves with every earlier body's full length and half its own.
    jcm = np.where(idx[None, :] < idx[:, None], 1.0, 0.0)[None, :, :] * body_len[:, None, :]   # (B, i, j)
    jcm = jcm + np.eye(n)[None] * (0.5 * body_len)[:, :, None]
    mass = np.einsum("bi,bij,bik->bjk", m, jcm, jcm) + inertia[:, :, None] * np.eye(n)[None]
    d = np.eye(n) - np.eye(n, k=-1)
    k = (ei / seg)[:, None, None] * (d.T @ d)[None]
    c = g("needle.alpha_s")[:, None, None] * k
    return ChainMatrices(mass=mass, stiffness=k, damping=c, joint_s=joint_s, body_len=body_len, length=length, ei=ei)


class LateralChain:
    """Backward-Euler stepping of a batch of needle chains under the deflection subsystem and the template grid.

    Forces act in the load plane; ``w`` is the deflection in that plane (its world y, z follow the force angle).
    """

    def __init__(self, batch: ParamBatch, h: float) -> None:
        self.h = h
        self.mat = chain_matrices(batch)
        g = batch.get
        self.length = self.mat.length
        self.defl_on = g("deflection.enabled") > 0.5
        self.l0 = g("deflection.natural_length_m")
        self.kd, self.cd, self.ad = g("deflection.k"), g("deflection.c"), g("deflection.a")
        self.p_time = batch.base.deflection.cubic_time_power
        self.f0, self.w0 = g("deflection.forcing_amplitude_n"), g("deflection.forcing_omega_rad_s")
        self.grid_on = g("grid.enabled") > 0.5
        # The thesis' tube touches the sphere that models the needle at the entry point (the tip sphere's size).
        self.gap = np.maximum(g("grid.radius_m") - g("needle.tip_radius_m"), 0.0)
        self.kg, self.bg = g("grid.contact_stiffness"), g("grid.contact_damping")
        self.s_att = np.maximum(self.length - g("deflection.attach_behind_tip_m"), 0.0)
        self.j_att = self.mat.jacobian(self.s_att)
        self.j_tip = self.mat.jacobian(self.length)
        self._attached = np.zeros(batch.size, dtype=bool)
        self._set_system(self._attached)
        b, n = batch.size, self.mat.n
        self.theta = np.zeros((b, n))
        self.omega = np.zeros((b, n))
        self.t = 0.0

    def _inverse(self, attached: np.ndarray) -> np.ndarray:
        h, mat = self.h, self.mat
        on = (attached & self.defl_on)[:, None, None]
        jj = self.j_att[:, :, None] * self.j_att[:, None, :]
        spring = on * (h * self.cd + h * h * self.kd)[:, None, None] * jj
        a = mat.mass + h * mat.damping + h * h * mat.stiffness + spring
        return np.linalg.inv(a)

    def _set_system(self, attached: np.ndarray) -> None:
        """Precompute ω⁺ = P·ω + Q·θ + r·f for the current attachment (f: the explicit force at the attachment)."""
        self._ainv = self._inverse(attached)
        self._p = self._ainv @ self.mat.mass
        self._q = -self.h * (self._ainv @ self.mat.stiffness)
        self._r = self.h * np.einsum("bij,bj->bi", self._ainv, self.j_att)

    def linear_system(self, attached: bool) -> tuple[np.ndarray, np.ndarray]:
        """(Φ, Γ) of the first set for z = [θ; ω]: z⁺ = Φ·z + Γ·f — the scalar fast path of one needle."""
        self._set_system(np.full(self.theta.shape[0], attached))
        n = self.mat.n
        p, q, r = self._p[0], self._q[0], self._r[0]
        phi = np.block([[np.eye(n) + self.h * q, self.h * p], [q, p]])
        gamma = np.concatenate([self.h * r, r])
        self._set_system(self._attached)
        return phi, gamma

    def energy(self) -> np.ndarray:
        """(B,) kinetic + elastic energy of the chain (J)."""
        kin = 0.5 * np.einsum("bi,bij,bj->b", self.omega, self.mat.mass, self.omega)
        pot = 0.5 * np.einsum("bi,bij,bj->b", self.theta, self.mat.stiffness, self.theta)
        return kin + pot

    def spring_force(self) -> np.ndarray:
        """(B,) force of the deflection subsystem on the needle (N, along the load direction), 0 if detached."""
        w_a = np.einsum("bn,bn->b", self.j_att, self.theta)
        v_a = np.einsum("bn,bn->b", self.j_att, self.omega)
        s = self.l0 - w_a
        tw = self.t**self.p_time if (self.p_time == 0 or self.t > 0) else 0.0
        f = self.kd * s + self.ad * tw * s**3 - self.cd * v_a + self.f0 * np.cos(self.w0 * self.t)
        return np.where(self._attached & self.defl_on, f, 0.0)

    def step(self, attached: np.ndarray, entry_s: np.ndarray | None = None) -> None:
        """Advance one step.

        :param attached: (B,) whether the deflection subsystem acts (the tip is in tissue).
        :param entry_s: (B,) arc position of the entry point on the needle (for the grid), or None.
        """
        h = self.h
        if not np.array_equal(attached, self._attached):
            self._attached = attached.copy()
            self._set_system(attached)
        on = self._attached & self.defl_on
        mat = self.mat
        w_a = np.einsum("bn,bn->b", self.j_att, self.theta)
        s = self.l0 - w_a
        t1 = self.t + h
        tw = t1**self.p_time if self.p_time != 0 else 1.0
        # Constant and cubic parts explicit; the linear spring k·(−w) and damper are inside the implicit matrix.
        f_explicit = self.kd * self.l0 + self.ad * tw * s**3 + self.f0 * np.cos(self.w0 * t1) - self.kd * w_a
        f_on = np.where(on, f_explicit, 0.0)
        omega = np.einsum("bij,bj->bi", self._p, self.omega) + np.einsum("bij,bj->bi", self._q, self.theta) \
            + f_on[:, None] * self._r
        if entry_s is not None and self.grid_on.any():
            ainv = self._ainv
            rhs = np.einsum("bij,bj->bi", mat.mass, self.omega) \
                - h * np.einsum("bij,bj->bi", mat.stiffness, self.theta) + (h * f_on)[:, None] * self.j_att
            je = mat.jacobian(entry_s)
            w_e = np.einsum("bn,bn->b", je, self.theta + h * omega)
            touch = self.grid_on & (np.abs(w_e) > self.gap) & (entry_s > 0.0)
            if touch.any():
                w_now = np.einsum("bn,bn->b", je, self.theta)
                sign = np.sign(w_e)
                f_g = np.where(touch, self.kg * (sign * self.gap - w_now), 0.0)
                rhs = rhs + (h * f_g)[:, None] * je
                coef = np.where(touch, h * self.bg + h * h * self.kg, 0.0)
                y = np.einsum("bij,bj->bi", ainv, je)
                base = np.einsum("bij,bj->bi", ainv, rhs)
                denom = 1.0 + coef * np.einsum("bn,bn->b", je, y)
                omega = base - (coef * np.einsum("bn,bn->b", je, base) / denom)[:, None] * y
        self.omega = omega
        self.theta = self.theta + h * omega
        self.t = t1

    def tip_deflection(self) -> np.ndarray:
        """(B,) lateral tip displacement in the load plane (m)."""
        return np.einsum("bn,bn->b", self.j_tip, self.theta)
