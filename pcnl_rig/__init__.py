"""pcnl-rig: rig controller, data logger and simulated devices for robotic needle insertion.

A UR5 arm pushes a percutaneous needle into ballistic gel at constant velocity while a Robotiq FT300 at the wrist
measures the forces; a lumped-parameter needle–tissue model predicts them.

The Python API (docs/api.md) — what ``pcnl-rig run``, ``demo``, ``compare`` and ``fit`` call:

* a rig — :class:`SimRig` (the simulated UR5 and FT300, in-process), :func:`load_rig` / :class:`RigConfig`;
* a series — :func:`load_protocol`, :func:`plan_protocol` (a dry run → :class:`Plan`), :func:`run_protocol`
  (→ :class:`SeriesResult` of :class:`TrialResult`);
* a recording — :func:`load_run` (→ :class:`Run`, one pandas DataFrame per topic);
* the model — :func:`preset`, :func:`model_params` (a preset name or a TOML file), :class:`ModelParams`;
* analysis — :func:`compare_run` with a :class:`ModelPredictor` or :class:`RecordedPredictor`
  (→ :class:`TrialComparison`), :func:`measured_run`, :func:`fit_runs` / :func:`fit_and_validate`
  (→ :class:`FittedSet` / :class:`FitResult`).

Names are imported on first use, so ``import pcnl_rig`` (and the command line's start-up) stays cheap.
"""

from __future__ import annotations

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any

try:
    __version__ = version("pcnl-rig")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+unknown"

if TYPE_CHECKING:
    from pcnl_rig.analysis.compare import TrialComparison, compare_run
    from pcnl_rig.analysis.predict import ModelPredictor, RecordedPredictor
    from pcnl_rig.analysis.rig_trial import measured_run
    from pcnl_rig.analysis.validate import FitResult, FittedSet, fit_and_validate, fit_runs
    from pcnl_rig.config import RigConfig, load_rig
    from pcnl_rig.experiment.plan import Plan
    from pcnl_rig.experiment.protocol import Protocol, load_protocol
    from pcnl_rig.experiment.results import SeriesResult, TrialResult
    from pcnl_rig.experiment.session import plan_protocol, run_protocol
    from pcnl_rig.model.params import ModelParams
    from pcnl_rig.model.presets import model_params, preset
    from pcnl_rig.recording.loader import Run, load_run
    from pcnl_rig.sim_doubles.simrig import SimRig

#: Public name → the module that defines it.
_API: dict[str, str] = {
    "SimRig": "pcnl_rig.sim_doubles.simrig",
    "RigConfig": "pcnl_rig.config",
    "load_rig": "pcnl_rig.config",
    "Protocol": "pcnl_rig.experiment.protocol",
    "load_protocol": "pcnl_rig.experiment.protocol",
    "Plan": "pcnl_rig.experiment.plan",
    "plan_protocol": "pcnl_rig.experiment.session",
    "run_protocol": "pcnl_rig.experiment.session",
    "SeriesResult": "pcnl_rig.experiment.results",
    "TrialResult": "pcnl_rig.experiment.results",
    "Run": "pcnl_rig.recording.loader",
    "load_run": "pcnl_rig.recording.loader",
    "ModelParams": "pcnl_rig.model.params",
    "preset": "pcnl_rig.model.presets",
    "model_params": "pcnl_rig.model.presets",
    "compare_run": "pcnl_rig.analysis.compare",
    "TrialComparison": "pcnl_rig.analysis.compare",
    "ModelPredictor": "pcnl_rig.analysis.predict",
    "RecordedPredictor": "pcnl_rig.analysis.predict",
    "measured_run": "pcnl_rig.analysis.rig_trial",
    "fit_runs": "pcnl_rig.analysis.validate",
    "fit_and_validate": "pcnl_rig.analysis.validate",
    "FittedSet": "pcnl_rig.analysis.validate",
    "FitResult": "pcnl_rig.analysis.validate",
}

__all__ = [
    "FitResult",
    "FittedSet",
    "ModelParams",
    "ModelPredictor",
    "Plan",
    "Protocol",
    "RecordedPredictor",
    "RigConfig",
    "Run",
    "SeriesResult",
    "SimRig",
    "TrialComparison",
    "TrialResult",
    "__version__",
    "compare_run",
    "fit_and_validate",
    "fit_runs",
    "load_protocol",
    "load_rig",
    "load_run",
    "measured_run",
    "model_params",
    "plan_protocol",
    "preset",
    "run_protocol",
]


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'pcnl_rig' has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value  # the next lookup is a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_API})
