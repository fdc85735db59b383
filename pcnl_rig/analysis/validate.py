"""Fit on some runs, predict the others: the parameter set for the model plus the errors on held-out runs.

A held-out run is predicted twice: by the fitted structure itself and by the lumped-parameter model with the fitted
parameter set, driven along the run's measured trajectory.  Nothing of a held-out run enters the prediction except its
trajectory and its detected contact depth (the origin of its displacement).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pcnl_rig.analysis.compare import TrialComparison, compare_trace, series_summary
from pcnl_rig.analysis.fitting import OkamuraFit, fit_okamura
from pcnl_rig.analysis.params_map import to_model_params
from pcnl_rig.analysis.phases import SegmentOptions, segment
from pcnl_rig.analysis.predict import ModelPredictor, OkamuraPredictor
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


def fit_and_validate(fit_traces: Sequence[NeedleTrace], holdout_traces: Sequence[NeedleTrace], base: ModelParams,
                     *, options: SegmentOptions | None = None, with_model: bool = True) -> FitResult:
    """Fit ``fit_traces``, map the fit onto ``base``, and predict every run of ``holdout_traces``.

    :param with_model: also predict the held-out runs with the lumped-parameter model (slower than the structure).
    """
    segs = [segment(t, options) for t in fit_traces]
    fit = fit_okamura(fit_traces, options, segs)
    depth = max(float(t.depth_mm[s.insertion_end_index] - s.contact_depth_mm) for t, s in zip(fit_traces, segs,
                                                                                               strict=True))
    notes: list[str] = []
    params = to_model_params(fit.params, base, max_depth_mm=depth, notes=notes)
    structure = [compare_trace(t, OkamuraPredictor(fit.params), options) for t in holdout_traces]
    model = [compare_trace(t, ModelPredictor(params, label="model (fitted set)"), options)
             for t in holdout_traces] if with_model else []
    return FitResult(fit, params, structure, model, tuple(notes))


def split_alternate(names: Sequence[str]) -> tuple[list[int], list[int]]:
    """Indices for fitting and holding out: alternate files within each group (a group is the name without its
    trailing number, e.g. ``liver1_insertion``), so every group is half fitted, half held out."""
    groups: dict[str, list[int]] = {}
    for i, n in enumerate(names):
        groups.setdefault(re.sub(r"\d+$", "", n), []).append(i)
    fit: list[int] = []
    hold: list[int] = []
    for idx in groups.values():
        ordered = sorted(idx, key=lambda i: names[i])
        fit.extend(ordered[0::2])
        hold.extend(ordered[1::2])
    return sorted(fit), sorted(hold)
