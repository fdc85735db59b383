"""The unseen-run interval is the textbook prediction interval for one new draw:
``mean(e) ± t(0.975, n−1) · sd(e) · √(1 + 1/n)`` at 95 % — two-sided, and wider than the mean's confidence
interval by the new run's own scatter.  Checked on residuals whose figures are worked out by hand."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from pcnl_rig.analysis.interval import unseen_interval

#: Student's t, two-sided 95 % (0.975 quantile), 3 degrees of freedom — from a printed table.
T_975_3 = 3.182446


def _fitted(peak_error_n: float, band_offset_n: float) -> Any:
    """What the interval reads of one fitted run: its measured and predicted peak, and its force along depth
    (0–10 mm below a contact at 2 mm) against a prediction ``band_offset_n`` below it."""
    depth = np.linspace(0.0, 12.0, 121)
    predicted = 0.5 * depth
    return SimpleNamespace(
        measured_figures=SimpleNamespace(peak_force_n=10.0 + peak_error_n),
        predicted_figures=SimpleNamespace(peak_force_n=10.0),
        trace=SimpleNamespace(depth_mm=depth, force_n=predicted + band_offset_n),
        seg=SimpleNamespace(insertion_end_index=120, contact_depth_mm=2.0, insertion_mask=depth >= 2.0),
        predicted=predicted)


def test_the_peak_interval_is_the_two_sided_prediction_interval() -> None:
    errors = [1.0, -1.0, 2.0, -2.0]  # mean 0, sd √(10/3)
    iv = unseen_interval([_fitted(e, e) for e in errors])
    assert iv is not None and iv.n_runs == 4 and iv.level == 0.95
    expected = T_975_3 * math.sqrt(10.0 / 3.0) * math.sqrt(1.0 + 1.0 / 4.0)  # ≈ 6.496 N
    assert iv.peak_offset_n == pytest.approx(0.0, abs=1e-12)
    assert iv.peak_half_width_n == pytest.approx(expected, rel=1e-5)
    assert iv.peak(20.0) == pytest.approx((20.0 - expected, 20.0 + expected), rel=1e-5)
    # The band along the insertion: the same rule at every grid depth (here the same residuals everywhere).
    assert iv.band_half_width_n == pytest.approx(np.full(iv.grid_mm.size, expected), rel=1e-5)
    assert iv.grid_mm[0] == 0.0 and iv.grid_mm[-1] == pytest.approx(10.0)


def test_fewer_than_three_runs_give_no_interval() -> None:
    assert unseen_interval([_fitted(1.0, 0.0), _fitted(-1.0, 0.0)]) is None
