"""The comparison's error figures against hand-computed values: a prediction off by a known constant."""

from __future__ import annotations

import numpy as np
import pytest
from support.synthetic_trace import synthetic_trace

from pcnl_rig.analysis.compare import compare_trace
from pcnl_rig.analysis.okamura import OkamuraParams
from pcnl_rig.analysis.trace import NeedleTrace

P = OkamuraParams(a1_n_per_mm=0.2, a2_n_per_mm2=0.0, puncture_force_n=1.5, cutting_force_n=0.4,
                  friction_n_per_mm=0.02, retract_friction_n_per_mm=0.02)


class _Offset:
    """Predicts the measured force plus a known offset pattern: the RMSE is then known exactly."""

    label = "offset"

    def __init__(self, offset: np.ndarray) -> None:
        self.offset = offset

    def __call__(self, trace: NeedleTrace, seg: object) -> np.ndarray:
        return trace.force_n + self.offset


@pytest.mark.parametrize("amplitude", [0.3, 2.0])
def test_rmse_is_the_root_of_the_mean_square_error(amplitude: float) -> None:
    trace = synthetic_trace(P, 5.0, 30.0, noise_n=0.02, seed=1)
    # Alternating ±amplitude: every squared error is amplitude², so the RMSE is amplitude (not amplitude², not 0).
    offset = amplitude * np.where(np.arange(trace.t_s.size) % 2 == 0, 1.0, -1.0)
    c = compare_trace(trace, _Offset(offset))
    assert c.rmse_n == pytest.approx(amplitude, rel=1e-9)
    assert c.rmse_insertion_n == pytest.approx(amplitude, rel=1e-9)
    assert c.correlation < 1.0
