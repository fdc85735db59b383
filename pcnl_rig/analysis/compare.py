"""Compare measured with predicted force, per trial: peaks, punctures, steady-phase slope, RMSE, correlation.

``compare_run(run, predictor)`` segments the measured insertion, predicts the force at every sample (aligned on time
and depth, see :mod:`pcnl_rig.analysis.predict`) and reduces both to the same figures, with their differences
(predicted − measured).  ``compare_runs`` does it for a series.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from pcnl_rig.analysis.detection import (
    DEFAULT_PUNCTURE_DROP_N,
    FULL_SPEED_FRACTION,
    InsertionEvents,
    NoiseBand,
    force_at_depths,
    insertion_events,
    moving_average,
    peak_as_measured,
)
from pcnl_rig.analysis.phases import (
    Phase,
    PunctureEvent,
    Segmentation,
    SegmentOptions,
    find_punctures,
    segment,
)
from pcnl_rig.analysis.predict import Predictor, RecordedPredictor
from pcnl_rig.analysis.rig_trial import InsertSamples, measured_run
from pcnl_rig.analysis.trace import NeedleTrace, RunLike


@dataclass(frozen=True)
class ForceFigures:
    """The figures of one force curve (measured or predicted) over one trial."""

    peak_force_n: float
    peak_depth_mm: float
    first_puncture_force_n: float
    first_puncture_depth_mm: float
    n_punctures: int
    steady_slope_n_per_mm: float
    steady_slope_stderr: float
    retraction_peak_n: float  # most negative force while retracting
    #: What the peak is: "puncture" (the first puncture's peak) or "advance" (reached later, e.g. at full depth).
    peak_feature: str = ""
    #: The largest force within :data:`FIRST_CONTACT_WINDOW_MM` below the contact: the first-contact peak, which is
    #: there whether or not the drop after it stands out of the sensor's noise (an FT300 at 100 Hz often hides it).
    first_contact_force_n: float = float("nan")
    #: The 95 % range of the peak as the sensor would report it (the prediction's own figures: its force seen
    #: through the measurement's noise and smoothing, :func:`peak_as_measured`); NaN for a measured curve.
    peak_low_n: float = float("nan")
    peak_high_n: float = float("nan")


@dataclass(frozen=True)
class TrialComparison:
    """One trial: the measured and predicted figures, their differences and the agreement of the curves."""

    name: str
    trace: NeedleTrace
    seg: Segmentation
    predicted: np.ndarray
    predictor: str
    measured_figures: ForceFigures
    predicted_figures: ForceFigures
    rmse_n: float
    rmse_insertion_n: float
    rmse_retraction_n: float
    correlation: float
    metadata: dict[str, Any] = field(default_factory=dict)
    #: Interval for an unseen insertion (lower, upper force at every sample), when a fit provides one.
    band: tuple[np.ndarray, np.ndarray] | None = None
    #: The run's depth is registered to the surface (a rig trial): depths are printed as recorded.
    registered: bool = False
    #: The segmentation options this trial was compared with (a rig trial's carry its protocol speed and surface).
    options: SegmentOptions = field(default_factory=SegmentOptions)
    #: The punctures of the prediction (found on it as on the measurement, with the same drop).
    predicted_punctures: tuple[PunctureEvent, ...] = ()
    #: The same, on the prediction seen through the measurement's smoothing: the drops the detector could see (a
    #: moving mean over a sharp drop keeps only part of it).
    predicted_punctures_smoothed: tuple[PunctureEvent, ...] = ()
    #: A rig trial's run-summary figures (insert phase), with the prediction's: where the peaks come from.
    stroke: InsertionEvents | None = None

    @property
    def detectable_drop_n(self) -> float:
        """The smallest drop the detector reports on this trial's measured force (N)."""
        if self.stroke is not None:
            return self.stroke.detectable_drop_n if self.options.puncture_drop_n is None else \
                self.options.puncture_drop_n
        if self.options.puncture_drop_n is not None:
            return self.options.puncture_drop_n
        return NoiseBand(self.seg.baseline_n, self.seg.noise_n, self.seg.smooth_n,
                         self.seg.smoothed_noise_n).detectable_drop_n

    @property
    def speed_mm_s(self) -> float:
        return self.seg.speed_mm_s

    @property
    def max_depth_mm(self) -> float:
        """Deepest tip position below the contact (a registered rig trial's: below the recorded surface)."""
        return float(self.trace.depth_mm[self.seg.insertion_end_index] - self.seg.contact_depth_mm)

    @property
    def punctures(self) -> tuple[PunctureEvent, ...]:
        return self.seg.punctures

    def differences(self) -> dict[str, float]:
        """Predicted − measured for every figure."""
        m, p = self.measured_figures, self.predicted_figures
        keys = ("peak_force_n", "peak_depth_mm", "first_contact_force_n", "first_puncture_force_n",
                "first_puncture_depth_mm", "steady_slope_n_per_mm", "retraction_peak_n")
        out = {k: float(getattr(p, k) - getattr(m, k)) for k in keys}
        # Only like features are compared: the depth of a puncture peak against that of a peak at full depth says
        # nothing (1.4 mm predicted against 45 mm measured).
        if m.peak_feature != p.peak_feature:
            out["peak_depth_mm"] = float("nan")
        return out

    def summary(self) -> dict[str, Any]:
        """One flat row (JSON-ready: NaN becomes None) for tables, CSV and ``--json``."""
        row: dict[str, Any] = {"trial": self.name, "predictor": self.predictor, "speed_mm_s": self.speed_mm_s,
                               "max_depth_mm": self.max_depth_mm, "contact_depth_mm": self.seg.contact_depth_mm}
        # How far the measured figures can be trusted: the sensor's noise before motion, the smoothing the figures
        # were taken through (samples), its σ, and how many samples the first-contact window held (at 160 mm/s
        # and 100 Hz about three, so that figure carries nearly the raw noise).
        row.update(noise_n=self.seg.noise_n, smooth_n=self.seg.smooth_n,
                   smoothed_noise_n=self.seg.smoothed_noise_n,
                   first_contact_samples=int(first_contact_window(self.trace, self.seg,
                                                                  self.seg.contact_depth_mm).sum()))
        for prefix, figs in (("measured", self.measured_figures), ("predicted", self.predicted_figures)):
            for k, v in figs.__dict__.items():
                row[f"{prefix}_{k}"] = v
        for k, v in self.differences().items():
            row[f"diff_{k}"] = v
        row.update(rmse_n=self.rmse_n, rmse_insertion_n=self.rmse_insertion_n,
                   rmse_retraction_n=self.rmse_retraction_n, correlation=self.correlation)
        # Whether the sensor could have seen the puncture the prediction has: its drop against the smallest drop
        # the detector reports at this trial's noise and smoothing.
        row["puncture_detectable_drop_n"] = self.detectable_drop_n
        drops = [p.drop_n for p in self.predicted_punctures_smoothed]
        if self.stroke is not None:  # the run summary's reading, on the insert phase's samples
            drops = [self.stroke.predicted_drop_n] if math.isfinite(self.stroke.predicted_drop_n) else []
        row["predicted_first_drop_n"] = drops[0] if drops else float("nan")
        row["puncture_detectable"] = ("no puncture predicted" if not drops else "yes" if drops[0] >=
                                      self.detectable_drop_n else "not detectable at this speed and noise")
        row["punctures"] = [{"depth_mm": p.depth_mm, "force_n": p.force_n, "drop_n": p.drop_n, "t_s": p.t_s}
                            for p in self.punctures]
        # As the run summary and index.csv print them: depths below the contact (a rig run's: below the surface).
        origin = 0.0 if self.registered else self.seg.contact_depth_mm
        row["measured_puncture_depths"] = ";".join(f"{p.depth_mm - origin:.1f}" for p in self.punctures)
        return {k: _clean(v) for k, v in row.items()}


