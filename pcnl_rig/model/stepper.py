"""A stepping interface for the simulated devices: one call per control cycle, cheap enough for 500 Hz.

The robot double reports time, tip depth and tip velocity; the stepper answers with the axial force (the scalar fast
path of :mod:`pcnl_rig.model.axial`, the same equations as the batch simulation) and the lateral state.  Laterally
the needle is treated quasi-statically (its bending modes are far above the control rate): the deflection subsystem's
spring–damper acts against the needle's static stiffness at the attachment point, a first-order system.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pcnl_rig.errors import ConfigError
from pcnl_rig.model.axial import AxialScalar
from pcnl_rig.model.batch import as_batch
from pcnl_rig.model.needle import chain_matrices
from pcnl_rig.model.params import ModelParams


@dataclass(frozen=True, slots=True)
class StepOutput:
    """The model's answer for one control cycle.

    ``axial_force_n``: positive = the tissue resists insertion (pushes the needle back toward its base).
    ``lateral_force_n``: (y, z) force of the tissue on the needle (N); a rigidly held base reacts with the opposite.
    ``tip_deflection_m``: (y, z) lateral displacement of the tip from the insertion axis.
    ``depth_m``: tip depth below the gel surface along the insertion axis (≤ 0 above the surface).
    """

    t_s: float
    depth_m: float
    velocity_m_s: float
    axial_force_n: float
    normal_force_n: float
    cutting_force_n: float
    friction_force_n: float
    surface_displacement_m: float
    lateral_force_n: tuple[float, float]
    tip_deflection_m: tuple[float, float]
    punctured_layers: tuple[bool, ...]
    in_contact: bool

    @property
    def n_punctured(self) -> int:
        return sum(self.punctured_layers)


class InsertionStepper:
    """Step the needle–tissue model along a trajectory given one sample at a time.

    Works for insert → dwell → retract → re-insert: punctured layers stay open (re-insertion meets only friction,
    and cutting only past the deepest point reached); :meth:`reset` gives fresh tissue.

    :param params: one parameter set (not a batch: a double simulates one gel block).
    :param dt_s: the step assumed for the first call (later steps use the difference of the given times).
    """

    def __init__(self, params: ModelParams, dt_s: float = 0.002) -> None:
        if not dt_s > 0:
            raise ConfigError(f"stepper dt_s must be > 0, got {dt_s}")
        self.params = params
        self.dt_s = dt_s
        self._axial = AxialScalar(params)
        d = params.deflection
        self._defl_on = d.enabled
        mat = chain_matrices(as_batch(params))
        length = params.needle.length_m
        s_att = np.array([max(length - d.attach_behind_tip_m, 0.0)])
        c_aa = float(mat.static_compliance(s_att, s_att)[0])
        c_ta = float(mat.static_compliance(s_att, np.array([length]))[0])
        self._k_needle = 1.0 / c_aa if c_aa > 0 else math.inf
        self._tip_ratio = c_ta / c_aa if c_aa > 0 else 0.0
        angle = math.radians(d.force_angle_deg)
        self._dir = (math.sin(angle), math.cos(angle))
        self.reset()

    def reset(self) -> None:
        """Fresh tissue and a straight needle above the surface."""
        self._axial.reset()
        self._t: float | None = None
        self._w = 0.0
        self._t_attached = 0.0
        n = len(self.params.tissue.layers)
        self._last = StepOutput(0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, (0.0, 0.0), (0.0, 0.0), (False,) * n, False)

    @property
    def last(self) -> StepOutput:
        """The most recent output."""
        return self._last

    def step(self, t_s: float, tip_depth_m: float, tip_velocity_m_s: float) -> StepOutput:
        """Advance to time ``t_s`` with the tip at ``tip_depth_m`` moving at ``tip_velocity_m_s``.

        A repeated or earlier time returns the previous output unchanged.

        :raises ConfigError: for a non-finite input.
        """
        if not (math.isfinite(t_s) and math.isfinite(tip_depth_m) and math.isfinite(tip_velocity_m_s)):
            raise ConfigError(f"stepper inputs must be finite: t={t_s}, depth={tip_depth_m}, v={tip_velocity_m_s}")
        if self._t is None:
            h = self.dt_s
            self._axial.set_position(tip_depth_m - tip_velocity_m_s * h)
        else:
            h = t_s - self._t
            if h <= 0.0:
                return self._last
        self._t = t_s
        ax = self._axial
        f = ax.step(tip_depth_m, tip_velocity_m_s, h)
        ax.events.clear()
        lat = self._lateral(t_s, tip_depth_m, h)
        out = StepOutput(
            t_s=t_s, depth_m=tip_depth_m, velocity_m_s=tip_velocity_m_s, axial_force_n=f.axial_n,
            normal_force_n=f.normal_n, cutting_force_n=f.cutting_n, friction_force_n=f.shaft_friction_n,
            surface_displacement_m=f.surface_displacement_m,
            lateral_force_n=(lat * self._dir[0], lat * self._dir[1]),
            tip_deflection_m=(self._w * self._tip_ratio * self._dir[0], self._w * self._tip_ratio * self._dir[1]),
            punctured_layers=tuple(ax.punctured), in_contact=f.normal_n > 0.0,
        )
        self._last = out
        return out

    def _lateral(self, t: float, depth: float, h: float) -> float:
        """Advance the deflection at the attachment point; return the net lateral force of tissue on needle."""
        d = self.params.deflection
        attached = self._defl_on and self._axial.punctured[0] and depth >= d.attach_behind_tip_m
        if not attached:
            self._w = 0.0  # the elastic needle springs back once the subsystem lets go
            self._t_attached = 0.0
            return 0.0
        self._t_attached += h
        s = d.natural_length_m - self._w
        tw = self._t_attached ** d.cubic_time_power if d.cubic_time_power != 0 else 1.0
        drive = d.k * d.natural_length_m + d.a * tw * s**3 + d.forcing_amplitude_n * math.cos(d.forcing_omega_rad_s * t)
        # Implicit in the linear terms (needle stiffness, spring k, damper c), explicit in the cubic one.
        self._w = (d.c * self._w + h * drive) / (d.c + h * (d.k + self._k_needle))
        return self._w * self._k_needle
