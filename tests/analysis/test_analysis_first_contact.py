"""The first-contact figure compares like with like: the measured force is smoothed to take the sensor's noise out,
so the prediction is seen through the same smoothing.  A centred mean over the first puncture's sharp drop lowers
that peak; against the raw prediction the figure read ~0.45 N low on a noise-free match (gel10 at the thesis' 5.8
mm/s, sampled like an FT300: 100 Hz, σ = 0.5 N), and a simulated-rig trial failed the README flow's band for it."""

from __future__ import annotations

import numpy as np

from pcnl_rig.analysis.compare import compare_trace, first_contact_force
from pcnl_rig.analysis.trace import NeedleTrace, velocity_from_depth
from pcnl_rig.model import preset, simulate_insertion

RATE_HZ = 100.0
SIGMA_N = 0.5


def _ft300_like(seed: int) -> tuple[NeedleTrace, np.ndarray]:
    """A gel10 insertion at 5.8 mm/s sampled at 100 Hz with 1 s at rest first: the noisy trace and its clean force."""
    r = simulate_insertion(preset("gel10"), 5.8, 20.0, dwell_s=0.5, retract=True, dt_s=1 / RATE_HZ,
                           accel_mm_s2=500.0)
    rest = 100
    t = np.concatenate([(np.arange(rest) - rest) / RATE_HZ, r.t_s])
    depth = np.concatenate([np.full(rest, r.tip_depth_mm[0][0]), r.tip_depth_mm[0]])
    clean = np.concatenate([np.full(rest, r.axial_force_n[0][0]), r.axial_force_n[0]])
    noisy = clean + np.random.default_rng(seed).normal(0.0, SIGMA_N, t.size)
    return NeedleTrace(f"seed{seed}", t, depth, velocity_from_depth(t, depth), noisy), clean


def test_the_first_contact_prediction_is_seen_through_the_measurements_smoothing() -> None:
    diffs, raw_gaps = [], []
    for seed in range(5):
        trace, clean = _ft300_like(seed)
        c = compare_trace(trace, lambda _t, _s, clean=clean: clean.copy())  # a perfect model of this trace
        row = c.summary()
        assert c.seg.smooth_n > 1 and row["smoothed_noise_n"] < 0.2  # the figure is taken on a smoothed force
        assert row["first_contact_samples"] > 50  # 5 mm at 5.8 mm/s and 100 Hz: ~86 samples
        measured, predicted = c.measured_figures.first_contact_force_n, c.predicted_figures.first_contact_force_n
        diffs.append(measured - predicted)
        raw_gaps.append(first_contact_force(trace, c.seg, clean, c.seg.contact_depth_mm) - predicted)
    # A perfect model agrees with the measurement to the noise left after smoothing (mean of five: ~0.07 N)...
    assert abs(float(np.mean(diffs))) < 0.15, diffs
    # ...which the raw prediction would not: its peak stands ~0.45 N above the smoothed one.
    assert min(raw_gaps) > 0.3, raw_gaps
