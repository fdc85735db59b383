"""The detection module on FT300-level noise (σ = 0.5 N at 100 Hz) and on quiet 1 kHz data."""

from __future__ import annotations

import numpy as np
import pytest

from pcnl_rig.analysis.detection import first_above, left_noise_band, noise_band


def _ft300_like(contact_n: float, seed: int) -> np.ndarray:
    """2 s at rest, then 4 s of loading to ``contact_n`` (a soft first contact), at 100 Hz with σ = 0.5 N."""
    rng = np.random.default_rng(seed)
    rise = np.concatenate([np.zeros(200), np.linspace(0.0, contact_n, 400)])
    return rise + rng.normal(0.0, 0.5, rise.size)


def test_a_soft_contact_leaves_the_band_of_ft300_noise() -> None:
    for seed in range(5):
        assert left_noise_band(_ft300_like(1.5, seed), 100.0, quiet_samples=200, speed_mm_s=5.8)


def test_noise_alone_never_leaves_the_band() -> None:
    for seed in range(20):
        assert not left_noise_band(_ft300_like(0.0, seed), 100.0, quiet_samples=200, speed_mm_s=5.8)


def test_an_explicit_threshold_is_honoured() -> None:
    f = _ft300_like(1.5, 0)
    assert not left_noise_band(f, 100.0, quiet_samples=200, threshold_n=2.5, speed_mm_s=5.8)
    assert left_noise_band(f, 100.0, quiet_samples=200, threshold_n=0.8, speed_mm_s=5.8)


def test_smoothing_follows_the_noise() -> None:
    rng = np.random.default_rng(1)
    noisy = noise_band(rng.normal(0, 0.5, 300), 100.0, slice(0, 300), speed_mm_s=5.8)
    quiet = noise_band(rng.normal(0, 0.005, 3000), 1000.0, slice(0, 3000), speed_mm_s=5.0)
    assert noisy.smooth_n > 1 and noisy.smooth_n / 100.0 <= 1.0 / 5.8 + 0.011  # at most 1 mm of travel
    assert noisy.smoothed_sigma_n < 0.5 / np.sqrt(noisy.smooth_n) * 1.5
    assert quiet.smooth_n == 10  # 10 ms at 1 kHz: already far below the 0.05 N floor


def test_segment_honours_a_given_contact_threshold() -> None:
    from pcnl_rig.analysis.phases import SegmentOptions, segment
    from pcnl_rig.analysis.trace import NeedleTrace, velocity_from_depth

    t = np.arange(0, 6, 0.01)
    depth = np.clip(5.8 * (t - 2.0), -5.0, 23.0)
    force = _ft300_like(1.5, 3)
    force = np.concatenate([force, 1.5 + np.random.default_rng(3).normal(0, 0.5, t.size - force.size)])
    tr = NeedleTrace("ft300", t, depth, velocity_from_depth(t, depth), force)
    auto = segment(tr)
    low = segment(tr, SegmentOptions(contact_threshold_n=0.3))  # inside the noise band: taken as given
    high = segment(tr, SegmentOptions(contact_threshold_n=1.2))
    assert low.contact_index <= auto.contact_index <= high.contact_index
    assert high.contact_index > low.contact_index


def test_contact_is_a_rise_above_the_resting_level_not_above_zero() -> None:
    """A sensor that was not zeroed rests at an offset: only a rise from that level is contact, and the contact
    found is the same whatever the offset."""
    for seed in range(5):
        for offset in (-4.0, 4.0):
            assert not left_noise_band(_ft300_like(0.0, seed) + offset, 100.0, quiet_samples=200, speed_mm_s=5.8)
            assert left_noise_band(_ft300_like(1.5, seed) + offset, 100.0, quiet_samples=200, speed_mm_s=5.8)
    f = _ft300_like(1.5, 0)
    found = []
    for offset in (-4.0, 0.0, 4.0):
        band = noise_band(f + offset, 100.0, slice(0, 200), speed_mm_s=5.8)
        found.append(first_above(f + offset, band, band.contact_threshold(None), start=200))
    assert found[1] is not None and found[0] == found[1] == found[2]


def test_the_moving_average_leaves_a_missing_sample_out_of_its_neighbours() -> None:
    from pcnl_rig.analysis.detection import moving_average

    x = np.array([1.0, 2.0, np.nan, 4.0, 5.0, 6.0])
    out = moving_average(x, 3)
    assert np.isnan(out[2])  # stays missing
    assert out[1] == pytest.approx(1.5) and out[3] == pytest.approx(4.5)  # means of the finite neighbours
    assert out[4] == pytest.approx(5.0) and out[5] == pytest.approx(5.5)  # untouched by the gap; edge: 2 samples
    np.testing.assert_array_equal(moving_average(x, 1)[[0, 1, 3]], x[[0, 1, 3]])


def test_a_window_wider_than_the_samples_averages_what_there_is() -> None:
    from pcnl_rig.analysis.detection import moving_average

    x = np.array([1.0, 2.0, 3.0, 6.0])
    out = moving_average(x, 999)
    assert out.shape == x.shape
    # Clamped to the four samples: as any even window, two samples back and one ahead, the edges what there is.
    np.testing.assert_allclose(out, [1.5, 2.0, 3.0, 11.0 / 3.0])
    np.testing.assert_allclose(out, moving_average(x, 4))


def test_the_run_summary_of_an_insertion_tripped_in_its_first_samples() -> None:
    # From a loaded test run: the stream went stale 0.15 s into the insert, with the tip hardly moving; the depth
    # steps of 1.5 µm gave a 999-sample smoothing window for 14 samples, and the run summary raised ValueError in
    # the trip's handling, which then recorded that instead of the trip.
    from pcnl_rig.experiment.metrics import insertion_metrics

    d = np.array([-4.852, -4.678, -4.677, -4.675, -4.674, -4.672, -4.671, -4.669, -4.668, -4.666, -4.665, -4.664,
                  -4.664, -4.664])
    f = np.array([-0.314, 0.416, 0.256, 0.296, -0.744, 0.556, -0.114, -0.834, -1.044, 0.056, -0.414, -1.464,
                  -0.714, -0.064])
    m = insertion_metrics(d, f, 40.0)
    assert m.samples == 14 and m.max_depth_mm == pytest.approx(-4.664)
    assert not m.touched and m.puncture_depths_mm == ()
