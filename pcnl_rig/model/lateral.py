"""The needle's lateral response in y and z: the deflection subsystem, and the template grid at the entry point.

The needle is the chain of :mod:`pcnl_rig.model.needle` (N rigid segments, torsional springs k = E·I/l at the
segment mid-points).  Its bending modes (≥ 35 Hz for the thesis needle) are far faster than the deflection
subsystem (damper c = 100 N·s/m against ~25 N/m of needle: τ ≈ 4 s), so the needle is taken *quasi-static*: its
deflection is its static compliance times the loads, and the only states are the displacements of the load points.
A test checks this against a ``solve_ivp`` integration of the full chain with its inertia (within 1 %).

Two lateral planes, y and z, each with the chain's compliance (the round needle bends alike in both):

* deflection subsystem at the attachment point a (``attach_behind_tip_m`` behind the tip): a spring along the force
  direction d = (sin φ, cos φ) (φ from z), force F = k·s + a·tᵖ·s³ + F0·cos(ωt) with s = L0 − d·w_a, its natural
  length L0 minus the needle's displacement along it; and the damper c on the attachment point's motion;
* template grid: a tube of inner radius R at the entry point e, around the needle's tip sphere of radius r; the
  clearance R − r is checked in y and in z *separately* (a 2-D clearance), each axis with its own contact force
  −k_g·(w_e − ±(R − r)) − b_g·ẇ_e that can only push the needle back (never pull).

Compliance of the chain between arc positions s1, s2 from the clamped base: C(s1, s2) = (l/EI)·Σ_j (s1 − s_j)⁺(s2 −
s_j)⁺ over the joints s_j — a closed form of J(s1)·K⁻¹·J(s2)ᵀ, cheap enough to evaluate every step as the entry
point moves along an advancing needle.  Stepping is backward Euler in the damped displacements (unconditionally
stable; the grid's stiff contact needs it), plain floats: this runs inside the steering loop (100 steps per
simulated second) and the doubles (500).
"""

from __future__ import annotations

import math

from pcnl_rig.model.params import ModelParams


