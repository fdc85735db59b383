"""The Okamura-type axial force structure, evaluated along a measured trajectory.

Okamura, Simone & O'Leary (2004): before puncture the tissue is a nonlinear spring, ``a1·x + a2·x²`` with ``x`` the
tip travel since contact; the puncture happens when that force reaches the puncture threshold; after it the force is
a constant cutting force plus friction along the shaft in tissue, ``f_c + (C_p + b_p·v)·L``.  Retraction has no
cutting, only friction of the opposite sign, ``-(C_n + b_n·|v|)·L``.

The structure is the fitting surrogate of the analysis: it is linear in its parameters within each phase, so the fit is
fast and its confidence intervals are exact for white noise.  The fitted values map onto the model's tissue parameters
(see :mod:`pcnl_rig.analysis.params_map`).  While the needle stands still the Karnopp friction holds any force
between its static limits, so the structure makes no prediction there (NaN).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from pcnl_rig.analysis.trace import NeedleTrace

#: Parameter names with their units, in the order of :class:`OkamuraParams`.
UNITS: dict[str, str] = {
    "a1_n_per_mm": "N/mm",
    "a2_n_per_mm2": "N/mm²",
    "puncture_force_n": "N",
    "puncture_depth_mm": "mm",
    "cutting_force_n": "N",
    "friction_n_per_mm": "N/mm",
    "damping_n_s_per_mm2": "N·s/mm²",
    "retract_friction_n_per_mm": "N/mm",
    "retract_damping_n_s_per_mm2": "N·s/mm²",
}


@dataclass(frozen=True)
class OkamuraParams:
    """Parameters of the Okamura-type structure (mm, N, s)."""

    a1_n_per_mm: float
    a2_n_per_mm2: float
    puncture_force_n: float
    cutting_force_n: float
    friction_n_per_mm: float
    damping_n_s_per_mm2: float = 0.0
    retract_friction_n_per_mm: float = 0.0
    retract_damping_n_s_per_mm2: float = 0.0
    #: Depth of the puncture after contact: a consequence of a1, a2 and the threshold (kept for reporting).
    puncture_depth_mm: float = float("nan")

    def stiffness_force(self, x_mm: np.ndarray) -> np.ndarray:
        """Pre-puncture force at tip travel ``x_mm`` since contact (0 before contact)."""
        x = np.maximum(x_mm, 0.0)
        return self.a1_n_per_mm * x + self.a2_n_per_mm2 * x * x

    def puncture_travel_mm(self) -> float:
        """Travel since contact at which the stiffness force reaches the puncture threshold (inf if never)."""
        a, b, c = self.a2_n_per_mm2, self.a1_n_per_mm, -self.puncture_force_n
        if abs(a) < 1e-15:
            return -c / b if b > 0 else float("inf")
        disc = b * b - 4 * a * c
        if disc < 0:
            return float("inf")
        roots = [(-b + s * np.sqrt(disc)) / (2 * a) for s in (1.0, -1.0)]
        pos = [r for r in roots if r > 0]
        return float(min(pos)) if pos else float("inf")

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def predict_force(params: OkamuraParams, trace: NeedleTrace, contact_depth_mm: float, speed_mm_s: float,
                  motion_fraction: float = 0.3) -> np.ndarray:
    """Force the structure predicts at each sample of ``trace`` (NaN where the needle stands still in tissue).

    :param contact_depth_mm: depth at which the tip touches the tissue (from the segmentation of this trace).
    :param speed_mm_s: advance speed, to tell motion from standstill the way the segmentation does.
    """
    x = trace.depth_mm - contact_depth_mm
    v = trace.velocity_mm_s
    thr = motion_fraction * speed_mm_s
    advancing = v > thr
    retracting = v < -thr
    n = len(trace)
    out = np.full(n, np.nan)
    stiff = params.stiffness_force(x)
    crossed = advancing & (x > 0) & (stiff >= params.puncture_force_n)
    puncture_at = int(np.argmax(crossed)) if crossed.any() else n
    pre = np.arange(n) < puncture_at
    post = ~pre
    # Before the puncture: the spring, also while standing still (an elastic force is defined at rest).
    out[pre & ~retracting] = stiff[pre & ~retracting]
    out[pre & (x <= 0)] = 0.0
    adv_post = post & advancing
    per_mm = params.friction_n_per_mm + params.damping_n_s_per_mm2 * v[adv_post]
    out[adv_post] = params.cutting_force_n + per_mm * np.maximum(x[adv_post], 0)
    retr = retracting
    out[retr] = -(params.retract_friction_n_per_mm
                  + params.retract_damping_n_s_per_mm2 * np.abs(v[retr])) * np.maximum(x[retr], 0.0)
    out[post & (x <= 0) & ~advancing] = 0.0
    return out