def _clean(v: Any) -> Any:
    if isinstance(v, float | np.floating):
        return None if not math.isfinite(float(v)) else float(v)
    if isinstance(v, np.integer):
        return int(v)
    return v


def _slope(depth: np.ndarray, force: np.ndarray) -> tuple[float, float]:
    ok = np.isfinite(force)
    x, y = depth[ok], force[ok]
    if x.size < 10 or np.ptp(x) <= 0:
        return float("nan"), float("nan")
    a = np.column_stack([np.ones_like(x), x])
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    r = y - a @ coef
    s2 = float(r @ r) / max(1, x.size - 2)
    cov = s2 * np.linalg.inv(a.T @ a)
    return float(coef[1]), float(np.sqrt(cov[1, 1]))


#: How far below the detected contact the first-contact peak is looked for (mm): past the gel's first puncture at
#: the thesis' speeds (about 1–2 mm), short of the friction that builds up with depth.
FIRST_CONTACT_WINDOW_MM = 5.0


def force_figures(trace: NeedleTrace, seg: Segmentation, force: np.ndarray, punctures: Sequence[PunctureEvent],
                  contact_depth_mm: float, steady: np.ndarray | None = None,
                  slope_force: np.ndarray | None = None) -> ForceFigures:
    """Reduce one force curve over ``trace`` to its figures (depths below the detected contact).

    :param steady: the samples of the steady phase the slope is fitted on (default: the segmentation's advance).
    :param slope_force: the force the slope is fitted to (default ``force``): the raw samples, whose residuals are
        independent, so that the slope's standard error means what it says (a moving mean's are correlated).
    """
    ins = seg.insertion_mask & np.isfinite(force)
    nan = float("nan")
    if ins.any():
        idx = np.flatnonzero(ins)
        k = idx[int(np.argmax(force[idx]))]
        peak, peak_depth = float(force[k]), float(trace.depth_mm[k] - contact_depth_mm)
    else:
        peak = peak_depth = nan
    first = punctures[0] if punctures else None
    feature = ""
    if ins.any():
        near = first is not None and abs(trace.depth_mm[k] - first.depth_mm) <= 2.0
        feature = "puncture" if near else "advance"
    steady = seg.mask(Phase.ADVANCE) if steady is None else steady
    slope_of = force if slope_force is None else slope_force
    slope, slope_se = _slope(trace.depth_mm[steady], slope_of[steady])
    retr = seg.mask(Phase.RETRACTION) & np.isfinite(force)
    return ForceFigures(
        peak_force_n=peak, peak_depth_mm=peak_depth,
        first_puncture_force_n=first.force_n if first else nan,
        first_puncture_depth_mm=(first.depth_mm - contact_depth_mm) if first else nan,
        n_punctures=len(punctures), steady_slope_n_per_mm=slope, steady_slope_stderr=slope_se,
        retraction_peak_n=float(force[retr].min()) if retr.any() else nan, peak_feature=feature,
        first_contact_force_n=first_contact_force(trace, seg, force, contact_depth_mm))


