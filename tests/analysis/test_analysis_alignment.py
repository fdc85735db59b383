"""Imported displacement has an arbitrary origin: aligned on the detected contact, the model's prediction does not
depend on where that origin was, and still matches the measurement it was simulated from."""

from __future__ import annotations

import numpy as np
from analysis_helpers import model_trace

from pcnl_rig.analysis.compare import compare_trace
from pcnl_rig.analysis.phases import segment
from pcnl_rig.analysis.predict import ModelPredictor
from pcnl_rig.analysis.trace import NeedleTrace
from pcnl_rig.model import preset


def _shifted(trace: NeedleTrace, mm: float) -> NeedleTrace:
    return NeedleTrace(trace.name, trace.t_s, trace.depth_mm + mm, trace.velocity_mm_s, trace.force_n)


def test_the_prediction_aligned_on_the_contact_ignores_the_displacement_origin() -> None:
    params = preset("gel10")
    trace = model_trace(params, 10.0, 25.0, seed=4)
    predictor = ModelPredictor(params, align_contact=True)
    base = predictor(trace, segment(trace))
    for shift in (-15.0, 12.0):
        moved = _shifted(trace, shift)
        seg = segment(moved)
        assert abs(seg.contact_depth_mm - segment(trace).contact_depth_mm - shift) < 1e-9  # the contact moved along
        got = predictor(moved, seg)
        assert np.nanmax(np.abs(got - base)) < 0.05, shift
        # And it still reproduces the force it was simulated from (white noise of 0.02 N on top).
        c = compare_trace(moved, predictor)
        assert c.rmse_insertion_n < 0.15, (shift, c.rmse_insertion_n)  # 0.04 N when aligned
