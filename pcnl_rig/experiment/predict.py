"""The model's predictions for a plan: peak axial force per trial, and the force-versus-depth curve for overlays."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pcnl_rig.analysis.detection import force_at_depths
from pcnl_rig.experiment.plan import Trial, trial_order
from pcnl_rig.experiment.protocol import Protocol
from pcnl_rig.model.insertion import simulate_insertion
from pcnl_rig.model.params import ModelParams
from pcnl_rig.model.presets import model_params

__all__ = ["PredictedCurve", "model_params", "predict_curve", "predict_peaks", "trial_predictor"]


@dataclass(frozen=True, slots=True)
class PredictedCurve:
    """The model's axial force (N, positive = resisting) against tip depth (mm) and time (s) for one insertion."""

    t_s: np.ndarray
    depth_mm: np.ndarray
    axial_force_n: np.ndarray

    @property
    def peak_n(self) -> float:
        return float(np.max(self.axial_force_n)) if self.axial_force_n.size else 0.0

    def at_depths(self, depth_mm: np.ndarray) -> np.ndarray:
        """The curve's force at each recorded depth of an insertion (:func:`detection.force_at_depths`)."""
        return force_at_depths(self.depth_mm, self.axial_force_n, depth_mm)


def predict_curve(params: ModelParams, speed_mm_s: float, depth_mm: float, *, accel_mm_s2: float = 1000.0,
                  standoff_mm: float = 5.0) -> PredictedCurve:
    """Simulate one constant-velocity insertion, as the runner performs it."""
    result = simulate_insertion(params, speed_mm_s=speed_mm_s, depth_mm=depth_mm, accel_mm_s2=accel_mm_s2,
                                standoff_mm=standoff_mm)
    return PredictedCurve(np.asarray(result.t_s, dtype=float), np.asarray(result.tip_depth_mm[0], dtype=float),
                          np.asarray(result.axial_force_n[0], dtype=float))


def predict_peaks(protocol: Protocol, model: str | Path | ModelParams) -> list[float]:
    """The predicted peak axial force (N) of every trial in execution order.

    :raises ConfigError: the model preset or file is unknown or invalid.
    """
    params = model_params(model)
    cache: dict[tuple[float, float], float] = {}
    peaks = []
    for speed, depth, _ in trial_order(protocol):
        key = (speed, depth)
        if key not in cache:
            cache[key] = predict_curve(params, speed, depth, accel_mm_s2=protocol.insertion.acceleration_mm_s2,
                                       standoff_mm=protocol.approach.standoff_mm).peak_n
        peaks.append(cache[key])
    return peaks


def trial_predictor(protocol: Protocol, params: ModelParams) -> Callable[[Trial], PredictedCurve]:
    """The model's curve for a trial, as the runner performs it: what ``run --model`` and ``demo`` record on
    ``/model/prediction`` (one code path for both)."""

    def predictor(trial: Trial) -> PredictedCurve:
        return predict_curve(params, trial.speed_mm_s, trial.depth_mm,
                             accel_mm_s2=protocol.insertion.acceleration_mm_s2,
                             standoff_mm=protocol.approach.standoff_mm)

    return predictor
