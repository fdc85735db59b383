"""The fit keeps the physical parameters physical: a tissue with no damping (and no velocity-dependent retraction
friction) is fitted with those terms at zero or above, never negative however the noise falls; only the curvature a2
may bend either way."""

from __future__ import annotations

from support.synthetic_trace import synthetic_trace

from pcnl_rig.analysis.fitting import fit_okamura
from pcnl_rig.analysis.okamura import OkamuraParams

#: Okamura-type liver values with the velocity terms set to zero, and a gel-like straight loading curve (a2 = 0).
UNDAMPED = OkamuraParams(a1_n_per_mm=0.048, a2_n_per_mm2=0.0, puncture_force_n=2.5, cutting_force_n=0.94,
                         friction_n_per_mm=0.0106, damping_n_s_per_mm2=0.0, retract_friction_n_per_mm=0.012,
                         retract_damping_n_s_per_mm2=0.0)
NONNEGATIVE = ("a1_n_per_mm", "puncture_force_n", "cutting_force_n", "friction_n_per_mm", "damping_n_s_per_mm2",
               "retract_friction_n_per_mm", "retract_damping_n_s_per_mm2")


def test_terms_that_are_zero_in_the_tissue_are_never_fitted_negative() -> None:
    for seed in range(2):
        traces = [synthetic_trace(UNDAMPED, speed, 30.0, noise_n=0.05, seed=10 * seed + i, name=f"s{i}", fs_hz=250.0)
                  for i, speed in enumerate((2.0, 5.0, 10.0))]
        fit = fit_okamura(traces)
        for name in NONNEGATIVE:
            assert fit.estimates[name].value >= 0.0, (seed, name, fit.estimates[name])
