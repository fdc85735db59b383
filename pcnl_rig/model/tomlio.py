"""Read and write parameter sets as TOML, exactly (floats are written with ``repr``, which round-trips)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from pcnl_rig.errors import ConfigError
from pcnl_rig.model.params import ModelParams
from pcnl_rig.validation import load_toml_model


def load_params(path: str | Path) -> ModelParams:
    """Load a parameter set from TOML.

    :raises ConfigError: naming the file, each bad field, its value and the allowed range.
    """
    return load_toml_model(ModelParams, path)


def _scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        text = repr(value)
        return text if any(c in text for c in ".eE") else text + ".0"
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
        return f'"{escaped}"'
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def _emit(table: dict[str, Any], prefix: str, out: list[str]) -> None:
    scalars = {k: v for k, v in table.items() if not isinstance(v, dict | list)}
    for key, value in scalars.items():
        out.append(f"{key} = {_scalar(value)}")
    for key, value in table.items():
        name = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict):
            out.append("")
            out.append(f"[{name}]")
            _emit(value, name, out)
        elif isinstance(value, list):
            for item in value:
                out.append("")
                out.append(f"[[{name}]]")
                _emit(item, name, out)


def params_to_toml(params: ModelParams) -> str:
    """The TOML text of a parameter set."""
    out = ["# pcnl-rig needle–tissue model parameters (SI units; see docs/model.md)"]
    _emit(params.model_dump(mode="python"), "", out)
    return "\n".join(out) + "\n"


def save_params(params: ModelParams, path: str | Path) -> None:
    """Write a parameter set to TOML so that :func:`load_params` gives it back exactly.

    :raises ConfigError: if the file cannot be written.
    """
    p = Path(path)
    try:
        p.write_text(params_to_toml(params), encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{p}: cannot write ({err.strerror})") from err
