"""The no-contact check's band includes the zeroing's own error: the offset is the mean of ``n_zero`` noisy samples,
so every later force carries an error of σ/√n_zero that no window averages away.  A trace in air offset by three
such errors (an unlucky but honest zeroing) must still read as "no contact", whatever the window length."""

from __future__ import annotations

import numpy as np

from pcnl_rig.experiment.contact_check import check_contact
from pcnl_rig.experiment.predict import PredictedCurve


def test_a_zeroing_error_within_its_own_noise_is_not_contact() -> None:
    sigma, n_zero, n_gel = 0.5, 100, 1000
    rng = np.random.default_rng(19)
    depth = np.concatenate([np.linspace(-5.0, 0.0, 100), np.linspace(0.01, 20.0, n_gel)])
    zero_error = 3.0 * sigma / np.sqrt(n_zero)                  # 0.15 N: the offset's error, three of its σ
    force = zero_error + rng.normal(0.0, sigma, depth.size)     # no gel: only noise and the zero's error
    model = PredictedCurve(t_s=np.linspace(0.0, 1.0, 50), depth_mm=np.linspace(0.0, 20.0, 50),
                           axial_force_n=np.linspace(0.0, 5.0, 50))
    v = check_contact(depth, force, noise_sd_n=sigma, zero_samples=n_zero, predicted=model)
    assert v.contact is False and v.no_contact
    assert v.windows == (10, n_gel)
    # The long window's band holds the zero's error: 4.5 σ √(1/1000 + 1/100) ≈ 0.24 N, above 0.15 N.
    assert v.band_n[1] > zero_error + 4 * sigma / np.sqrt(n_gel)
    # A trace that does meet gel (0.5 N over the last half) is contact with the same band.
    touched = force + np.where(depth > 10.0, 0.5, 0.0)
    assert check_contact(depth, touched, noise_sd_n=sigma, zero_samples=n_zero, predicted=model).contact is True
