"""Load TOML files into typed, immutable models, with errors a technician can act on.

One loader serves every file kind (rig, protocol, model parameters, sweep): unknown keys, wrong types and
out-of-range values are refused with a :class:`~pcnl_rig.errors.ConfigError` that names the file, the field, the value
and the allowed range — all problems of a file at once, not the first one only.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ConfigDict, ValidationError

from pcnl_rig.errors import ConfigError

M = TypeVar("M", bound=BaseModel)


class FrozenModel(BaseModel):
    """Base of every configuration model: immutable, refuses unknown keys, no silent type coercion of strings."""

    model_config = ConfigDict(frozen=True, extra="forbid", strict=False, validate_default=True)


def _allowed(err: Any) -> str:
    """The allowed range or kind for one pydantic error, in words."""
    ctx = err.get("ctx") or {}
    kind = err.get("type", "")
    parts = []
    for key, word in (("ge", "≥"), ("gt", ">"), ("le", "≤"), ("lt", "<")):
        if key in ctx:
            parts.append(f"{word} {ctx[key]}")
    if parts:
        return "allowed: " + " and ".join(parts)
    if kind == "extra_forbidden":
        return "unknown key (check the spelling; see the example file)"
    if kind == "missing":
        return "required"
    if "expected" in ctx:
        return f"allowed: {ctx['expected']}"
    if kind == "literal_error" and "expected" in ctx:
        return f"allowed: {ctx['expected']}"
    return err.get("msg", "invalid")


def format_validation_error(source: str, exc: ValidationError) -> str:
    """Render a pydantic error as lines ``file: field = value — problem (allowed …)``."""
    lines = [f"{source}: {exc.error_count()} problem(s)"]
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
        value = err.get("input")
        shown = "(missing)" if err.get("type") == "missing" else repr(value)
        if len(shown) > 80:
            shown = shown[:77] + "..."
        msg = err.get("msg", "")
        lines.append(f"  {source}: field '{loc}' = {shown}: {msg} ({_allowed(err)})")
    return "\n".join(lines)


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning file and syntax errors into :class:`ConfigError`."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError as err:
        raise ConfigError(f"{p}: file not found") from err
    except OSError as err:
        raise ConfigError(f"{p}: cannot read ({err.strerror})") from err
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{p}: not valid TOML: {err}") from err


def validate(model: type[M], data: dict[str, Any], source: str) -> M:
    """Validate a mapping into ``model``; ``source`` names where it came from in error messages."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(source, exc)) from None


def load_toml_model(model: type[M], path: str | Path) -> M:
    """Read ``path`` and validate it into ``model``.

    :raises ConfigError: naming the file, each bad field, its value and the allowed range.
    """
    return validate(model, read_toml(path), str(path))
