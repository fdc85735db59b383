"""Scenario adapters: one batch of parameter overrides in, one array per output out.

Every scenario is called as ``run_scenario(scenario, base, overrides)`` where ``overrides`` maps dotted model field
paths to arrays of shape (B,).  The model scenarios go through :func:`pcnl_rig.model.batch_from_overrides`, so a
sweep can vary any field the model defines; ``synthetic`` is a constructed relation (linear, monotonic, null) for
checking the pipeline and a cluster end to end without the model; ``callable`` runs a user batch function.
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pcnl_rig import model
from pcnl_rig.analysis.sensitivity.spec import ModelSource, Param, ScenarioSpec, param_name
from pcnl_rig.errors import ConfigError, RigError
from pcnl_rig.model import stack_params

#: Paths the synthetic scenario reads (any not given defaults to 0.5).
SYNTHETIC_PATHS = ("synthetic.a", "synthetic.b", "synthetic.c")
#: Outputs of the synthetic scenario.
SYNTHETIC_OUTPUTS = ("linear", "monotonic", "null")

BatchFunction = Callable[[Any, Mapping[str, np.ndarray]], Mapping[str, Any]]


def synthetic(overrides: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """A constructed scenario with known answers.

    ``linear = 2·a − b`` (exactly linear in a and b, independent of c); ``monotonic = exp(4·a)`` (monotonic, not
    linear, in a alone); ``null`` is a deterministic hash of all three inputs, uniform on [0, 1) and unrelated to
    each of them.

    :raises ConfigError: for a path other than ``synthetic.a|b|c``.
    """
    unknown = sorted(set(overrides) - set(SYNTHETIC_PATHS))
    if unknown:
        raise ConfigError(f"synthetic scenario: unknown parameter path(s) {', '.join(unknown)}; "
                          f"known: {', '.join(SYNTHETIC_PATHS)}")
    size = len(next(iter(overrides.values()))) if overrides else 0
    a, b, c = (np.asarray(overrides.get(p, np.full(size, 0.5)), dtype=float) for p in SYNTHETIC_PATHS)
    return {"linear": 2.0 * a - b, "monotonic": np.exp(4.0 * a), "null": _hash_uniform(a, b, c)}


def _splitmix64(z: np.ndarray) -> np.ndarray:
    z = z + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def _hash_uniform(*columns: np.ndarray) -> np.ndarray:
    """A uniform [0, 1) value per row that is a deterministic hash of the rows' bits (so chunking cannot change it)."""
    state = np.zeros(columns[0].shape, dtype=np.uint64)
    with np.errstate(over="ignore"):
        for col in columns:
            state = _splitmix64(state ^ np.ascontiguousarray(col, dtype=np.float64).view(np.uint64))
    return (state >> np.uint64(11)).astype(np.float64) / float(1 << 53)


def resolve_base(source: ModelSource, scenario: ScenarioSpec) -> Any:
    """The base model parameters a study overrides: a preset or a parameter file; ``None`` for ``synthetic``.

    :raises ConfigError: for an unknown preset or a bad parameter file (from the model).
    """
    if scenario.kind == "synthetic":
        return None
    return model.model_params(Path(source.params_file) if source.params_file else source.preset)


def _load_callable(ref: str) -> BatchFunction:
    module_name, _, attr = ref.partition(":")
    try:
        fn = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as err:
        raise ConfigError(f"scenario.function = {ref!r}: cannot import ({err})") from err
    if not callable(fn):
        raise ConfigError(f"scenario.function = {ref!r} is not callable")
    return fn


def _base_values(base: Any) -> dict[str, float]:
    """Every batch-varying field of the base parameters, by dotted path."""
    return {path: float(arr[0]) for path, arr in stack_params([base]).values.items()}


def field_overrides(params: tuple[Param, ...], base: Any, columns: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Turn sampled parameter columns (by parameter name) into model field overrides (by dotted path).

    Expands ``*`` in paths against the base parameters' fields and applies ``nominal`` scaling.

    :raises ConfigError: if a pattern matches no field, or scaling is asked for without model parameters.
    """
    needs_base = any(p.nominal is not None or any("*" in t for t in p.targets) for p in params)
    known = _base_values(base) if base is not None and needs_base else {}
    overrides: dict[str, np.ndarray] = {}
    for p in params:
        values = np.asarray(columns[param_name(p)], dtype=float)
        for pattern in p.targets:
            if "*" in pattern:
                if base is None:
                    raise ConfigError(f"parameter '{param_name(p)}': '*' in {pattern!r} needs model parameters")
                regex = re.compile("^" + re.escape(pattern).replace(r"\*", r"[0-9]+") + "$")
                matched = [path for path in known if regex.match(path)]
                if not matched:
                    raise ConfigError(f"parameter '{param_name(p)}': {pattern!r} matches no model field")
            else:
                matched = [pattern]
            for path in matched:
                if p.nominal is None:
                    overrides[path] = values
                elif path in known:
                    overrides[path] = known[path] * values / p.nominal
                else:
                    raise ConfigError(f"parameter '{param_name(p)}': cannot scale {path!r} by value/nominal: "
                                      "it is not a model field" + ("" if base is not None else " (no model here)"))
    return overrides


def run_scenario(scenario: ScenarioSpec, base: Any, overrides: Mapping[str, np.ndarray]) -> Mapping[str, Any]:
    """Run one batch of a scenario; returns every output the scenario produces (arrays of shape (B,)).

    :raises ConfigError: for an unknown parameter path (raised by the model) or a bad callable reference.
    """
    if scenario.kind == "synthetic":
        return synthetic(overrides)
    if scenario.kind == "callable":
        return _load_callable(scenario.function)(base, overrides)
    batch = model.batch_from_overrides(base, dict(overrides))
    # The scenario kinds are named after the model's batch functions: first_contact, reach_target, deflection.
    fn = getattr(model, scenario.kind)
    if scenario.kind == "first_contact":
        return fn(batch, scenario.speed_mm_s)
    return fn(batch)


def select_outputs(result: Mapping[str, Any], outputs: tuple[str, ...], size: int) -> dict[str, np.ndarray]:
    """The requested outputs of one batch as float arrays (booleans become 0/1), shape-checked.

    :raises ConfigError: if an output is missing (naming those the scenario has).
    :raises RigError: if the scenario returned an array of the wrong shape.
    """
    missing = [o for o in outputs if o not in result]
    if missing:
        raise ConfigError(f"output(s) {', '.join(missing)} not produced by the scenario; it produces: "
                          f"{', '.join(sorted(result))}")
    selected: dict[str, np.ndarray] = {}
    for name in outputs:
        arr = np.asarray(result[name], dtype=float).reshape(-1)
        if arr.shape != (size,):
            raise RigError(f"scenario output '{name}' has shape {arr.shape}, expected ({size},)")
        selected[name] = arr
    return selected