def steady_phase(trace: NeedleTrace, seg: Segmentation, predicted_punctures: Sequence[PunctureEvent],
                 window_mm: float) -> np.ndarray:
    """The samples of the steady advance, one set for the measured and the predicted slope.

    After a detected puncture it is the segmentation's advance.  Without one (the gel's drop inside the FT300's
    noise band at ≥ 20 mm/s) the model says where the needle punctured: the steady phase then runs from a puncture
    window past the prediction's first puncture to the deepest point, at full speed — the friction a 60 mm insertion
    is made for is not lost with a drop the sensor cannot resolve.
    """
    if seg.punctures or not predicted_punctures:
        return seg.mask(Phase.ADVANCE)
    start = predicted_punctures[0].depth_mm + window_mm
    full = trace.velocity_mm_s >= FULL_SPEED_FRACTION * seg.speed_mm_s
    return seg.insertion_mask & (trace.depth_mm >= start) & full


def first_contact_window(trace: NeedleTrace, seg: Segmentation, contact_depth_mm: float) -> np.ndarray:
    """The insertion samples within :data:`FIRST_CONTACT_WINDOW_MM` below the contact."""
    below = trace.depth_mm - contact_depth_mm
    return seg.insertion_mask & (below >= 0.0) & (below <= FIRST_CONTACT_WINDOW_MM)


def first_contact_force(trace: NeedleTrace, seg: Segmentation, force: np.ndarray, contact_depth_mm: float) -> float:
    """The largest finite ``force`` in the first-contact window (NaN when the window holds none)."""
    window = first_contact_window(trace, seg, contact_depth_mm) & np.isfinite(force)
    return float(force[window].max()) if window.any() else float("nan")


def _ffill(x: np.ndarray) -> np.ndarray:
    """NaN replaced by the last finite value before it (0 at the start)."""
    ok = np.isfinite(x)
    idx = np.where(ok, np.arange(x.size), 0)
    np.maximum.accumulate(idx, out=idx)
    out = np.where(ok, x, x[idx])
    return np.nan_to_num(out)


