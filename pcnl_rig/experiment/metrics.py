"""Headline figures of one insertion: peak force, puncture depth, mean force in the steady phase."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: A drop of the axial force by this fraction of the running peak marks the puncture (the tip breaking the surface).
PUNCTURE_DROP_FRACTION = 0.3
#: Samples in the moving mean applied before peak and puncture detection (FT300 noise is ~0.5 N in fz).
SMOOTH_SAMPLES = 5
#: A running peak below this is noise, not a puncture (N).
MIN_PUNCTURE_PEAK_N = 0.5
#: The steady phase starts this far past the puncture and ends this far before full depth (mm).
STEADY_MARGIN_MM = 5.0


@dataclass(frozen=True, slots=True)
class TrialMetrics:
    """Headline figures; NaN where the data do not allow one (e.g. a trial stopped before contact)."""

    peak_force_n: float = math.nan
    peak_depth_mm: float = math.nan
    puncture_depth_mm: float = math.nan
    steady_mean_force_n: float = math.nan
    max_depth_mm: float = math.nan
    samples: int = 0

    def as_fields(self) -> dict[str, float]:
        return {"peak_force_n": self.peak_force_n, "peak_depth_mm": self.peak_depth_mm,
                "puncture_depth_mm": self.puncture_depth_mm, "steady_mean_force_n": self.steady_mean_force_n,
                "max_depth_mm": self.max_depth_mm, "samples": float(self.samples)}


def insertion_metrics(depth_mm: np.ndarray, force_n: np.ndarray, target_depth_mm: float) -> TrialMetrics:
    """Figures of an insertion from its (depth, axial force) samples, in time order.

    The force is smoothed by a :data:`SMOOTH_SAMPLES` moving mean first (the peak of raw noisy samples is biased up).
    Puncture: the first point in the gel where the force has fallen by :data:`PUNCTURE_DROP_FRACTION` from its
    running peak (of at least :data:`MIN_PUNCTURE_PEAK_N`); its depth is that of the running peak.  No such drop: the
    depth of the overall peak.
    """
    d = np.asarray(depth_mm, dtype=float)
    raw = np.asarray(force_n, dtype=float)
    keep = np.isfinite(d) & np.isfinite(raw)
    d, raw = d[keep], raw[keep]
    if d.size == 0:
        return TrialMetrics()
    k = min(SMOOTH_SAMPLES, d.size)
    f = np.convolve(raw, np.ones(k) / k, mode="same") if k > 1 else raw
    in_gel = d > 0.0
    i_peak = int(np.argmax(f))
    peak = float(f[i_peak])
    puncture = float(d[i_peak])
    running_peak, i_run = -math.inf, -1
    for i in np.flatnonzero(in_gel):
        if f[i] > running_peak:
            running_peak, i_run = float(f[i]), int(i)
        elif running_peak >= MIN_PUNCTURE_PEAK_N and f[i] < (1.0 - PUNCTURE_DROP_FRACTION) * running_peak:
            puncture = float(d[i_run])
            break
    lo, hi = puncture + STEADY_MARGIN_MM, target_depth_mm - STEADY_MARGIN_MM
    steady = (d >= lo) & (d <= hi)
    mean = float(np.mean(raw[steady])) if np.any(steady) else math.nan
    return TrialMetrics(peak_force_n=peak, peak_depth_mm=float(d[i_peak]), puncture_depth_mm=puncture,
                        steady_mean_force_n=mean, max_depth_mm=float(np.max(d)), samples=int(d.size))
