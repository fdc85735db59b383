"""The model's predictions for a plan: peak axial force per trial, and the force-versus-depth curve for overlays."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from pcnl_rig.experiment.plan import trial_order
from pcnl_rig.experiment.protocol import Protocol

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class PredictedCurve:
    """The model's axial force (N) against tip depth (mm) for one speed and depth."""

    depth_mm: np.ndarray
    axial_force_n: np.ndarray

    @property
    def peak_n(self) -> float:
        return float(np.max(np.abs(self.axial_force_n))) if self.axial_force_n.size else 0.0


def _model_params(model: str) -> Any:
    from pathlib import Path

    from pcnl_rig import model as m

    if Path(model).suffix == ".toml":
        return m.load_params(model)  # type: ignore[attr-defined]
    return m.preset(model)  # type: ignore[attr-defined]


def predict_curve(model: str, speed_mm_s: float, depth_mm: float) -> PredictedCurve:
    """Simulate one constant-velocity insertion with the model.

    :param model: a preset name (``gel10``) or a parameter file (``.toml``).
    :raises ConfigError: the preset or file is unknown or invalid (from the model package).
    """
    from pcnl_rig import model as m

    result = m.simulate_insertion(_model_params(model), speed_mm_s=speed_mm_s, depth_mm=depth_mm)  # type: ignore[attr-defined]
    depth = np.asarray(result.depth_mm, dtype=float).reshape(-1)
    force = np.asarray(result.axial_force_n, dtype=float).reshape(-1)
    return PredictedCurve(depth, force)


def predict_peaks(protocol: Protocol, model: str) -> list[float] | None:
    """The predicted peak axial force (N) of every trial in execution order; None when the model is unavailable."""
    try:
        from pcnl_rig import model as m

        if not hasattr(m, "simulate_insertion"):
            raise ImportError("pcnl_rig.model.simulate_insertion")
    except ImportError:
        # The model package is optional for planning: a dry run without it still checks every target.
        log.warning("the needle–tissue model is not available: no predicted forces in the plan")
        return None
    cache: dict[tuple[float, float], float] = {}
    peaks = []
    for speed, depth, _ in trial_order(protocol):
        key = (speed, depth)
        if key not in cache:
            cache[key] = predict_curve(model, speed, depth).peak_n
        peaks.append(cache[key])
    return peaks
