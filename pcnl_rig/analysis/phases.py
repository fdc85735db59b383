"""Segment an insertion into its phases: approach, contact, puncture, steady advance, dwell, retraction.

The segmentation needs only depth and force, so it works on recorded runs and imported measurements alike:

- motion is classified from the velocity (advancing, stationary, retracting) relative to the advance speed;
- contact is where the force first leaves the noise band around the pre-motion baseline;
- punctures are sharp drops: the force falls by at least a threshold within a short depth window after a local peak;
- the contact (loading) phase ends at the first puncture peak, the puncture phase is the drop that follows, the steady
  advance runs from the bottom of that drop to the deepest point; dwell is the stationary part at depth and retraction
  the part moving out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from pcnl_rig.analysis.detection import (
    NoiseBand,
    PunctureEvent,
    find_punctures,
    first_above,
    moving_average,
    noise_band,
)
from pcnl_rig.analysis.trace import NeedleTrace
from pcnl_rig.errors import RigError


class Phase(StrEnum):
    """Phases of one insertion, in the order they happen."""

    APPROACH = "approach"
    CONTACT = "contact"
    PUNCTURE = "puncture"
    ADVANCE = "steady_advance"
    DWELL = "dwell"
    RETRACTION = "retraction"
    WITHDRAWN = "withdrawn"  # at rest after the retraction


@dataclass(frozen=True)
class SegmentOptions:
    """Thresholds of the segmentation; the defaults suit the FT300 at the rig and 1 kHz lab data alike."""

    #: Force rise above the baseline that counts as contact (N); None: the noise band of the smoothed force
    #: (:mod:`pcnl_rig.analysis.detection`).  A value given is used as given.
    contact_threshold_n: float | None = None
    #: Smallest drop that counts as a puncture (N); None: the noise band of the smoothed force (at least 0.1 N).
    puncture_drop_n: float | None = None
    #: Moving-mean window of the detection (s); None: matched to the sensor's noise (see detection.py).
    smooth_s: float | None = None
    #: The drop must happen within this much tip travel after the peak (mm); slower declines are relaxation.
    puncture_window_mm: float = 2.0
    #: Motion counts as advancing/retracting above this fraction of the median advance speed.
    motion_fraction: float = 0.3
    #: Also count a *knee* as the first puncture: the loading slope falling below this fraction of itself within
    #: ``knee_window_mm`` (None: drops only).  Some tissue (the liver insertions) gives way without a drop: its
    #: capsule yields within ~1.5 mm and the force then rises slowly with the shaft length.  On by default: a drop
    #: before the knee still comes first, and a stiffening (gel-like) loading curve has no knee.
    knee_ratio: float | None = 0.25
    knee_window_mm: float = 0.5
    #: Depth at which the tip meets the surface, when the run's depth is registered to it (a rig run's ``/needle``
    #: depth is measured from the gel surface: 0).  None: find contact from the force (imported data, whose
    #: displacement has an arbitrary origin).
    surface_depth_mm: float | None = None
    #: The advance speed, when known (a rig run's protocol says it); None: estimated from the velocity.  On a rig run
    #: the approach to the stand-off is faster than the insertion and can dominate the estimate.
    speed_mm_s: float | None = None
    #: The insertion stroke's time span (s on the trace), when known (a rig run's events frame its insert phase);
    #: None: found from the velocity.  The velocity of a recorded approach and settle carries jitter (samples bunched
    #: by a busy host) that can look like a retraction before the insertion has begun.
    stroke_window_s: tuple[float, float] | None = None


@dataclass(frozen=True)
class Segmentation:
    """The phases of one trace: a label per sample plus the landmarks that define them."""

    labels: np.ndarray  # dtype object, one Phase per sample
    contact_index: int
    contact_depth_mm: float  # the contact's depth (a registered rig trial's: its recorded surface)
    insertion_end_index: int  # deepest point of the insertion
    speed_mm_s: float  # median advance speed
    noise_n: float  # standard deviation of the force before motion
    baseline_n: float  # median force before motion (zero for a well-zeroed sensor)
    punctures: tuple[PunctureEvent, ...] = field(default=())
    smooth_n: int = 1  # moving-mean window of the detection (samples), matched to the sensor's noise
    #: σ of the smoothed force before motion (the noise band's, :class:`detection.NoiseBand`); NaN: not measured.
    smoothed_noise_n: float = float("nan")

    def mask(self, *phases: Phase) -> np.ndarray:
        """Boolean mask of the samples in any of ``phases``."""
        return np.isin(self.labels, [str(p) for p in phases])

    @property
    def insertion_mask(self) -> np.ndarray:
        """Samples from contact to the deepest point (contact, puncture and steady advance)."""
        return self.mask(Phase.CONTACT, Phase.PUNCTURE, Phase.ADVANCE)

    @property
    def first_puncture(self) -> PunctureEvent | None:
        return self.punctures[0] if self.punctures else None


def find_knee(trace: NeedleTrace, force: np.ndarray, start: int, stop: int, ratio: float,
              window_mm: float, min_rise_n: float = 0.0) -> PunctureEvent | None:
    """The first point after ``start`` where the force–depth slope over the next ``window_mm`` falls below ``ratio``
    times the slope over the previous ``window_mm`` (a puncture without a drop), or None.

    :param min_rise_n: the force must rise at least this much over the window before the knee, and the bend lose at
        least this much over the window after it (the noise band: slopes of noise are no knee).
    """
    d, f = trace.depth_mm[start:stop], force[start:stop]
    if d.size < 10 or np.ptp(d) < 3 * window_mm:
        return None
    step = window_mm / 10.0
    edges = np.arange(d.min(), d.max() + step, step)
    which = np.digitize(d, edges) - 1
    counts = np.bincount(which, minlength=edges.size)
    sums = np.bincount(which, weights=f, minlength=edges.size)
    ok = counts > 0
    x = (edges + 0.5 * step)[ok]
    y = sums[ok] / counts[ok]
    k = 10  # bins per window
    if x.size < 2 * k + 1:
        return None
    before = np.full(x.size, np.nan)
    after = np.full(x.size, np.nan)
    for i in range(k, x.size - k):
        before[i] = np.polyfit(x[i - k:i + 1], y[i - k:i + 1], 1)[0]
        after[i] = np.polyfit(x[i:i + k + 1], y[i:i + k + 1], 1)[0]
    with np.errstate(invalid="ignore"):
        cond = (before * window_mm > min_rise_n) & (after < ratio * before) & \
            ((before - after) * window_mm > min_rise_n)
    hits = np.flatnonzero(cond)
    if hits.size == 0:
        return None
    # Within the first stretch that qualifies, the sharpest bend.
    first = hits[0]
    end = first
    while end + 1 < x.size and cond[end + 1]:
        end += 1
    best = first + int(np.nanargmax((before - after)[first:end + 1]))
    idx = start + int(np.argmin(np.abs(d - x[best])))
    return PunctureEvent(index=idx, t_s=float(trace.t_s[idx]), depth_mm=float(trace.depth_mm[idx]),
                         force_n=float(force[idx]), drop_n=0.0, trough_index=idx + 1)


def _refine_peak(event: PunctureEvent, trace: NeedleTrace, smooth_n: int) -> PunctureEvent:
    """Move a peak found on the smoothed force to the sample before the steepest raw fall near it.

    Smoothing pulls the apparent peak of a sharp drop early by up to half the window and lowers it; the raw signal
    locates the step itself.
    """
    if smooth_n <= 1:
        return event
    lo = max(0, event.index - smooth_n)
    hi = min(len(trace) - 1, event.index + smooth_n)
    if hi - lo < 2:
        return event
    step = np.diff(trace.force_n[lo:hi + 1])
    i = lo + int(np.argmin(step))
    return PunctureEvent(index=i, t_s=float(trace.t_s[i]), depth_mm=float(trace.depth_mm[i]),
                         force_n=float(trace.force_n[i]), drop_n=event.drop_n,
                         trough_index=max(event.trough_index, i + 1))


def segment(trace: NeedleTrace, options: SegmentOptions | None = None,
            punctures: Sequence[PunctureEvent] | None = None) -> Segmentation:
    """Segment ``trace`` into phases.

    :param punctures: the punctures, already found (a rig run's, by :func:`detection.insertion_events` on its insert
        phase, so that the report shows the run summary's); None: found here.
    :raises RigError: when the trace never advances into the tissue or never touches it.
    """
    opt = options or SegmentOptions()
    n = len(trace)
    v = trace.velocity_mm_s
    fast = v[v > 0]
    if fast.size == 0 or np.percentile(fast, 90) <= 0:
        raise RigError(f"{trace.name}: the needle never advances (no positive velocity); nothing to segment")
    vmax = float(np.percentile(fast, 90))
    advancing = v > opt.motion_fraction * vmax
    speed = float(np.median(v[advancing])) if advancing.any() else vmax
    if opt.speed_mm_s is not None:
        speed = opt.speed_mm_s
    moving = np.abs(v) > opt.motion_fraction * speed
    advancing = v > opt.motion_fraction * speed
    retracting = v < -opt.motion_fraction * speed

    first_move = int(np.argmax(advancing))
    if opt.stroke_window_s is not None:
        lo, hi = np.searchsorted(trace.t_s, opt.stroke_window_s)
        stroke_start, stroke_end = min(int(lo), n - 1), max(int(hi), int(lo) + 1)
    else:
        # The first insertion stroke: from the first advance to the first retraction after it.
        stroke_start = first_move
        after = np.flatnonzero(retracting[first_move:])
        stroke_end = first_move + int(after[0]) if after.size else n
    end = stroke_start + int(np.argmax(trace.depth_mm[stroke_start:stroke_end]))  # its deepest point

    quiet = slice(0, first_move) if first_move >= 10 else slice(0, max(10, min(50, n // 50)))
    band = noise_band(trace.force_n, trace.sample_rate_hz, quiet, speed, opt.smooth_s)
    smooth_n = band.smooth_n
    f = moving_average(trace.force_n, smooth_n)
    if opt.surface_depth_mm is not None:
        reached = np.flatnonzero(trace.depth_mm[stroke_start:end + 1] >= opt.surface_depth_mm)
        if reached.size == 0:
            raise RigError(f"{trace.name}: the tip never reaches the surface (depth {opt.surface_depth_mm:g} mm)")
        contact = stroke_start + int(reached[0])
        # The surface is where the tip was registered, not the first sample past it: a gap in the stream at the
        # crossing (a busy host) would otherwise move the origin of every depth figure by the gap's travel.
        contact_depth_mm = float(opt.surface_depth_mm)
    else:
        contact_thr = band.contact_threshold(opt.contact_threshold_n)
        found_contact = first_above(trace.force_n, band, contact_thr, stroke_start, end + 1)
        if found_contact is None:
            raise RigError(f"{trace.name}: the force never rises {contact_thr:.3g} N above its baseline during the "
                           "insertion: no tissue contact found")
        contact = found_contact
        contact_depth_mm = float(trace.depth_mm[contact])

    dt_mm = speed / trace.sample_rate_hz  # travel per sample while advancing
    window = round(opt.puncture_window_mm / max(dt_mm, 1e-9))
    drop = band.puncture_drop(opt.puncture_drop_n)
    if punctures is not None:
        return _label(trace, list(punctures), contact, contact_depth_mm, end, speed, band, retracting, moving)
    found = [_refine_peak(p, trace, smooth_n) for p in
             find_punctures(f, trace.depth_mm, trace.t_s, contact, end + 1, drop, window)]
    # The force also falls when the arm decelerates at the end of the stroke; that is not a puncture.
    punct = [p for p in found if v[p.trough_index] >= 0.8 * speed]
    if opt.knee_ratio is not None:
        knee = find_knee(trace, f, contact, end + 1, opt.knee_ratio, opt.knee_window_mm,
                         2.0 * band.half_width_n)
        # A bend just before a drop is the drop's own peak seen through the slope window: the drop is the puncture.
        # A bend where the arm stops at depth is no knee either.
        if knee is not None and (knee.depth_mm > trace.depth_mm[end] - 2 * opt.knee_window_mm
                                 or v[knee.index] < 0.8 * speed):
            knee = None
        if knee is not None and (not punct or knee.depth_mm < punct[0].depth_mm - opt.puncture_window_mm):
            punct.insert(0, knee)
    return _label(trace, punct, contact, contact_depth_mm, end, speed, band, retracting, moving)


def _label(trace: NeedleTrace, punctures: list[PunctureEvent], contact: int, contact_depth_mm: float, end: int,
           speed: float, band: NoiseBand, retracting: np.ndarray, moving: np.ndarray) -> Segmentation:
    """Phase labels from the landmarks."""
    n = len(trace)

    labels = np.full(n, str(Phase.DWELL), dtype=object)
    labels[:contact] = str(Phase.APPROACH)
    if punctures:
        p0 = punctures[0]
        labels[contact:p0.index] = str(Phase.CONTACT)
        labels[p0.index:p0.trough_index + 1] = str(Phase.PUNCTURE)
        labels[p0.trough_index + 1:end + 1] = str(Phase.ADVANCE)
    else:
        labels[contact:end + 1] = str(Phase.CONTACT)
    tail = np.arange(n) > end
    labels[tail & retracting] = str(Phase.RETRACTION)
    # Once retraction has begun, the short stationary gaps inside it still belong to it; a stop at the end does not.
    retr_idx = np.flatnonzero(tail & retracting)
    if retr_idx.size:
        inside = (np.arange(n) > retr_idx[0]) & (np.arange(n) < retr_idx[-1]) & ~moving
        labels[inside] = str(Phase.RETRACTION)
        labels[retr_idx[-1] + 1:] = str(Phase.WITHDRAWN)
    return Segmentation(labels=labels, contact_index=contact, contact_depth_mm=contact_depth_mm,
                        insertion_end_index=end, speed_mm_s=speed, noise_n=band.sigma_n, baseline_n=band.baseline_n,
                        punctures=tuple(punctures), smooth_n=band.smooth_n,
                        smoothed_noise_n=band.smoothed_sigma_n)