class LateralNeedle:
    """Quasi-static lateral state of one needle (one parameter set), in y and z.

    :param params: the parameter set (needle, deflection, grid sections are used).
    :param h: time step, s.
    """

    def __init__(self, params: ModelParams, h: float) -> None:
        nd, d, g = params.needle, params.deflection, params.grid
        self.h = h
        self.length = nd.length_m
        seg = nd.length_m / nd.n_segments
        self._joints = [(i + 0.5) * seg for i in range(nd.n_segments)]
        self._cl = seg / nd.bending_stiffness_n_m2
        self.s_att = max(nd.length_m - d.attach_behind_tip_m, 0.0)
        self.enabled = d.enabled
        self.l0, self.k, self.a, self.c = d.natural_length_m, d.k, d.a, d.c
        self.p_time = d.cubic_time_power
        self.f0, self.w0 = d.forcing_amplitude_n, d.forcing_omega_rad_s
        angle = math.radians(d.force_angle_deg)
        self.dir = (math.sin(angle), math.cos(angle))
        self.grid_on = g.enabled
        self.gap = max(g.radius_m - nd.tip_radius_m, 0.0)
        self.kg, self.bg = g.contact_stiffness, g.contact_damping
        self.c_aa = self.compliance(self.s_att, self.s_att)
        self.c_ta = self.compliance(self.length, self.s_att)
        self.reset()

    def reset(self) -> None:
        """A straight needle at rest."""
        self.w_a = [0.0, 0.0]       # attachment point, (y, z)
        self.w_e = [0.0, 0.0]       # entry point
        self.tip = [0.0, 0.0]
        self.f_att = [0.0, 0.0]     # net force of the subsystem (spring and damper) on the needle
        self.f_grid = [0.0, 0.0]    # grid force on the needle at the entry point
        self.touch = [False, False]
        self.t = 0.0
        self.t_attached = 0.0
        self._entry_s = math.nan
        self._entry_c = (0.0, 0.0, 0.0)

    def compliance(self, s1: float, s2: float) -> float:
        """Lateral displacement at arc ``s2`` per newton at arc ``s1`` (m/N), for the chain clamped at its base."""
        total = 0.0
        for sj in self._joints:
            if s1 > sj and s2 > sj:
                total += (s1 - sj) * (s2 - sj)
        return self._cl * total

    def spring_force(self) -> float:
        """Force of the deflection subsystem's spring along its direction (N), 0 if not attached."""
        if not self.enabled or self.t_attached <= 0.0:
            return 0.0
        return self._drive(self.t)

    def _drive(self, t: float) -> float:
        s = self.l0 - (self.dir[0] * self.w_a[0] + self.dir[1] * self.w_a[1])
        tw = 1.0 if self.p_time == 0 else (self.t_attached ** self.p_time if self.t_attached > 0 else 0.0)
        f = self.k * s + self.a * tw * s**3
        return f + self.f0 * math.cos(self.w0 * t) if self.f0 else f

    def _entry(self, entry_s: float) -> tuple[float, float, float]:
        """(C_ae, C_ee, C_te) at the entry point, recomputed only when it moves (it rests while the base does)."""
        if entry_s != self._entry_s:
            # compliance(e, s_att), compliance(e, e), compliance(e, L) in one pass over the joints (same sums).
            self._entry_s = entry_s
            s_att, length = self.s_att, self.length
            c_ea = c_ee = c_et = 0.0
            for sj in self._joints:
                if entry_s > sj:
                    de = entry_s - sj
                    if s_att > sj:
                        c_ea += de * (s_att - sj)
                    c_ee += de * de
                    if length > sj:
                        c_et += de * (length - sj)
            cl = self._cl
            self._entry_c = (cl * c_ea, cl * c_ee, cl * c_et)
        return self._entry_c

    def step(self, attached: bool, entry_s: float | None, h: float | None = None) -> None:
        """Advance one step.

        :param attached: whether the deflection subsystem acts (the tip is past the puncture).
        :param entry_s: arc position of the entry point on the needle (from the base), or None while the tip is
            outside the tissue (the grid then has nothing to hold).
        :param h: this step's length (default: the one given at construction; the doubles' steps vary).
        """
        h = self.h if h is None else h
        self.t += h
        on = attached and self.enabled
        if on:
            self.t_attached += h
            f = self._drive(self.t)
        elif self.t_attached == 0.0 and not self.touch[0] and not self.touch[1] and self.tip == [0.0, 0.0]:
            return  # a straight needle with nothing acting on it stays straight
        else:
            self.t_attached = 0.0
            f = 0.0
        c_h = self.c / h if on else 0.0
        c_aa = self.c_aa
        free_den = 1.0 + c_aa * c_h
        inside = entry_s is not None and 0.0 < entry_s < self.s_att
        c_ae, c_ee, c_te = self._entry(entry_s) if inside and entry_s is not None else (0.0, 0.0, 0.0)
        grid = self.grid_on and inside
        gap = self.gap
        w_a, w_e, f_att, f_grid, touch, tip = self.w_a, self.w_e, self.f_att, self.f_grid, self.touch, self.tip
        c_ta = self.c_ta
        for k in (0, 1):
            load = f * self.dir[k]
            # Free: c·ẇ_a = F − w_a/C_aa (backward Euler); the entry point follows statically.
            wa = c_aa * (load + c_h * w_a[k]) / free_den
            fa = wa / c_aa if c_aa > 0.0 else 0.0
            fe = 0.0
            we = c_ae * fa
            if grid and (we > gap or -we > gap):
                sign = 1.0 if we > 0.0 else -1.0
                bg_h = self.bg / h
                kg = self.kg + bg_h
                # Unknown forces (f_a, f_e): f_a = F − c·ẇ_a, f_e = −k_g·(w_e − ±gap) − b_g·ẇ_e, w = C·f.
                a11, a12 = free_den, c_h * c_ae
                a21, a22 = kg * c_ae, 1.0 + kg * c_ee
                r1 = load + c_h * w_a[k]
                r2 = self.kg * sign * gap + bg_h * w_e[k]
                det = a11 * a22 - a12 * a21
                fa_c = (r1 * a22 - a12 * r2) / det
                fe_c = (a11 * r2 - a21 * r1) / det
                if fe_c * sign < 0.0:  # the tube pushes back toward the axis; it cannot pull
                    fa, fe = fa_c, fe_c
                    wa = c_aa * fa + c_ae * fe
                    we = c_ae * fa + c_ee * fe
            w_a[k], w_e[k] = wa, we
            f_att[k] = fa
            f_grid[k] = fe
            touch[k] = fe != 0.0
            tip[k] = c_ta * fa + c_te * fe
