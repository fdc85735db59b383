"""Punctures are found on the smoothed force: on a rig-like noisy stroke (FT300-like noise of 0.2 N, 0.2 mm of travel
per sample: 20 mm/s at 100 Hz) with one real 3 N puncture at 15 mm, exactly that one is found, on every seed — the
raw samples' scatter (several times the smoothed band) never counts as a drop."""

from __future__ import annotations

import numpy as np
import pytest

from pcnl_rig.analysis.detection import insertion_events


@pytest.mark.parametrize("seed", range(5))
def test_one_real_puncture_on_a_noisy_stroke_is_the_only_one_found(seed: int) -> None:
    rng = np.random.default_rng(seed)
    depth = np.arange(-10.0, 30.0, 0.2)                  # 10 mm in air, then 30 mm into gel
    force = np.where(depth > 0.0, 0.3 * depth, 0.0)      # stiffening 0.3 N/mm
    force = np.where(depth > 15.0, force - 3.0, force)   # the capsule gives way at 15 mm
    force = force + rng.normal(0.0, 0.2, depth.size)
    ev = insertion_events(depth, force)
    assert ev.touched
    assert len(ev.punctures) == 1, ev.puncture_depths_mm
    assert 13.5 <= ev.puncture_depths_mm[0] <= 15.2     # the smoothed peak lies a little before the drop
    assert ev.punctures[0].drop_n == pytest.approx(3.0, abs=1.0)