def _rmse(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    m = mask & np.isfinite(a) & np.isfinite(b)
    return float(np.sqrt(np.mean((a[m] - b[m]) ** 2))) if m.sum() else float("nan")


def _punctures_of(force: np.ndarray, trace: NeedleTrace, seg: Segmentation, opt: SegmentOptions) -> list[PunctureEvent]:
    """The punctures of a noise-free (predicted) force: every drop of at least the user's or the default drop."""
    window = max(2, round(opt.puncture_window_mm / max(seg.speed_mm_s / trace.sample_rate_hz, 1e-9)))
    found = find_punctures(_ffill(force), trace.depth_mm, trace.t_s, seg.contact_index,
                           seg.insertion_end_index + 1, opt.puncture_drop_n or DEFAULT_PUNCTURE_DROP_N, window)
    # As for the measurement: a fall while the arm decelerates at the end of the stroke is no puncture.
    return [p for p in found if trace.velocity_mm_s[p.trough_index] >= FULL_SPEED_FRACTION * seg.speed_mm_s]


def compare_trace(trace: NeedleTrace, predictor: Predictor, options: SegmentOptions | None = None,
                  metadata: dict[str, Any] | None = None,
                  punctures: Sequence[PunctureEvent] | None = None) -> TrialComparison:
    """Compare one measured trace with ``predictor``.

    :param punctures: the measured punctures when already known (a rig run's, see :mod:`rig_trial`).
    """
    opt = options or SegmentOptions()
    seg = segment(trace, opt, punctures)
    pred = np.asarray(predictor(trace, seg), dtype=float)
    pred_punct = _punctures_of(pred, trace, seg, opt)
    # The measured figures use the force smoothed as the segmentation saw it: the peak of raw noisy samples is
    # biased up by about 2–3 σ of the sensor's noise (over a N for the FT300's Fz).
    steady = steady_phase(trace, seg, pred_punct, opt.puncture_window_mm)
    measured = force_figures(trace, seg, moving_average(trace.force_n, seg.smooth_n), seg.punctures,
                             seg.contact_depth_mm, steady, slope_force=trace.force_n)
    predicted = force_figures(trace, seg, pred, pred_punct, seg.contact_depth_mm, steady)
    # The first-contact figures compare like with like: the prediction seen through the measurement's smoothing.
    # A centred mean over the sharp drop of the first puncture lowers that peak (by up to half the drop), and the
    # measured figure is always taken on the smoothed force: against the raw prediction it read 0.5–0.7 N low at
    # the thesis' slow speeds (gel10: 0.8–1.1 N measured against 1.5 N) while the curves agreed.
    predicted = replace(predicted, first_contact_force_n=first_contact_force(
        trace, seg, moving_average(pred, seg.smooth_n), seg.contact_depth_mm))
    # The peak likewise: the measured peak is the largest of many smoothed noisy samples, biased up by a few σ of
    # the smoothed noise over a long stroke (+0.6 N at 20 mm/s to 60 mm on the FT300), so the prediction's peak is
    # taken the same way, through seeded draws of the sensor's noise, and given with the range the draws span.
    mid, low, high = peak_as_measured(pred, seg.insertion_mask, seg.noise_n, seg.smooth_n)
    if math.isfinite(mid):
        predicted = replace(predicted, peak_force_n=mid, peak_low_n=low, peak_high_n=high)
    scored = seg.insertion_mask | seg.mask(Phase.RETRACTION)
    both = scored & np.isfinite(pred)
    corr = float(np.corrcoef(trace.force_n[both], pred[both])[0, 1]) if both.sum() > 2 and \
        np.std(pred[both]) > 0 else float("nan")
    return TrialComparison(
        name=trace.name, trace=trace, seg=seg, predicted=pred, predictor=getattr(predictor, "label", "prediction"),
        measured_figures=measured, predicted_figures=predicted,
        rmse_n=_rmse(trace.force_n, pred, scored), rmse_insertion_n=_rmse(trace.force_n, pred, seg.insertion_mask),
        rmse_retraction_n=_rmse(trace.force_n, pred, seg.mask(Phase.RETRACTION)), correlation=corr,
        metadata=dict(metadata or {}), options=opt, predicted_punctures=tuple(pred_punct),
        predicted_punctures_smoothed=tuple(_punctures_of(moving_average(pred, seg.smooth_n), trace, seg, opt)))


def run_metadata(run: RunLike) -> dict[str, Any]:
    """The run's ``run_start`` / ``run_stop`` records and status, flattened for the report."""
    meta: dict[str, Any] = {}
    for rec in ("run_start", "run_stop"):
        for k, v in (run.metadata.get(rec) or {}).items():
            meta[f"{rec}.{k}"] = v
    status = getattr(run, "status", None)
    if status is not None:
        meta["status"] = status
    path = getattr(run, "path", None)
    if path is not None:
        meta["path"] = str(path)
    return meta


def compare_run(run: RunLike, predictor: Predictor, options: SegmentOptions | None = None,
                name: str | None = None) -> TrialComparison:
    """Compare the ``/needle`` force of ``run`` (an MCAP run or an imported CSV) with ``predictor``.

    :param name: the trial's name in tables and reports (default: the recording's file stem).

    A rig trial is segmented with what its recording says (:mod:`pcnl_rig.analysis.rig_trial`): the protocol's
    insertion speed, the surface at depth 0, and the punctures of its insert phase as the run summary found them.
    """

    m = measured_run(run, options, name)
    c = compare_trace(m.trace, predictor, m.options, run_metadata(run), m.punctures)
    c = replace(c, registered=m.registered)
    return _with_stroke_figures(c, m.insert, predictor) if m.insert is not None else c


def _with_stroke_figures(c: TrialComparison, ins: InsertSamples, predictor: Predictor) -> TrialComparison:
    """A rig trial's peaks as its run summary and ``index.csv`` give them: taken on the insert phase's samples by
    :func:`detection.insertion_events`, the prediction read at those samples (a recorded prediction on depth, at
    the model's step, as the run summary reads it) and taken through the same noise and smoothing."""
    if isinstance(predictor, RecordedPredictor) and "depth_mm" in predictor.frame.columns:
        f = predictor.frame.sort_index()
        pred = force_at_depths(f["depth_mm"].to_numpy(dtype=float), f["axial_force_n"].to_numpy(dtype=float),
                               ins.depth_mm)
    else:
        pred = np.interp(ins.t_s, c.trace.t_s, np.nan_to_num(c.predicted))
    ev = insertion_events(ins.depth_mm, ins.force_n, puncture_drop_n=c.options.puncture_drop_n,
                          window_mm=c.options.puncture_window_mm, predicted_n=pred)
    if not (math.isfinite(ev.peak_force_n) and math.isfinite(ev.predicted_peak_n)):
        return c
    mid, low, high = ev.predicted_peak_n, ev.predicted_peak_low_n, ev.predicted_peak_high_n
    recorded = [c.metadata.get(f"run_stop.model_peak{k}_n") for k in ("", "_low", "_high")]
    if isinstance(predictor, RecordedPredictor) and all(isinstance(v, float) and math.isfinite(v) for v in recorded):
        # The run summary's own figure for the same prediction: its stroke's samples are the stream's, the
        # recording's insert phase may hold a sample or two more at full depth, and through the noise draws that
        # moved the model's peak by a few hundredths (3.146 against 3.108 N at 150 mm/s) — two numbers for one.
        mid, low, high = (float(v) for v in recorded)  # type: ignore[arg-type]
    measured = replace(c.measured_figures, peak_force_n=ev.peak_force_n)
    predicted = replace(c.predicted_figures, peak_force_n=mid, peak_low_n=low, peak_high_n=high)
    return replace(c, measured_figures=measured, predicted_figures=predicted, stroke=ev)


def compare_runs(runs: Sequence[RunLike], predictor: Predictor,
                 options: SegmentOptions | None = None) -> list[TrialComparison]:
    """:func:`compare_run` for each run of a series."""
    return [compare_run(r, predictor, options) for r in runs]


def series_summary(trials: Sequence[TrialComparison]) -> dict[str, Any]:
    """Mean, SD and range of the per-trial agreement over a series (JSON-ready)."""
    out: dict[str, Any] = {"trials": len(trials)}
    for key in ("rmse_n", "correlation"):
        vals = np.array([getattr(t, key) for t in trials], dtype=float)
        out[key] = _stats(vals)
    for key in ("peak_force_n", "steady_slope_n_per_mm"):
        vals = np.array([t.differences()[key] for t in trials], dtype=float)
        out[f"diff_{key}"] = _stats(vals)
        out[f"abs_diff_{key}"] = _stats(np.abs(vals))
    return out


def _stats(v: np.ndarray) -> dict[str, Any]:
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"mean": None, "sd": None, "min": None, "max": None}
    return {"mean": float(v.mean()), "sd": float(v.std(ddof=1)) if v.size > 1 else None, "min": float(v.min()),
            "max": float(v.max())}
