"""The one owner of what "contact", "noise band" and "puncture" mean on a measured force.

Every consumer — the run summary (:mod:`pcnl_rig.experiment.metrics`), ``index.csv``, ``compare``, the reports and
the no-contact check — asks this module, so a trial gets the same contact and the same punctures everywhere.

The rules, and why:

- **Smoothing matched to the sensor.**  The FT300 streams Fz at 100 Hz with σ ≈ 0.5 N; the lab's 1 kHz data has
  σ ≈ 0.005 N.  A fixed window in samples suits neither, so the window is chosen from the measured noise: long enough
  that the :data:`BAND_SIGMAS`-σ band of the *smoothed* force comes down to the requested threshold, but never longer
  than :data:`MAX_SMOOTH_MM` of tip travel (a puncture drop happens within a millimetre or two and must survive it)
  nor :data:`MAX_SMOOTH_S`.  A moving mean of n white samples has σ/√n.
- **Thresholds on the smoothed signal.**  The noise band is ``BAND_SIGMAS`` × the smoothed force's σ before motion.
  An explicit threshold given by the user is honoured as given (a warning line says when it lies inside the band).
- **The recorded trajectory where it helps.**  When the run's depth is registered to the surface (a rig run), the
  contact is where the commanded tip reaches the surface; the force only confirms it (:func:`left_noise_band`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

#: Half-width of the noise band in standard deviations of the smoothed force.  5 σ: a false contact on a few
#: thousand (correlated) smoothed samples is unlikely, and a 1.5 N first contact on the FT300 is still seen.
BAND_SIGMAS = 5.0
#: The smoothing window never spans more tip travel than this (mm; half the puncture window) ...
MAX_SMOOTH_MM = 1.0
#: ... nor more time than this (s).
MAX_SMOOTH_S = 0.2
#: Nor fewer samples than this time (s): the 1 kHz lab data is smoothed over 10 ms as before.
MIN_SMOOTH_S = 0.01
#: Force band a well-resolved contact must leave, when the noise is far below it (N).
DEFAULT_CONTACT_N = 0.05
#: Smallest drop that counts as a puncture when the noise is far below it (N).
DEFAULT_PUNCTURE_DROP_N = 0.1


@dataclass(frozen=True)
class PunctureEvent:
    """One puncture: the peak before a drop and the bottom of the drop."""

    index: int
    t_s: float
    depth_mm: float
    force_n: float
    drop_n: float
    trough_index: int


def _rolling_max_trailing(x: np.ndarray, n: int) -> np.ndarray:
    """Maximum of the last ``n`` samples at each index (inclusive)."""
    padded = np.concatenate([np.full(n - 1, -np.inf), x])
    return sliding_window_view(padded, n).max(axis=1)


def find_punctures(force: np.ndarray, depth: np.ndarray, t: np.ndarray, start: int, stop: int, drop_n: float,
                   window_samples: int) -> list[PunctureEvent]:
    """Sharp drops of ``force`` between ``start`` and ``stop``: a fall of ``drop_n`` within ``window_samples``."""
    seg = force[start:stop]
    if seg.size < 3:
        return []
    w = max(2, window_samples)
    trailing = _rolling_max_trailing(seg, w)
    candidates = np.flatnonzero(seg <= trailing - drop_n)
    events: list[PunctureEvent] = []
    next_allowed = 0
    for c in (int(i) for i in candidates):
        if c < next_allowed:
            continue
        # The peak must lie after the previous drop, or one drop would be counted again.
        lo = max(next_allowed, c - w + 1)
        peak = lo + int(np.argmax(seg[lo:c + 1]))
        if seg[peak] - seg[c] < drop_n:
            continue
        hi = min(seg.size, peak + w + 1)
        trough = peak + int(np.argmin(seg[peak:hi]))
        events.append(PunctureEvent(index=start + peak, t_s=float(t[start + peak]), depth_mm=float(depth[start + peak]),
                                    force_n=float(seg[peak]), drop_n=float(seg[peak] - seg[trough]),
                                    trough_index=start + trough))
        next_allowed = max(trough, c) + 1
    return events


def moving_average(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average over ``n`` samples (edges use the samples available).

    A sample that is not finite (a prediction outside its range, a reading lost) stays NaN and is left out of its
    neighbours' means rather than spread over ``n`` of them.
    """
    x = np.asarray(x, dtype=float)
    ok = np.isfinite(x)
    # Never wider than the samples: np.convolve's "same" is as long as the longer input, so a window wider than a
    # short stroke (an insertion tripped in its first 0.15 s, its depth steps tiny) came back as the window's length.
    n = min(n, x.size)
    if n <= 1:
        return np.where(ok, x, np.nan)
    kernel = np.ones(n)
    num = np.convolve(np.where(ok, x, 0.0), kernel, mode="same")
    den = np.convolve(ok.astype(float), kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(ok, num / den, np.nan)


def force_at_depths(curve_depth_mm: np.ndarray, curve_force_n: np.ndarray, depth_mm: np.ndarray) -> np.ndarray:
    """A predicted insertion curve (force against depth, in time order) read at ``depth_mm``: its advancing part up
    to its deepest point, interpolated on depth (NaN beyond it).

    Read on depth, a prediction made for the protocol's trajectory meets each recorded sample where the tip was, at
    the model's own resolution: read on time it is off by however late the arm started, and recorded at 100 Hz it
    misses the puncture's sharp peak.
    """
    d = np.asarray(curve_depth_mm, dtype=float)
    f = np.asarray(curve_force_n, dtype=float)
    if d.size < 2:
        return np.full(np.shape(depth_mm), np.nan)
    deepest = int(np.argmax(d))
    d, f = d[:deepest + 1], f[:deepest + 1]
    # Monotone in depth (the arm never backs up while inserting): equal depths keep their last force.
    keep = np.append(np.diff(d) > 0, True)
    d, f = d[keep], f[keep]
    x = np.asarray(depth_mm, dtype=float)
    out = np.interp(x, d, f)
    out[(x > d[-1]) | ~np.isfinite(x)] = np.nan
    return out


#: How far the sensor's zero wanders during one stroke (σ, N): the FT300 drifts by up to 0.3 N/min and wanders by
#: a few newtons over tens of minutes (the reference; the double models both), i.e. a tenth of a newton or so in the
#: 10–20 s between a trial's zeroing and its deepest point.  Left out, the model's peak range held 72 % of the
#: measured peaks at 5 mm/s on the simulated rig (benchmarks/truth.py), for 95 % stated.
ZERO_DRIFT_SD_N = 0.1

#: Draws of the sensor's noise through which a prediction's peak is taken (seeded: the figure is reproducible).
PEAK_NOISE_DRAWS = 1000


def peak_as_measured(force: np.ndarray, mask: np.ndarray, noise_n: float, smooth_n: int, seed: int = 0, *,
                     offset_n: float = 0.0, offset_sd_n: float = 0.0) -> tuple[float, float, float]:
    """Median and 95 % range of the peak a sensor with white noise ``noise_n`` (σ per sample) would report for
    ``force``: the largest of its samples in ``mask`` after the measurement's moving mean over ``smooth_n``.

    :param offset_n: the zero error the record shows (its force at rest), added to every draw.
    :param offset_sd_n: how well that offset is known (σ), drawn once per draw: a zero taken on a hundred samples
        is off by a few hundredths of a newton, and that moves the whole stroke, its peak with it.

    Without noise (σ 0 or unknown) the three are the smoothed force's peak.
    """
    idx = np.flatnonzero(mask & np.isfinite(force))
    nan = float("nan")
    if idx.size == 0:
        return nan, nan, nan
    lo, hi = max(0, int(idx[0]) - smooth_n), min(force.size, int(idx[-1]) + smooth_n + 1)
    seg = np.nan_to_num(force[lo:hi], nan=0.0)
    inside = mask[lo:hi] & np.isfinite(force[lo:hi])
    seg = seg + (offset_n if math.isfinite(offset_n) else 0.0)
    if not (math.isfinite(noise_n) and noise_n > 0):
        peak = float(moving_average(seg, smooth_n)[inside].max())
        return peak, peak, peak
    rng = np.random.default_rng(seed)
    draws = seg + rng.normal(0.0, noise_n, (PEAK_NOISE_DRAWS, seg.size))
    if math.isfinite(offset_sd_n) and offset_sd_n > 0:
        draws += rng.normal(0.0, offset_sd_n, (PEAK_NOISE_DRAWS, 1))
    n = min(smooth_n, seg.size)
    if n > 1:
        # moving_average's centred window, on every draw at once (a running sum; the edges average what is there).
        c = np.concatenate([np.zeros((draws.shape[0], 1)), np.cumsum(draws, axis=1)], axis=1)
        i = np.arange(seg.size)
        lo_i = np.clip(i - n // 2, 0, seg.size)
        hi_i = np.clip(i - n // 2 + n, 0, seg.size)
        draws = (c[:, hi_i] - c[:, lo_i]) / (hi_i - lo_i)
    peaks = draws[:, inside].max(axis=1)
    q = np.quantile(peaks, [0.5, 0.025, 0.975])
    return float(q[0]), float(q[1]), float(q[2])


@dataclass(frozen=True)
class NoiseBand:
    """The force before motion: its level, its noise and the smoothing that suits it."""

    baseline_n: float  # median force before motion
    sigma_n: float  # standard deviation of the raw force before motion
    smooth_n: int  # moving-mean window (samples) the detection uses
    smoothed_sigma_n: float  # σ of the smoothed force before motion

    @property
    def half_width_n(self) -> float:
        """Half-width of the band: :data:`BAND_SIGMAS` σ of the smoothed force."""
        return BAND_SIGMAS * self.smoothed_sigma_n

    def contact_threshold(self, requested_n: float | None) -> float:
        """The rise above the baseline that counts as contact: the user's value if given, else the band (at least
        :data:`DEFAULT_CONTACT_N`)."""
        return requested_n if requested_n is not None else max(DEFAULT_CONTACT_N, self.half_width_n)

    def puncture_drop(self, requested_n: float | None) -> float:
        """The drop that counts as a puncture: the user's value if given, else :attr:`detectable_drop_n`."""
        return requested_n if requested_n is not None else self.detectable_drop_n

    @property
    def detectable_drop_n(self) -> float:
        """The smallest drop the default detector reports: :data:`BAND_SIGMAS` σ of the *difference* of two
        smoothed samples (a peak and its trough: √2 × the smoothed σ), at least :data:`DEFAULT_PUNCTURE_DROP_N`.

        A drop is a difference of two noisy values; held to the band of one value, the noise alone made drops of
        the band's size now and then (a false puncture at 47 mm in a 60 mm/s gel trial, one at 14 mm with the
        needle in air).  A smaller drop is there or not; the sensor cannot tell at this speed and noise.
        """
        return max(DEFAULT_PUNCTURE_DROP_N, math.sqrt(2.0) * self.half_width_n)


def smoothing_samples(sigma_n: float, sample_rate_hz: float, speed_mm_s: float | None,
                      target_n: float = DEFAULT_CONTACT_N, samples_per_mm: float | None = None) -> int:
    """Moving-mean window (samples) that brings the noise band of the smoothed force down to ``target_n``, within
    the travel and time caps.

    :param samples_per_mm: for samples without time stamps: the travel cap alone applies (``sample_rate_hz`` is
        then ignored).
    """
    want = math.ceil((BAND_SIGMAS * sigma_n / target_n) ** 2) if sigma_n > 0 else 1
    if samples_per_mm is not None:
        return int(max(1, min(want, max(1.0, MAX_SMOOTH_MM * samples_per_mm))))
    if not (math.isfinite(sample_rate_hz) and sample_rate_hz > 0):
        return 1
    lo = max(1, round(MIN_SMOOTH_S * sample_rate_hz))
    cap = MAX_SMOOTH_S * sample_rate_hz
    if speed_mm_s is not None and speed_mm_s > 0:
        cap = min(cap, MAX_SMOOTH_MM / speed_mm_s * sample_rate_hz)
    return int(max(1, min(max(want, lo), max(1.0, cap))))


def noise_band(force_n: np.ndarray, sample_rate_hz: float, quiet: slice, speed_mm_s: float | None = None,
               smooth_s: float | None = None, samples_per_mm: float | None = None) -> NoiseBand:
    """The noise band of ``force_n`` measured over the ``quiet`` samples (before motion).

    :param smooth_s: a fixed smoothing window (s) instead of the one matched to the noise.
    """
    f = np.asarray(force_n, dtype=float)
    base = f[quiet]
    if base.size < 3:
        base = f[: max(3, min(50, f.size))]
    sigma = float(np.std(base))
    n = smoothing_samples(sigma, sample_rate_hz, speed_mm_s, samples_per_mm=samples_per_mm) if smooth_s is None \
        else max(1, round(smooth_s * sample_rate_hz))
    smoothed = moving_average(base, n)
    # The edges of a short window see fewer samples; measure σ on the interior when there is one.
    inner = smoothed[n // 2: smoothed.size - n // 2] if smoothed.size > n + 2 else smoothed
    # σ of a window of n white samples is σ/√n; measured on a short quiet stretch of a long window the estimate
    # rests on few independent values, so it is never taken below that (correlated noise only raises it).
    measured = float(np.std(inner)) if inner.size > 1 else sigma
    return NoiseBand(baseline_n=float(np.median(base)), sigma_n=sigma, smooth_n=n,
                     smoothed_sigma_n=max(measured, sigma / math.sqrt(n)))


def first_above(force_n: np.ndarray, band: NoiseBand, threshold_n: float, start: int = 0,
                stop: int | None = None) -> int | None:
    """Index of the first sample in ``[start, stop)`` whose smoothed force rises ``threshold_n`` above the baseline,
    or None."""
    f = moving_average(np.asarray(force_n, dtype=float), band.smooth_n)
    seg = f[start:stop] - band.baseline_n
    hits = np.flatnonzero(seg > threshold_n)
    return start + int(hits[0]) if hits.size else None


def left_noise_band(force_n: np.ndarray, sample_rate_hz: float, *, quiet_samples: int,
                    threshold_n: float | None = None, speed_mm_s: float | None = None) -> bool:
    """Did the force ever leave its noise band after the first ``quiet_samples`` (the samples before motion)?

    For a "no contact" check: a trial whose smoothed force never rises more than the band (or ``threshold_n``)
    above its resting level touched nothing.  Works on the FT300's 100 Hz noise and on 1 kHz lab data alike.

    :param quiet_samples: how many leading samples are at rest (the baseline); at least 3 are used.
    :param threshold_n: the rise that counts (N); default: the noise band itself (at least 0.05 N).
    """
    f = np.asarray(force_n, dtype=float)
    f = f[np.isfinite(f)]
    if f.size < 4:
        return False
    band = noise_band(f, sample_rate_hz, slice(0, max(3, quiet_samples)), speed_mm_s)
    return first_above(f, band, band.contact_threshold(threshold_n), start=max(3, quiet_samples)) is not None


#: A puncture's drop must happen within this much tip travel after its peak (mm); slower declines are relaxation.
PUNCTURE_WINDOW_MM = 2.0
#: A drop counts as a puncture only if its trough lies where the tip still advances at this fraction of the stroke's
#: speed or faster; below it the arm is decelerating at the end of the stroke.
FULL_SPEED_FRACTION = 0.8


@dataclass(frozen=True)
class InsertionEvents:
    """What one insertion stroke shows, from its samples alone: the figures the run summary, ``index.csv`` and the
    reports all print."""

    touched: bool  # the force left the noise band in tissue
    peak_force_n: float  # maximum of the smoothed force in tissue
    peak_depth_mm: float
    punctures: tuple[PunctureEvent, ...]  # indices refer to the samples given
    band: NoiseBand
    max_depth_mm: float
    #: The prediction's figures through the same processing (NaN without a prediction): its peak as the sensor
    #: would report it (median, 95 % range of the noise draws, :func:`peak_as_measured`) and the first drop of the
    #: prediction seen through the same smoothing.
    predicted_peak_n: float = float("nan")
    predicted_peak_low_n: float = float("nan")
    predicted_peak_high_n: float = float("nan")
    predicted_drop_n: float = float("nan")

    @property
    def puncture_depths_mm(self) -> tuple[float, ...]:
        return tuple(p.depth_mm for p in self.punctures)

    @property
    def detectable_drop_n(self) -> float:
        """The smallest drop the detector reports on this stroke (the default rule; N)."""
        return self.band.detectable_drop_n

    @property
    def puncture_detectable(self) -> str:
        """Could the sensor have seen the predicted puncture: "yes", "no" (its drop, smoothed as the measurement
        is, is below :attr:`detectable_drop_n`), "none predicted", or "" without a prediction."""
        if not math.isfinite(self.predicted_peak_n):
            return ""
        if not math.isfinite(self.predicted_drop_n):
            return "none predicted"
        return "yes" if self.predicted_drop_n >= self.detectable_drop_n else "no"


def insertion_events(depth_mm: np.ndarray, force_n: np.ndarray, *, surface_mm: float = 0.0,
                     puncture_drop_n: float | None = None, window_mm: float = PUNCTURE_WINDOW_MM,
                     predicted_n: np.ndarray | None = None) -> InsertionEvents:
    """Contact, punctures and peak of one insertion stroke recorded on a rig (depth registered to the surface).

    The samples are those of the insert phase in time order: the tip starts in air above the surface (those samples
    give the noise band), crosses ``surface_mm`` where the commanded trajectory says, and stops at depth.  Only depth
    and force are needed: the smoothing and the puncture window are set in travel (samples per mm from the depth
    steps), so the run summary (which keeps no time stamps) and ``compare`` (which reads the recording) agree.

    :param predicted_n: the model's force at each sample (noise-free): its peak and first drop are then taken
        through the same processing, so the summary, ``index.csv`` and ``compare`` set like beside like.
    """
    d = np.asarray(depth_mm, dtype=float)
    f_raw = np.asarray(force_n, dtype=float)
    ok = np.isfinite(d) & np.isfinite(f_raw)
    pred = np.asarray(predicted_n, dtype=float)[ok] if predicted_n is not None else None
    d, f_raw = d[ok], f_raw[ok]
    nan = float("nan")
    if d.size < 4:
        band = NoiseBand(0.0, nan, 1, nan)
        return InsertionEvents(False, nan, nan, (), band, float(d.max()) if d.size else nan)
    steps = np.diff(d)
    per_sample = float(np.median(steps[steps > 0])) if np.any(steps > 0) else nan
    per_mm = 1.0 / per_sample if per_sample > 0 else 1.0
    in_air = np.flatnonzero(d < surface_mm)
    quiet = slice(0, int(in_air[-1]) + 1) if in_air.size >= 3 else slice(0, min(5, d.size))
    band = noise_band(f_raw, float("nan"), quiet, samples_per_mm=per_mm)
    f = moving_average(f_raw, band.smooth_n)
    inside = np.flatnonzero(d >= surface_mm)
    if inside.size == 0:
        return InsertionEvents(False, nan, nan, (), band, float(d.max()))
    start = int(inside[0])
    end = start + int(np.argmax(d[start:]))
    touched = first_above(f_raw, band, band.contact_threshold(None), start, end + 1) is not None
    k = start + int(np.argmax(f[start:end + 1]))
    window = max(2, round(window_mm * per_mm))
    found = find_punctures(f, d, np.arange(d.size) / per_mm, start, end + 1, band.puncture_drop(puncture_drop_n),
                           window)
    # A fall while the arm decelerates at the end of the stroke is no puncture: the trough must lie where the tip
    # still advances at full speed.
    full = moving_average(np.concatenate([steps, [0.0]]), 5) >= FULL_SPEED_FRACTION * per_sample
    punct = tuple(p for p in found if full[min(p.trough_index, full.size - 1)])
    events = InsertionEvents(touched, float(f[k]), float(d[k]), punct, band, float(d.max()))
    if pred is None or not np.isfinite(pred[start:end + 1]).any():
        return events
    stroke = np.zeros(d.size, dtype=bool)
    stroke[start:end + 1] = True
    # The stroke's force at rest in air is the zero's error; the median of those samples knows it to ~1.25 σ/√n,
    # and the zero moves on while the needle is in the gel (the sensor's drift).
    n_air = max(1, quiet.stop - (quiet.start or 0))
    mid, low, high = peak_as_measured(pred, stroke, band.sigma_n, band.smooth_n, offset_n=band.baseline_n,
                                      offset_sd_n=math.hypot(1.2533 * band.sigma_n / math.sqrt(n_air),
                                                             ZERO_DRIFT_SD_N))
    smoothed = moving_average(np.nan_to_num(pred), band.smooth_n)
    drops = [p for p in find_punctures(smoothed, d, np.arange(d.size) / per_mm, start, end + 1,
                                       DEFAULT_PUNCTURE_DROP_N, window) if full[min(p.trough_index, full.size - 1)]]
    return replace(events, predicted_peak_n=mid, predicted_peak_low_n=low, predicted_peak_high_n=high,
                   predicted_drop_n=drops[0].drop_n if drops else float("nan"))
