"""Fit on some runs, predict the others: the parameter set for the model plus the errors on held-out runs.

A held-out run is predicted twice: by the fitted structure itself and by the lumped-parameter model with the fitted
parameter set, driven along the run's measured trajectory.  Nothing of a held-out run enters the prediction except its
trajectory and its detected contact depth (the origin of its displacement).
"""

from __future__ import annotations

import re
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from pcnl_rig.analysis.compare import TrialComparison, compare_trace, series_summary
from pcnl_rig.analysis.fitting import OkamuraFit, fit_okamura
from pcnl_rig.analysis.interval import UnseenInterval, peak_coverage, unseen_interval
from pcnl_rig.analysis.params_map import to_model_params
from pcnl_rig.analysis.phases import PunctureEvent, Segmentation, SegmentOptions, segment
from pcnl_rig.analysis.predict import ModelPredictor, OkamuraPredictor, Predictor
from pcnl_rig.analysis.reference import fit_line, versus_line
from pcnl_rig.analysis.rig_trial import MeasuredRun
from pcnl_rig.analysis.trace import NeedleTrace
from pcnl_rig.model.params import ModelParams


@dataclass(frozen=True)
class FitResult:
    """A fit, the model parameter set made from it, and the predictions of held-out runs."""

    fit: OkamuraFit
    params: ModelParams
    holdout_structure: list[TrialComparison] = field(default_factory=list)
    holdout_model: list[TrialComparison] = field(default_factory=list)
    notes: tuple[str, ...] = ()
    #: The held-out runs predicted by the straight-line reference fitted on the same runs as the model.
    holdout_line: list[TrialComparison] = field(default_factory=list)
    #: Interval for an unseen insertion (from the fitted runs) and its coverage of the held-out peaks.
    interval: UnseenInterval | None = None
    coverage: dict[str, Any] = field(default_factory=dict)
    #: The fitted runs predicted by the fitted set (the model, or the structure without it): the interval's input,
    #: and what a report of a fit with nothing held out shows.
    fitted_runs: list[TrialComparison] = field(default_factory=list)

    @property
    def best_holdout(self) -> list[TrialComparison]:
        """The model's held-out predictions if it was run, else the fitted structure's."""
        return self.holdout_model or self.holdout_structure

    def versus_line(self) -> dict[str, Any]:
        """The held-out errors of the model (or structure) beside the line's, with ratios (see reference.py)."""
        return versus_line(self.best_holdout, self.holdout_line) if self.holdout_line else {}

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: estimates with CIs, notes, and per-run held-out errors with their summary."""
        out: dict[str, Any] = {
            "runs": list(self.fit.runs),
            "estimates": {r["name"]: {k: _num(v) for k, v in r.items() if k != "name"} for r in self.fit.table()},
            "contact_depths_mm": self.fit.contact_depths_mm,
            "residual_rms_n": self.fit.residual_rms_n,
            "notes": list(self.fit.notes) + list(self.notes),
        }
        for key, trials in (("holdout_structure", self.holdout_structure), ("holdout_model", self.holdout_model)):
            if trials:
                out[key] = {"trials": [holdout_row(t) for t in trials], "summary": series_summary(trials)}
        if self.holdout_line:
            out["versus_line"] = self.versus_line()
        if self.interval is not None:
            out["unseen_interval"] = {"level": self.interval.level, "fitted_runs": self.interval.n_runs,
                                      "peak_offset_n": self.interval.peak_offset_n,
                                      "peak_half_width_n": self.interval.peak_half_width_n,
                                      "coverage": self.coverage or None}
        return out


def _num(v: Any) -> Any:
    if isinstance(v, float) and not np.isfinite(v):
        return None
    return v


def holdout_row(t: TrialComparison) -> dict[str, Any]:
    """The held-out error figures of one run."""
    s = t.summary()
    keys = ("trial", "measured_peak_force_n", "predicted_peak_force_n", "diff_peak_force_n", "rmse_n",
            "rmse_insertion_n", "rmse_retraction_n", "correlation")
    return {k: s[k] for k in keys}


@dataclass(frozen=True)
class FittedSet:
    """A fit and the model parameter set made from it, before any run is predicted with them (so that a caller can
    show and keep the estimates before a later step can fail)."""

    fit: OkamuraFit
    params: ModelParams
    #: What the mapping onto the base set did (see :func:`to_model_params`).
    notes: tuple[str, ...]
    traces: tuple[NeedleTrace, ...]
    segments: tuple[Segmentation, ...]


class _Segmenter:
    """How each trace is segmented and compared: a rig trial as its recording says, anything else with the options."""

    def __init__(self, options: SegmentOptions | None, rig_runs: Mapping[str, MeasuredRun] | None) -> None:
        self.options, self.how = options, dict(rig_runs or {})

    def options_for(self, t: NeedleTrace) -> SegmentOptions | None:
        return self.how[t.name].options if t.name in self.how else self.options

    def punctures_for(self, t: NeedleTrace) -> list[PunctureEvent] | None:
        return self.how[t.name].punctures if t.name in self.how else None

    def segment(self, t: NeedleTrace) -> Segmentation:
        return segment(t, self.options_for(t), self.punctures_for(t))

    def compare(self, t: NeedleTrace, predictor: Predictor) -> TrialComparison:
        return compare_trace(t, predictor, self.options_for(t), punctures=self.punctures_for(t))


def fit_runs(fit_traces: Sequence[NeedleTrace], base: ModelParams, *, options: SegmentOptions | None = None,
             rig_runs: Mapping[str, MeasuredRun] | None = None) -> FittedSet:
    """Fit ``fit_traces`` and map the fit onto ``base`` (parameters of :func:`fit_and_validate`)."""
    how = _Segmenter(options, rig_runs)
    segs = [how.segment(t) for t in fit_traces]
    fit = fit_okamura(fit_traces, options, segs)
    depth = max(float(t.depth_mm[s.insertion_end_index] - s.contact_depth_mm) for t, s in zip(fit_traces, segs,
                                                                                               strict=True))
    notes: list[str] = []
    params = to_model_params(fit.params, base, max_depth_mm=depth, notes=notes)
    return FittedSet(fit, params, tuple(notes), tuple(fit_traces), tuple(segs))


def predict_holdout(fitted: FittedSet, holdout_traces: Sequence[NeedleTrace], *,
                    options: SegmentOptions | None = None, with_model: bool = True,
                    rig_runs: Mapping[str, MeasuredRun] | None = None) -> FitResult:
    """Predict every run of ``holdout_traces`` (and, for the interval, the fitted runs) with ``fitted``
    (parameters of :func:`fit_and_validate`)."""
    how = _Segmenter(options, rig_runs)
    notes = list(fitted.notes)
    structure_p = OkamuraPredictor(fitted.fit.params)
    model_p = ModelPredictor(fitted.params, label="model (fitted set)")
    structure = [how.compare(t, structure_p) for t in holdout_traces]
    model = [how.compare(t, model_p) for t in holdout_traces] if with_model else []
    line = fit_line(fitted.traces, fitted.segments)
    lines = [how.compare(t, line) for t in holdout_traces]
    # The fitted runs predicted by the same predictor give the run-to-run spread of what it misses.
    fitted_runs = [how.compare(t, model_p if with_model else structure_p) for t in fitted.traces]
    interval = unseen_interval(fitted_runs)
    coverage: dict[str, Any] = {}
    if interval is not None:
        structure = [replace(c, band=interval.band(c)) for c in structure] if not with_model else structure
        model = [replace(c, band=interval.band(c)) for c in model]
        best = model or structure
        if best:
            coverage = peak_coverage(interval, best)
    else:
        notes.append("fewer than 3 fitted runs: no interval for an unseen insertion (it needs their spread)")
    return FitResult(fitted.fit, fitted.params, structure, model, tuple(notes), lines, interval, coverage,
                     fitted_runs)


def fit_and_validate(fit_traces: Sequence[NeedleTrace], holdout_traces: Sequence[NeedleTrace], base: ModelParams,
                     *, options: SegmentOptions | None = None, with_model: bool = True,
                     rig_runs: Mapping[str, MeasuredRun] | None = None) -> FitResult:
    """Fit ``fit_traces``, map the fit onto ``base``, and predict every run of ``holdout_traces``.

    :param with_model: also predict the held-out runs with the lumped-parameter model (slower than the structure).
    :param rig_runs: by trace name, how to segment a rig trial (its protocol speed, surface and punctures, see
        :func:`pcnl_rig.analysis.rig_trial.measured_run`); other traces are segmented with ``options``.
    """
    fitted = fit_runs(fit_traces, base, options=options, rig_runs=rig_runs)
    return predict_holdout(fitted, holdout_traces, options=options, with_model=with_model, rig_runs=rig_runs)


@dataclass(frozen=True)
class SplitGroup:
    """One group of ``fit --split``: the indices of its files that are fitted and those held out."""

    #: The file name without its trailing number, or the group a caller gave (a rig trial's speed and depth).
    key: Hashable
    fitted: list[int]
    held_out: list[int]


def split_groups(names: Sequence[str], groups: Sequence[Hashable | None] | None = None) -> list[SplitGroup]:
    """Alternate files within each group, in name order: the first fitted, the second held out, and so on (a group
    of one file is fitted).

    :param groups: per file, a group that replaces the one of its name, or None to group it by name (the name without
        its trailing number, e.g. ``liver1_insertion``).  The rig's repeats of one protocol point differ in trial
        number and site (``trial_001_S1_5mm_s_30mm_r1``), so their names cannot say which belong together.
    """
    keys: dict[tuple[str, Hashable], list[int]] = {}
    for i, n in enumerate(names):
        given = groups[i] if groups is not None else None
        keys.setdefault(("name", re.sub(r"\d+$", "", n)) if given is None else ("given", given), []).append(i)
    out = []
    for (_, key), idx in keys.items():
        ordered = sorted(idx, key=lambda i: names[i])
        out.append(SplitGroup(key, sorted(ordered[0::2]), sorted(ordered[1::2])))
    return out


def split_alternate(names: Sequence[str],
                    groups: Sequence[Hashable | None] | None = None) -> tuple[list[int], list[int]]:
    """Indices for fitting and holding out: alternate files within each group (:func:`split_groups`), so every group
    is half fitted, half held out."""
    parts = split_groups(names, groups)
    return sorted(i for g in parts for i in g.fitted), sorted(i for g in parts for i in g.held_out)
