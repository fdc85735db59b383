"""The no-contact check on FT300-level noise (σ = 0.5 N at 100 Hz, seeded): quiet traces where the model expects gel
are no_contact, traces with the model's force are contact, and a model force too small to tell gives no verdict.
Its band is detection's (one ``BAND_SIGMAS``, one floor), so the check and ``left_noise_band`` cannot disagree on it."""

from __future__ import annotations

import numpy as np
import pytest

from pcnl_rig.analysis import detection
from pcnl_rig.experiment.contact_check import check_contact, window_band_n
from pcnl_rig.experiment.predict import model_params, predict_curve

SIGMA_N = 0.5  # the FT300 datasheet's noise level, as the simulated sensor has it


def _trace(speed_mm_s: float, depth_mm: float, seed: int, with_gel: bool) -> tuple[np.ndarray, np.ndarray]:
    """A sampled insertion from 10 mm above the surface: the model's force (or none) plus seeded sensor noise."""
    curve = predict_curve(model_params("gel10"), speed_mm_s, depth_mm, accel_mm_s2=2000.0, standoff_mm=10.0)
    t = np.arange(0.0, float(curve.t_s[-1]), 0.01)  # 100 Hz
    depth = np.interp(t, curve.t_s, curve.depth_mm)
    force = np.interp(t, curve.t_s, curve.axial_force_n) if with_gel else np.zeros_like(t)
    return depth, force + np.random.default_rng(seed).normal(0.0, SIGMA_N, t.size)


ZERO = 100  # the shipped protocols zero on 100 samples


@pytest.mark.parametrize("seed", range(20))
@pytest.mark.parametrize("speed", [5.8, 9.3, 22.5, 60.0, 160.0])
def test_noise_only_where_model_expects_gel_is_no_contact_and_gel_is_contact(speed: float, seed: int) -> None:
    curve = predict_curve(model_params("gel10"), speed, 20.0, accel_mm_s2=2000.0, standoff_mm=10.0)
    depth, quiet = _trace(speed, 20.0, seed, with_gel=False)
    verdict = check_contact(depth, quiet, noise_sd_n=SIGMA_N, zero_samples=ZERO, predicted=curve)
    depth, touched = _trace(speed, 20.0, seed, with_gel=True)
    assert check_contact(depth, touched, noise_sd_n=SIGMA_N, zero_samples=ZERO, predicted=curve).contact is not False
    if speed <= 22.5:
        # Long enough in the gel for the model's force to stand out of the noise: a verdict either way.
        assert verdict.contact is False, verdict
        assert "no contact" in verdict.reason() and "N" in verdict.reason()
        assert check_contact(depth, touched, noise_sd_n=SIGMA_N, zero_samples=ZERO, predicted=curve).contact is True
    else:
        # 10–35 samples in the gel: noise could hide the model's force, so a quiet trace gets no verdict, never True.
        assert verdict.contact is not True, verdict


def test_noiseless_sensor_still_has_a_band() -> None:
    curve = predict_curve(model_params("gel10"), 20.0, 20.0, accel_mm_s2=2000.0, standoff_mm=10.0)
    depth, _ = _trace(20.0, 20.0, 0, with_gel=False)
    quiet = np.full(depth.size, 0.01)  # the noiseless double's reading beside the gel
    assert check_contact(depth, quiet, noise_sd_n=0.0, zero_samples=ZERO, predicted=curve).contact is False
    depth, _ = _trace(20.0, 20.0, 0, with_gel=True)
    force = np.interp(depth, curve.depth_mm, curve.axial_force_n)
    assert check_contact(depth, force, noise_sd_n=0.0, zero_samples=ZERO, predicted=curve).contact is True


def test_no_verdict_without_a_model_or_when_the_model_expects_less_than_the_noise() -> None:
    depth, quiet = _trace(20.0, 20.0, 1, with_gel=False)
    assert check_contact(depth, quiet, noise_sd_n=SIGMA_N, zero_samples=ZERO, predicted=None).contact is None
    curve = predict_curve(model_params("gel10"), 20.0, 20.0, accel_mm_s2=2000.0, standoff_mm=10.0)
    # A sensor ten times noisier than the FT300: the model's ~1 N cannot be told from that noise.
    loud = quiet * 10.0
    assert check_contact(depth, loud, noise_sd_n=10 * SIGMA_N, zero_samples=ZERO, predicted=curve).contact is None
    # Never below the surface (a trial stopped in the air): nothing to judge.
    air = depth < 0
    assert check_contact(depth[air], quiet[air], noise_sd_n=SIGMA_N, zero_samples=ZERO, predicted=curve).contact is None


def test_the_band_is_detections_noise_band_of_the_windowed_mean(monkeypatch: pytest.MonkeyPatch) -> None:
    # σ of a mean of w zeroed samples is σ·√(1/w + 1/n_zero); the band is detection's BAND_SIGMAS of it.
    sigmas, windowed = detection.BAND_SIGMAS, SIGMA_N * np.sqrt(1 / 10 + 1 / ZERO)
    assert window_band_n(SIGMA_N, 10, ZERO) == pytest.approx(sigmas * windowed)
    # One owner: a change of detection's figure is the check's change too.
    monkeypatch.setattr(detection, "BAND_SIGMAS", 2 * sigmas)
    assert window_band_n(SIGMA_N, 10, ZERO) == pytest.approx(2 * sigmas * windowed)


def test_a_noiseless_sensor_gets_detections_floor_and_both_agree_on_it() -> None:
    assert window_band_n(0.0, 10, ZERO) == detection.DEFAULT_CONTACT_N
    assert window_band_n(float("nan"), 10, ZERO) == detection.DEFAULT_CONTACT_N
    curve = predict_curve(model_params("gel10"), 20.0, 20.0, accel_mm_s2=2000.0, standoff_mm=10.0)
    depth, _ = _trace(20.0, 20.0, 0, with_gel=False)
    air = int(np.count_nonzero(depth <= 0.0))
    for level, touched in ((0.6 * detection.DEFAULT_CONTACT_N, False), (1.6 * detection.DEFAULT_CONTACT_N, True)):
        force = np.where(depth > 0.0, level, 0.0)  # a steady rise in the gel on a noiseless double
        assert check_contact(depth, force, noise_sd_n=0.0, zero_samples=ZERO, predicted=curve).contact is touched
        assert detection.left_noise_band(force, 100.0, quiet_samples=air, speed_mm_s=20.0) is touched
