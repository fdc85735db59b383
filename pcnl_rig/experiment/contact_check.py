"""Did the needle touch gel?  A per-trial check that a trial which met no gel is not reported as a success.

A trial is ``no_contact`` when its axial force never leaves the sensor's noise band over the part of the insertion
where the protocol says gel is (tip below the site's surface) *and* the model says the force there would clearly
leave that band.  When the model expects a force too small to tell from the noise (a very fast, shallow insertion
where the FT300's 100 Hz sampling sees a few samples of friction), there is no verdict and the trial keeps its status.

The statistic is a moving mean of the zeroed force, in two windows: :data:`SHORT_WINDOW` samples (0.1 s at 100 Hz: a
first-contact peak lasts about that long at the thesis' speeds) and every in-gel sample (a sustained friction force).
The force is zeroed on the mean of ``n_zero`` samples at the stand-off just before the insertion (σ, their spread, is
the sensor's noise with the needle in air), so the mean of a window of ``w`` samples has noise ``σ·√(1/w + 1/n_zero)``.
The model's curve, read at the measured depths (so it is sampled as the sensor samples), goes through the same
windows; the model is *confident* when its statistic reaches :data:`CONFIDENCE` × the band in either window.

"Did the force leave its noise band" is the question :func:`pcnl_rig.analysis.detection.left_noise_band` answers, and
the band is detection's (:func:`window_band_n`: its ``BAND_SIGMAS`` and its floor, through its :class:`NoiseBand`), so
a trial is not "touched" by one rule and "no contact" by another.  What the check keeps of its own is the statistic:
the baseline is the zeroing the force is measured from (its error in the band), and one window spans every in-gel
sample.  Detection's smoothing is capped at a millimetre of travel so that puncture drops survive it; through that
window alone the FT300's band (about 0.7–2.5 N from 5.8 to 160 mm/s) stays above half the gel10 model's ~1.1 N
first contact, so the check would never be confident; the whole in-gel mean (band ~0.3 N at 5.8 mm/s) is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pcnl_rig.analysis.detection import NoiseBand
from pcnl_rig.experiment.predict import PredictedCurve
from pcnl_rig.recording.recorder import NO_CONTACT, RunStatus

#: The model must expect at least this multiple of the band before a quiet trace counts as "no gel": a real contact
#: then reads inside the band only with p = Φ(−BAND_SIGMAS) per window (a margin of another band; ≈ 3e-7 at 5 σ).
CONFIDENCE = 2.0
#: The short moving-mean window (samples): 0.1 s at the FT300's 100 Hz.
SHORT_WINDOW = 10


@dataclass(frozen=True, slots=True)
class ContactVerdict:
    """The check's figures: ``contact`` is True / False, or None when the model cannot tell gel from noise."""

    contact: bool | None
    #: Largest |windowed mean| of the measured force in gel, and the band it is compared with, per window (N).
    measured_n: tuple[float, ...] = ()
    band_n: tuple[float, ...] = ()
    #: The model's windowed mean at the measured depths (N), per window.
    expected_n: tuple[float, ...] = ()
    windows: tuple[int, ...] = ()
    in_gel_samples: int = 0

    @property
    def no_contact(self) -> bool:
        return self.contact is False

    def reason(self) -> str:
        """One line for the index, the run_stop and the console."""
        if not self.windows:
            return "no force samples below the site's surface"
        i = int(np.argmax(np.asarray(self.expected_n) / np.asarray(self.band_n)))
        return (f"no contact: the force never left the noise band (±{self.band_n[i]:.2f} N over {self.windows[i]} "
                f"samples; largest {self.measured_n[i]:.2f} N) where the protocol puts gel, while the model expects "
                f"{self.expected_n[i]:.2f} N: is there gel under this site, and is its surface where the protocol "
                "says?")


def window_band_n(noise_sd_n: float, window: int, zero_samples: int) -> float:
    """Half-width of the no-contact band of a moving mean of ``window`` zeroed samples (N): detection's contact
    threshold for that smoothing, its σ being ``noise_sd_n·√(1/window + 1/zero_samples)``.

    Pure noise leaves a band of ``BAND_SIGMAS`` σ of the windowed mean with p = 2·Φ(−BAND_SIGMAS) per window
    (≈ 6e-7 at 5 σ), so a quiet trace of a few hundred overlapping windows is still called quiet; a noiseless sensor
    (a double with noise off) still gets detection's floor.
    """
    sigma = noise_sd_n if math.isfinite(noise_sd_n) else 0.0
    smoothed = sigma * math.sqrt(1.0 / max(window, 1) + 1.0 / max(zero_samples, 1))
    band = NoiseBand(baseline_n=0.0, sigma_n=sigma, smooth_n=window, smoothed_sigma_n=smoothed)
    return band.contact_threshold(None)


def _max_windowed_mean(values: np.ndarray, window: int) -> float:
    kernel = np.ones(window) / window
    return float(np.max(np.abs(np.convolve(values, kernel, mode="valid"))))


def check_contact(depth_mm: np.ndarray, force_n: np.ndarray, *, noise_sd_n: float, zero_samples: int,
                  predicted: PredictedCurve | None) -> ContactVerdict:
    """The verdict for one insertion from its (depth, zeroed axial force) samples in time order.

    :param noise_sd_n: the standard deviation of the axial force with the needle in air (from the zeroing).
    :param zero_samples: how many samples the zeroing averaged (its offset's own error is ``σ/√zero_samples``).
    :param predicted: the model's curve for this insertion; without one there is no verdict.
    """
    d = np.asarray(depth_mm, dtype=float)
    f = np.asarray(force_n, dtype=float)
    keep = np.isfinite(d) & np.isfinite(f)
    d, f = d[keep], f[keep]
    gel = d > 0.0
    n = int(np.count_nonzero(gel))
    if predicted is None or predicted.depth_mm.size < 2 or n == 0:
        return ContactVerdict(None, in_gel_samples=n)
    measured = f[gel]
    order = np.argsort(predicted.depth_mm, kind="stable")
    model = np.interp(d[gel], predicted.depth_mm[order], predicted.axial_force_n[order])
    windows = tuple(sorted({min(SHORT_WINDOW, n), n}))
    bands = tuple(window_band_n(noise_sd_n, w, zero_samples) for w in windows)
    got = tuple(_max_windowed_mean(measured, w) for w in windows)
    expected = tuple(_max_windowed_mean(model, w) for w in windows)
    confident = any(e >= CONFIDENCE * b for e, b in zip(expected, bands, strict=True))
    touched = any(g > b for g, b in zip(got, bands, strict=True))
    return ContactVerdict(touched if confident else None, got, bands, expected, windows, n)


def completed_status(verdict: ContactVerdict | None) -> tuple[RunStatus, str]:
    """Status and reason of a trial that ran every phase: ``no_contact`` when the check says so, else ``success``."""
    if verdict is not None and verdict.no_contact:
        return NO_CONTACT, verdict.reason()
    return "success", ""
