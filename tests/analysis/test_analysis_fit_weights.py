"""The fit's intervals on white noise: each phase weighted by its own noise, the effective sample count is the
number of samples (ρ ≈ 0: "nothing changes"), so a 95 % interval is ±t(0.975, thousands) ≈ ±1.96 standard errors —
neither the few-dof t of a mis-scaled count nor a pooled noise that lets a noisy phase widen a quiet one's interval.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from support.synthetic_trace import synthetic_trace

from pcnl_rig.analysis.fitting import fit_okamura
from pcnl_rig.analysis.okamura import OkamuraParams

#: The same made-up tissue as test_analysis_fit.py.
TRUTH = OkamuraParams(a1_n_per_mm=0.048, a2_n_per_mm2=0.0061, puncture_force_n=2.5, cutting_force_n=0.94,
                      friction_n_per_mm=0.0106, damping_n_s_per_mm2=0.002, retract_friction_n_per_mm=0.012,
                      retract_damping_n_s_per_mm2=0.001)


def _series(noise_n: float = 0.02) -> list:
    cases = [(2.0, 0.0), (5.0, 0.3), (10.0, -0.2), (20.0, 0.1)]
    return [synthetic_trace(TRUTH, speed, 40.0, contact_mm=c, noise_n=noise_n, seed=700 + i, name=f"w{i}",
                            fs_hz=250.0) for i, (speed, c) in enumerate(cases)]


def test_white_noise_intervals_are_1_96_standard_errors() -> None:
    fit = fit_okamura(_series(), jackknife=False)
    for name in ("a1_n_per_mm", "cutting_force_n", "friction_n_per_mm", "retract_friction_n_per_mm"):
        e = fit.estimates[name]
        assert e.method == "jacobian" and e.stderr > 0, name
        assert (e.ci_high - e.value) / e.stderr == pytest.approx(1.96, abs=0.01), name


def test_noise_added_to_the_retraction_leaves_the_advance_interval_alone() -> None:
    quiet = fit_okamura(_series(), jackknife=False)
    rng = np.random.default_rng(5)
    noisy = []
    for tr in _series():
        extra = np.where(tr.velocity_mm_s < 0.0, rng.normal(0.0, 0.2, len(tr)), 0.0)  # 10× the noise, retraction only
        noisy.append(replace(tr, force_n=tr.force_n + extra))
    loud = fit_okamura(noisy, jackknife=False)
    assert loud.estimates["retract_friction_n_per_mm"].stderr > 3 * quiet.estimates["retract_friction_n_per_mm"].stderr
    assert loud.estimates["friction_n_per_mm"].stderr == pytest.approx(quiet.estimates["friction_n_per_mm"].stderr,
                                                                       rel=0.25)
