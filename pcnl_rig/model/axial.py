"""The axial needle–tissue interaction: tip contact, puncture, cutting and Karnopp shaft friction.

State per layer: the surface displacement u (a massless Kelvin–Voigt surface, so it is one first-order state),
whether the layer is punctured, and the friction traction s held by the tissue along the shaft (N/m).  The needle is
axially rigid, so the tip follows the commanded depth x; between two steps x is taken linear in time, and u is
integrated *exactly* over the step (its ODE is linear), which is why a 1 ms step matches a tight-tolerance solve_ivp.

Equations (per layer, with top surface at depth d):
    contact (first unpunctured layer, δ = x − d − u > 0):
        F_el = k_c·δ,  F_d = b_c·δ̇,  F_n = max(F_el + F_d, 0),  (b_c + b_s)·u̇ = k_c·δ + b_c·ẋ − k_s·u
        friction on the tip sphere F_μ = F_n·(μ_k + (μ_s − μ_k)·exp(−(δ̇/v_s)²))      (tissue sliding on the sphere)
    no contact: b_s·u̇ = −k_s·u
    puncture when F_el ≥ F_p (located inside the step by interpolation)
    after puncture, shaft length in the layer L = clip(x − d, 0, thickness):
        Karnopp: ẋ ≥ Δv/2 → s = C_p + b_p·ẋ;  ẋ ≤ −Δv/2 → s = −(C_n + b_n·|ẋ|);
                 otherwise (stick) s ← clip(s + k_sh·ẋ·h, −D_n, D_p)·exp(−h/τ)
        cutting f_c·clip(2ẋ/Δv, 0, 1) while the tip opens new channel in the layer
    axial force at the base (positive = resisting insertion) = F_n + F_μ + Σ s·L + cutting.

Two implementations share these equations: :class:`AxialBatch` (numpy, leading batch axis) and :class:`AxialScalar`
(plain floats, for the 500 Hz doubles and single runs, where numpy's per-call cost would dominate).  A test keeps them
equal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pcnl_rig.model.batch import ParamBatch
from pcnl_rig.model.params import LayerParams, ModelParams

_TINY = 1e-300


@dataclass(frozen=True, slots=True)
class AxialForces:
    """Force components of one step (floats for the scalar path, (B,) arrays for the batch path)."""

    axial_n: float
    normal_n: float
    contact_friction_n: float
    contact_damping_n: float
    cutting_n: float
    shaft_friction_n: float
    surface_displacement_m: float


# ----------------------------------------------------------------------------------------------- scalar path
class _Layer:
    """One layer's constants as plain floats: the per-step loops (doubles at 500 Hz, steering) read them, and a slotted
    attribute costs a third of a pydantic field's."""

    __slots__ = ("b_c", "b_n", "b_p", "b_s", "bottom", "c_n", "c_p", "d_n", "d_p", "den", "f_c", "f_p", "half",
                 "k_c", "k_s", "k_sh", "kk", "mu_k", "mu_s", "tau", "thickness", "top", "v_s")

    def __init__(self, lp: LayerParams, top: float) -> None:
        self.top, self.thickness, self.bottom = top, lp.thickness_m, top + lp.thickness_m
        self.k_c, self.b_c, self.k_s, self.b_s = lp.contact_stiffness, lp.contact_damping, lp.stiffness, lp.damping
        self.den, self.kk = lp.contact_damping + lp.damping, lp.contact_stiffness + lp.stiffness
        self.mu_s, self.mu_k, self.v_s = lp.contact_friction_static, lp.contact_friction_kinetic, \
            lp.stribeck_velocity_m_s
        self.f_p, self.f_c = lp.puncture_force_n, lp.cutting_force_n
        self.d_p, self.d_n = lp.friction_static_pos_n_m, lp.friction_static_neg_n_m
        self.c_p, self.c_n = lp.friction_coulomb_pos_n_m, lp.friction_coulomb_neg_n_m
        self.b_p, self.b_n = lp.friction_viscous_pos_n_s_m2, lp.friction_viscous_neg_n_s_m2
        self.half, self.k_sh, self.tau = 0.5 * lp.friction_delta_v_m_s, lp.shear_stiffness_n_m2, lp.relaxation_time_s


