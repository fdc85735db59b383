"""Phase segmentation on synthetic insertions with known contact and puncture."""

from __future__ import annotations

import numpy as np
import pytest
from support.synthetic_trace import synthetic_trace

from pcnl_rig.analysis.okamura import OkamuraParams
from pcnl_rig.analysis.phases import Phase, SegmentOptions, segment
from pcnl_rig.analysis.trace import NeedleTrace
from pcnl_rig.errors import RigError

P = OkamuraParams(a1_n_per_mm=0.2, a2_n_per_mm2=0.0, puncture_force_n=1.5, cutting_force_n=0.4,
                  friction_n_per_mm=0.02, retract_friction_n_per_mm=0.02)


def test_phases_follow_each_other_in_order() -> None:
    tr = synthetic_trace(P, 5.0, 30.0, contact_mm=1.0, noise_n=0.01, seed=3)
    seg = segment(tr)
    order = [Phase.APPROACH, Phase.CONTACT, Phase.PUNCTURE, Phase.ADVANCE, Phase.DWELL, Phase.RETRACTION,
             Phase.WITHDRAWN]
    seen = [Phase(seg.labels[0])]
    for lab in seg.labels[1:]:
        if Phase(lab) != seen[-1]:
            seen.append(Phase(lab))
    assert seen == order


def test_contact_and_puncture_land_where_they_were_put() -> None:
    tr = synthetic_trace(P, 5.0, 30.0, contact_mm=1.0, noise_n=0.01, seed=4)
    seg = segment(tr)
    # Contact is detected once the force leaves the noise band: late by at most threshold / stiffness.
    assert 1.0 <= seg.contact_depth_mm <= 1.0 + 0.06 / P.a1_n_per_mm + 0.05
    assert len(seg.punctures) == 1
    p = seg.punctures[0]
    assert p.depth_mm == pytest.approx(1.0 + P.puncture_travel_mm(), abs=0.05)
    assert p.force_n == pytest.approx(P.puncture_force_n, abs=0.05)
    assert p.drop_n == pytest.approx(P.puncture_force_n - P.cutting_force_n - P.friction_n_per_mm * 7.5, abs=0.1)
    assert seg.speed_mm_s == pytest.approx(5.0, rel=0.01)


def test_slow_relaxation_and_end_of_stroke_are_not_punctures() -> None:
    # A force that sags slowly over 10 mm (relaxation, not a puncture), then falls as the arm stops.
    t = np.arange(0, 8, 0.002)
    depth = np.clip(5.0 * (t - 0.5), -1.0, 30.0)
    v = np.gradient(depth, t)
    f = np.where(depth > 0, 0.05 * depth, 0.0)
    f = np.where(depth > 15, 0.75 - 0.03 * (depth - 15), f)
    f = np.where(v < 1.0, f * np.exp(-(t - 6.5).clip(0) * 5), f)
    # Drops only: the bend at 15 mm is a knee by definition (the default takes it as the first puncture).
    seg = segment(NeedleTrace("sag", t, depth, v, f), SegmentOptions(knee_ratio=None))
    assert seg.punctures == ()
    assert seg.first_puncture is None
    assert not seg.mask(Phase.ADVANCE).any()


def test_threshold_options_change_what_counts() -> None:
    tr = synthetic_trace(P, 5.0, 30.0, contact_mm=1.0, noise_n=0.01, seed=5)
    assert len(segment(tr, SegmentOptions(puncture_drop_n=5.0, knee_ratio=None)).punctures) == 0


def test_trace_that_never_moves_or_touches_is_refused() -> None:
    t = np.linspace(0, 1, 200)
    with pytest.raises(RigError, match="never advances"):
        segment(NeedleTrace("still", t, np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)))
    depth = 5 * t
    with pytest.raises(RigError, match="no tissue contact"):
        segment(NeedleTrace("air", t, depth, np.full_like(t, 5.0), np.zeros_like(t)))


def test_knee_counts_as_puncture_by_default_and_not_with_drops_only() -> None:
    # Tissue that gives way without a drop: steep loading to 0.45 N at 1.5 mm, then cutting + friction from there.
    knee = OkamuraParams(a1_n_per_mm=0.3, a2_n_per_mm2=0.0, puncture_force_n=0.45, cutting_force_n=0.45,
                         friction_n_per_mm=0.01, retract_friction_n_per_mm=0.01)
    tr = synthetic_trace(knee, 5.0, 30.0, contact_mm=0.0, noise_n=0.005, seed=6)
    assert segment(tr, SegmentOptions(knee_ratio=None)).punctures == ()
    seg = segment(tr)
    assert len(seg.punctures) == 1
    assert seg.punctures[0].depth_mm == pytest.approx(1.5, abs=0.3)
    assert seg.punctures[0].drop_n == 0.0


def test_a_burst_after_a_stall_is_spread_over_the_gap() -> None:
    from pcnl_rig.analysis.trace import retime_bursts

    period = 0.01
    t = list(np.arange(0, 0.5, period))
    # The host stalled 200 ms; the 20 frames of the stall arrive within 2 ms afterwards.
    t_stall = t[-1]
    t += [t_stall + 0.2 + 0.0001 * k for k in range(20)]
    t += list(t[-1] + period * np.arange(1, 20))
    t_arr = np.asarray(t)
    true_depth = 20.0 * t_arr  # 20 mm/s ...
    depth = true_depth.copy()
    burst = slice(50, 70)
    depth[burst] = 20.0 * (t_stall + 0.2)  # ... but the burst's samples all read the newest robot state
    out, fixed = retime_bursts(t_arr, depth)
    assert np.all(np.diff(out) > 0)
    assert np.allclose(np.diff(fixed) / np.diff(out), 20.0, rtol=0.2)  # the needle moves on, it does not jump
    assert np.diff(out).max() < 2.5 * period  # no gap left, no burst left
    assert out[-1] == pytest.approx(t[-1]) and out[0] == 0.0  # the ends stay where they were
    uniform = np.arange(0, 1, 0.001)
    t_same, d_same = retime_bursts(uniform, 5.0 * uniform)
    assert np.array_equal(t_same, uniform) and np.array_equal(d_same, 5.0 * uniform)  # lab data is left alone


def test_a_registered_trial_measures_depths_from_its_surface_even_across_a_gap() -> None:
    # A rig trial registers the surface (3 mm here); a busy host once left no sample between 2 and 5.1 mm, and the
    # first sample past the surface became the origin: a 30 mm insertion then read 27.9 mm deep.
    tr = synthetic_trace(P, 5.0, 30.0, contact_mm=3.0, noise_n=0.01, seed=5)
    keep = (tr.depth_mm <= 2.0) | (tr.depth_mm >= 5.1)
    gap = NeedleTrace(tr.name, tr.t_s[keep], tr.depth_mm[keep], tr.velocity_mm_s[keep], tr.force_n[keep])
    seg = segment(gap, SegmentOptions(surface_depth_mm=3.0))
    assert seg.contact_depth_mm == 3.0
    assert gap.depth_mm[seg.contact_index] >= 5.1  # the first sample past the surface, after the gap
    assert gap.depth_mm[seg.insertion_end_index] - seg.contact_depth_mm == pytest.approx(27.0, abs=0.01)
