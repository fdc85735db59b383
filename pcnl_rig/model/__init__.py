"""The lumped-parameter needle–tissue model: pure numerics, no I/O, batchable.

Public API (others code against these names):

* parameters — :class:`ModelParams` (sections ``needle``, ``tissue.layers``, ``deflection``, ``grid``, ``target``,
  ``controller``), :func:`preset` / :data:`PRESETS`, :func:`model_params` (a preset name or a TOML file),
  :func:`load_params` / :func:`save_params`;
* batches — :class:`ParamBatch`, :func:`batch_from_overrides`, :func:`stack_params`;
* runs — :func:`simulate_insertion` → :class:`InsertionResult`;
* scenarios — :func:`first_contact`, :func:`deflection`, :func:`reach_target` (batch in, dict of (B,) arrays out);
* the doubles' stepping object — :class:`InsertionStepper` → :class:`StepOutput`.
"""

from pcnl_rig.model.batch import ParamBatch, as_batch, batch_from_overrides, stack_params, varying_paths
from pcnl_rig.model.insertion import InsertionResult, MotionProfile, insertion_profile, run_profile, simulate_insertion
from pcnl_rig.model.params import (
    ControllerParams,
    DeflectionParams,
    GridParams,
    LayerParams,
    ModelParams,
    NeedleParams,
    TargetParams,
    TissueParams,
)
from pcnl_rig.model.presets import PRESETS, model_params, preset
from pcnl_rig.model.scenarios import deflection, first_contact, reach_target
from pcnl_rig.model.stepper import InsertionStepper, StepOutput
from pcnl_rig.model.tomlio import load_params, params_to_toml, save_params

__all__ = [
    "PRESETS",
    "ControllerParams",
    "DeflectionParams",
    "GridParams",
    "InsertionResult",
    "InsertionStepper",
    "LayerParams",
    "ModelParams",
    "MotionProfile",
    "NeedleParams",
    "ParamBatch",
    "StepOutput",
    "TargetParams",
    "TissueParams",
    "as_batch",
    "batch_from_overrides",
    "deflection",
    "first_contact",
    "insertion_profile",
    "load_params",
    "model_params",
    "params_to_toml",
    "preset",
    "reach_target",
    "run_profile",
    "save_params",
    "simulate_insertion",
    "stack_params",
    "varying_paths",
]
