"""Headline figures of one insertion: peak force, punctures, mean force in the steady phase.

Contact, noise band, smoothing and punctures are defined once, in :mod:`pcnl_rig.analysis.detection`; this module
only asks it, so the run summary, ``index.csv`` and the reports give the same punctures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pcnl_rig.analysis.detection import insertion_events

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
    puncture_depths_mm: tuple[float, ...] = ()
    touched: bool = False  # the force left its noise band in the gel
    #: The model's peak through the same processing as :attr:`peak_force_n` (the trial's noise and smoothing):
    #: median and 95 % range (NaN without a prediction).
    model_peak_n: float = math.nan
    model_peak_low_n: float = math.nan
    model_peak_high_n: float = math.nan
    #: The smallest drop the detector reports on this stroke (N), and whether the model's puncture is above it.
    detectable_drop_n: float = math.nan
    puncture_detectable: str = ""

    @property
    def n_punctures(self) -> int:
        return len(self.puncture_depths_mm)

    def as_fields(self) -> dict[str, float | int | str | bool]:
        return {"peak_force_n": self.peak_force_n, "peak_depth_mm": self.peak_depth_mm,
                "puncture_depth_mm": self.puncture_depth_mm, "steady_mean_force_n": self.steady_mean_force_n,
                "max_depth_mm": self.max_depth_mm, "samples": float(self.samples), "n_punctures": self.n_punctures,
                "puncture_depths_mm": format_depths(self.puncture_depths_mm), "touched": self.touched,
                "model_peak_n": self.model_peak_n, "model_peak_low_n": self.model_peak_low_n,
                "model_peak_high_n": self.model_peak_high_n, "detectable_drop_n": self.detectable_drop_n,
                "puncture_detectable": self.puncture_detectable}


def format_depths(depths: tuple[float, ...]) -> str:
    """Puncture depths as one cell: ``"1.2;45.3"`` (mm, one decimal), empty for none."""
    return ";".join(f"{d:.1f}" for d in depths)


def insertion_metrics(depth_mm: np.ndarray, force_n: np.ndarray, target_depth_mm: float,
                      deepest_state_mm: float = math.nan, predicted_n: np.ndarray | None = None) -> TrialMetrics:
    """Figures of an insertion from its (depth, axial force) samples, in time order (the insert phase).

    ``max_depth_mm`` is the deepest the tip went: the deepest robot state of the insert when ``deepest_state_mm``
    is given (the robot stream sees every position; a force sample may be missing at the deepest one), else the
    deepest force sample's depth.

    Peak and punctures come from :func:`pcnl_rig.analysis.detection.insertion_events` (smoothed force, noise band
    measured in air before the surface).  ``puncture_depth_mm`` is the first puncture's (NaN when none); the steady
    phase runs from :data:`STEADY_MARGIN_MM` past it (or past the surface) to as much before full depth.

    :param predicted_n: the model's force at each sample: its peak is then taken the same way (``model_peak_n``),
        and the model's puncture drop held against what the detector can see (``puncture_detectable``).
    """
    d = np.asarray(depth_mm, dtype=float)
    raw = np.asarray(force_n, dtype=float)
    keep = np.isfinite(d) & np.isfinite(raw)
    pred = np.asarray(predicted_n, dtype=float)[keep] if predicted_n is not None else None
    d, raw = d[keep], raw[keep]
    if d.size == 0:
        return TrialMetrics()
    ev = insertion_events(d, raw, predicted_n=pred)
    depths = ev.puncture_depths_mm
    puncture = depths[0] if depths else math.nan
    lo, hi = (puncture if depths else 0.0) + STEADY_MARGIN_MM, target_depth_mm - STEADY_MARGIN_MM
    steady = (d >= lo) & (d <= hi)
    mean = float(np.mean(raw[steady])) if np.any(steady) else math.nan
    return TrialMetrics(peak_force_n=ev.peak_force_n, peak_depth_mm=ev.peak_depth_mm, puncture_depth_mm=puncture,
                        steady_mean_force_n=mean, max_depth_mm=float(np.nanmax([np.max(d), deepest_state_mm])),
                        samples=int(d.size),
                        puncture_depths_mm=depths, touched=ev.touched, model_peak_n=ev.predicted_peak_n,
                        model_peak_low_n=ev.predicted_peak_low_n, model_peak_high_n=ev.predicted_peak_high_n,
                        detectable_drop_n=ev.detectable_drop_n, puncture_detectable=ev.puncture_detectable)