class AxialScalar:
    """The axial interaction of one parameter set, in plain floats."""

    def __init__(self, params: ModelParams) -> None:
        layers = params.tissue.layers
        self._p: list[_Layer] = []
        depth = 0.0
        for layer in layers:
            self._p.append(_Layer(layer, depth))
            depth += layer.thickness_m
        self._top = [lc.top for lc in self._p]
        self._bottom = [lc.bottom for lc in self._p]
        self.reset()

    def reset(self) -> None:
        """Fresh tissue, tip above the surface."""
        n = len(self._p)
        self.x = -1.0
        self.u = [0.0] * n
        self.punctured = [False] * n
        self.s = [0.0] * n
        self.channel_end = 0.0
        self.f_el = 0.0
        self.last = AxialForces(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self.events: list[tuple[int, float, float, float]] = []  # (layer, time fraction, depth, normal force)
        self._decay_h = math.nan        # the step the free-surface decay factors below were computed for
        self._decay = [0.0] * n

    def set_position(self, x: float) -> None:
        """Place the tip without integrating (used once before the first step)."""
        self.x = x

    def _contact_layer(self) -> int:
        for i, done in enumerate(self.punctured):
            if not done:
                return i
        return -1

    def _advance_u(self, i: int, u0: float, xs: float, v: float, h: float, on: bool) -> float:
        lp = self._p[i]
        if on:
            den = lp.den
            kk = lp.kk
            if den <= _TINY:
                return lp.k_c * (xs + v * h - lp.top) / kk
            lam = kk / den
            g0 = (lp.k_c * (xs - lp.top) + lp.b_c * v) / den
            b = lp.k_c * v / den / lam
            a = (g0 - b) / lam
            return a + b * h + math.exp(-lam * h) * (u0 - a)
        if lp.b_s <= _TINY:
            return 0.0
        if h != self._decay_h:          # a recovering surface decays by the same factor every equal step
            self._decay_h = h
            self._decay = [math.exp(-q.k_s / q.b_s * h) if q.b_s > _TINY else 0.0 for q in self._p]
        u = u0 * self._decay[i]
        return u if abs(u) > 1e-15 else 0.0  # flush: denormals would slow every later step

    def step(self, x1: float, v1: float, h: float) -> AxialForces:
        """Advance to tip depth ``x1`` (m) with velocity ``v1`` (m/s) at the end of a step of ``h`` s."""
        x0 = self.x
        v = (x1 - x0) / h if h > 0 else v1
        k = self._contact_layer()
        u = self.u
        for i in range(len(u)):
            if i != k and u[i] != 0.0:  # a surface at rest stays at rest
                u[i] = self._advance_u(i, u[i], x0, v, h, False)
        f_el0 = self.f_el
        fn = fd = fmu = 0.0
        self.f_el = 0.0
        if k >= 0:
            lp = self._p[k]
            top = lp.top
            u0 = self.u[k]
            d0 = x0 - top - u0
            on0 = d0 > 0.0
            u1 = self._advance_u(k, u0, x0, v, h, on0)
            d1 = x1 - top - u1
            if (d1 > 0.0) != on0 and abs(d0 - d1) > _TINY:
                f = min(max(d0 / (d0 - d1), 0.0), 1.0)
                um = self._advance_u(k, u0, x0, v, f * h, on0)
                u1 = self._advance_u(k, um, x0 + v * f * h, v, (1.0 - f) * h, not on0)
                d1 = x1 - top - u1
            self.u[k] = u1
            if d1 > 0.0:
                den = lp.den
                f_el = lp.k_c * d1
                udot = (f_el + lp.b_c * v1 - lp.k_s * u1) / den if den > _TINY else lp.k_c * v1 / lp.kk
                ddot = v1 - udot
                fd = lp.b_c * ddot
                fn = max(f_el + fd, 0.0)
                mu = lp.mu_k + (lp.mu_s - lp.mu_k) * math.exp(-((ddot / lp.v_s) ** 2))
                fmu = fn * mu * (1.0 if ddot >= 0.0 else -1.0)
                self.f_el = f_el
                if f_el >= lp.f_p:
                    frac = (lp.f_p - f_el0) / (f_el - f_el0) if f_el > f_el0 else 1.0
                    frac = min(max(frac, 0.0), 1.0)
                    prev = self.last.normal_n
                    self.events.append((k, frac, x0 + frac * (x1 - x0), prev + frac * (fn - prev)))
                    self.punctured[k] = True
                    self.f_el = 0.0
                    fn = fd = fmu = 0.0
        cut = fric = 0.0
        s_held = self.s
        channel_end = self.channel_end - 1e-12
        for i in range(len(s_held) if k < 0 else k + self.punctured[k]):  # punctured layers come first
            lp = self._p[i]
            length = min(max(x1 - lp.top, 0.0), lp.thickness)
            half = lp.half
            if v1 >= half:
                s = lp.c_p + lp.b_p * v1
            elif v1 <= -half:
                s = -(lp.c_n + lp.b_n * (-v1))
            else:
                s = min(max(s_held[i] + lp.k_sh * v1 * h, -lp.d_n), lp.d_p)
                if lp.tau > 0.0:
                    s *= math.exp(-h / lp.tau)
            s_held[i] = s
            fric += s * length
            if lp.top < x1 <= lp.bottom and x1 >= channel_end and v1 > 0.0:
                cut += lp.f_c * min(v1 / half, 1.0)
        if self.punctured[0]:
            self.channel_end = max(self.channel_end, x1)
        self.x = x1
        axial = fn + fmu + fric + cut
        self.last = AxialForces(axial, fn, fmu, fd, cut, fric, self.u[0])
        return self.last


# ------------------------------------------------------------------------------------------------ batch path
class AxialBatch:
    """The axial interaction of a batch of parameter sets; every state and output has a leading batch axis."""

    def __init__(self, batch: ParamBatch) -> None:
        self.size = batch.size
        lay = batch.layer
        self.thick = lay("thickness_m")
        self.top = np.cumsum(self.thick, axis=1) - self.thick
        self.bottom = self.top + self.thick
        self.ks, self.bs = lay("stiffness"), lay("damping")
        self.kc, self.bc = lay("contact_stiffness"), lay("contact_damping")
        self.fp = lay("puncture_force_n")
        self.mus, self.muk, self.vs = lay("contact_friction_static"), lay("contact_friction_kinetic"), \
            lay("stribeck_velocity_m_s")
        self.fc = lay("cutting_force_n")
        self.dp, self.dn = lay("friction_static_pos_n_m"), lay("friction_static_neg_n_m")
        self.cp, self.cn = lay("friction_coulomb_pos_n_m"), lay("friction_coulomb_neg_n_m")
        self.bp, self.bn = lay("friction_viscous_pos_n_s_m2"), lay("friction_viscous_neg_n_s_m2")
        self.half = 0.5 * lay("friction_delta_v_m_s")
        self.ksh = lay("shear_stiffness_n_m2")
        self.tau = lay("relaxation_time_s")
        self.den_on = self.bc + self.bs
        self.lam_on = (self.kc + self.ks) / np.maximum(self.den_on, _TINY)
        self.lam_off = self.ks / np.maximum(self.bs, _TINY)
        self.reset()

    def reset(self) -> None:
        shape = self.thick.shape
        self.x = np.full(self.size, -1.0)
        self.u = np.zeros(shape)
        self.punctured = np.zeros(shape, dtype=bool)
        self.s = np.zeros(shape)
        self.channel_end = np.zeros(self.size)
        self.f_el = np.zeros(self.size)
        self.normal_prev = np.zeros(self.size)
        #: Per layer: time fraction of the step at puncture is folded into these when a puncture happens.
        self.puncture_depth = np.full(shape, np.nan)
        self.puncture_force = np.full(shape, np.nan)
        self.puncture_frac = np.full(shape, np.nan)

    def set_position(self, x: np.ndarray | float) -> None:
        self.x = np.broadcast_to(np.asarray(x, dtype=float), (self.size,)).copy()

    def _advance(self, u0: np.ndarray, xs: np.ndarray, v: np.ndarray, h: np.ndarray | float,
                 on: np.ndarray) -> np.ndarray:
        """Exact update of u over ``h`` for every (batch, layer) element, in contact where ``on``."""
        vv = v[:, None]
        lam = np.where(on, self.lam_on, self.lam_off)
        den = np.maximum(self.den_on, _TINY)
        g0 = (self.kc * (xs[:, None] - self.top) + self.bc * vv) / den
        b = self.kc * vv / den / self.lam_on
        a = (g0 - b) / self.lam_on
        hh = h if np.ndim(h) == 0 else np.asarray(h)[:, None]
        decay = np.exp(-lam * hh)
        u_on = a + b * hh + decay * (u0 - a)
        u_off = u0 * decay
        u_off = np.where((self.bs > _TINY) & (np.abs(u_off) > 1e-15), u_off, 0.0)  # flush denormals
        return np.where(on, u_on, u_off)

    def step(self, x1: np.ndarray, v1: np.ndarray, h: float) -> AxialForces:
        """Advance every set to tip depth ``x1`` (B,) with end velocity ``v1`` (B,) over ``h`` seconds."""
        x0 = self.x
        v = (x1 - x0) / h
        rows = np.arange(self.size)
        unp = ~self.punctured
        has = unp.any(axis=1)
        k = np.argmax(unp, axis=1)
        is_k = np.zeros_like(unp)
        is_k[rows, k] = has
        d0 = x0[:, None] - self.top - self.u
        on0 = is_k & (d0 > 0.0)
        u1 = self._advance(self.u, x0, v, h, on0)
        d1 = x1[:, None] - self.top - u1
        flip = is_k & ((d1 > 0.0) != on0) & (np.abs(d0 - d1) > _TINY)
        if flip.any():
            f = np.clip(np.where(flip, d0 / np.where(flip, d0 - d1, 1.0), 0.0), 0.0, 1.0).max(axis=1)
            um = self._advance(self.u, x0, v, f * h, on0)
            u2 = self._advance(um, x0 + v * f * h, v, (1.0 - f) * h, ~on0 & is_k)
            u1 = np.where(flip, u2, u1)
            d1 = x1[:, None] - self.top - u1
        self.u = u1
        on1 = is_k & (d1 > 0.0)
        f_el_l = np.where(on1, self.kc * d1, 0.0)
        den = np.maximum(self.den_on, _TINY)
        udot = (f_el_l + self.bc * v1[:, None] - self.ks * u1) / den
        ddot_l = np.where(on1, v1[:, None] - udot, 0.0)
        fd = (self.bc * ddot_l).sum(axis=1)
        f_el = f_el_l.sum(axis=1)
        fn = np.maximum(f_el + fd, 0.0) * on1.any(axis=1)
        ddot = ddot_l.sum(axis=1)
        mus = self.mus[rows, k]
        muk = self.muk[rows, k]
        mu = muk + (mus - muk) * np.exp(-((ddot / self.vs[rows, k]) ** 2))
        fmu = fn * mu * np.where(ddot >= 0.0, 1.0, -1.0)
        pierce = on1 & (f_el_l >= self.fp)
        if pierce.any():
            p = pierce.any(axis=1)
            frac = np.where(f_el > self.f_el, (self.fp[rows, k] - self.f_el) / np.where(f_el > self.f_el,
                                                                                          f_el - self.f_el, 1.0), 1.0)
            frac = np.clip(frac, 0.0, 1.0)
            self.puncture_frac = np.where(pierce, frac[:, None], self.puncture_frac)
            self.puncture_depth = np.where(pierce, (x0 + frac * (x1 - x0))[:, None], self.puncture_depth)
            self.puncture_force = np.where(pierce, (self.normal_prev + frac * (fn - self.normal_prev))[:, None],
                                           self.puncture_force)
            self.punctured |= pierce
            fn, fd, fmu, f_el = (np.where(p, 0.0, a) for a in (fn, fd, fmu, f_el))
        self.f_el = f_el
        # Shaft friction (Karnopp) and cutting in punctured layers.
        vv = v1[:, None]
        length = np.clip(x1[:, None] - self.top, 0.0, self.thick)
        slip_p = vv >= self.half
        slip_n = vv <= -self.half
        stick = np.clip(self.s + self.ksh * vv * h, -self.dn, self.dp)
        stick = stick * np.where(self.tau > 0.0, np.exp(-h / np.where(self.tau > 0.0, self.tau, 1.0)), 1.0)
        s = np.where(slip_p, self.cp + self.bp * vv, np.where(slip_n, -(self.cn + self.bn * (-vv)), stick))
        self.s = np.where(self.punctured, s, self.s)
        fric = (np.where(self.punctured, s * length, 0.0)).sum(axis=1)
        inside = (self.top < x1[:, None]) & (x1[:, None] <= self.bottom)
        fresh = (x1 >= self.channel_end - 1e-12) & (v1 > 0.0)
        cut = (np.where(self.punctured & inside & fresh[:, None],
                        self.fc * np.minimum(vv / self.half, 1.0), 0.0)).sum(axis=1)
        self.channel_end = np.where(self.punctured.any(axis=1), np.maximum(self.channel_end, x1), self.channel_end)
        self.x = x1
        axial = fn + fmu + fric + cut
        self.normal_prev = fn
        return AxialForces(axial, fn, fmu, fd, cut, fric, self.u[:, 0])  # type: ignore[arg-type]
