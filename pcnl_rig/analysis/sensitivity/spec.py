"""The sweep specification: one TOML file describing a sensitivity study.

A study names the model parameters to vary (each with a distribution or a grid), the fixed overrides, the scenario
that turns a parameter set into outputs, the outputs to analyse, the sample count and the seed — and, optionally,
the findings it is expected to reproduce, so the report can check them point by point.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator

from pcnl_rig.errors import ConfigError
from pcnl_rig.resources import resolve_shipped
from pcnl_rig.validation import FrozenModel, load_toml_model, validate

#: Correlation measures the thesis used, in the order its tornado plots show them.
MEASURES: tuple[str, ...] = ("pearson", "spearman", "kendall", "src", "rsrc", "pcc", "prcc")

#: Scenarios a sweep can run; ``callable`` runs a user function given as ``module:attribute``.
ScenarioKind = Literal["first_contact", "reach_target", "deflection", "synthetic", "callable"]
Measure = Literal["pearson", "spearman", "kendall", "src", "rsrc", "pcc", "prcc"]


class _ParamBase(FrozenModel):
    """What every parameter kind shares: which model field(s) it sets, and how it is named.

    ``path`` names one dotted model field; ``paths`` several that take the same value (``*`` matches a list index,
    e.g. ``tissue.layers.*.stiffness`` sets every layer).  With ``nominal``, the sampled value is a physical quantity
    the model does not have as a field (say the tissue's Young's modulus) and each field is set to
    ``base value × sample / nominal`` — a lumped stiffness scales with the modulus it is derived from.  With
    ``dummy = true`` the parameter is sampled and analysed but sets nothing: for a quantity the model lacks.
    """

    path: str = Field(default="", description="dotted model field path, e.g. 'deflection.natural_length_m'")
    paths: tuple[str, ...] = Field(default=(), description="several field paths set together ('*' = any index)")
    nominal: float | None = Field(default=None, gt=0, description="scale the fields' base values by value/nominal")
    name: str = Field(default="", pattern=r"^[A-Za-z0-9_.-]*$", description="column name; default: last path part")
    label: str = Field(default="", description="axis label with unit for plots")
    dummy: bool = Field(default=False, description="sampled and analysed, but sets no model field (see below)")

    @model_validator(mode="after")
    def _one_target(self) -> _ParamBase:
        if self.dummy:
            # A dummy parameter stands for a quantity the model does not have: its measures show the noise floor
            # of the study, and a finding about it tests whether the model can reproduce that finding at all.
            if self.path or self.paths or not self.name:
                raise ValueError("a dummy parameter has a 'name' and no 'path' or 'paths'")
            return self
        if bool(self.path) == bool(self.paths):
            raise ValueError("give exactly one of 'path' (one field) or 'paths' (several fields)")
        if self.paths and not self.name:
            raise ValueError("a parameter with 'paths' needs a 'name'")
        return self

    @property
    def targets(self) -> tuple[str, ...]:
        """The field path patterns this parameter sets (none for a dummy)."""
        if self.dummy:
            return ()
        return self.paths or (self.path,)


class UniformParam(_ParamBase):
    """A parameter drawn uniformly from ``[low, high]``."""

    distribution: Literal["uniform"]
    low: float
    high: float

    @model_validator(mode="after")
    def _ordered(self) -> UniformParam:
        if not self.high > self.low:
            raise ValueError(f"high ({self.high}) must be greater than low ({self.low})")
        return self


class NormalParam(_ParamBase):
    """A parameter drawn from a normal distribution, optionally truncated to ``[low, high]`` (by clipping)."""

    distribution: Literal["normal"]
    mean: float
    std: float = Field(gt=0)
    low: float | None = None
    high: float | None = None


class FixedParam(_ParamBase):
    """A parameter held at one value for every sample (an override of the base parameters)."""

    distribution: Literal["fixed"]
    value: float


class GridParam(_ParamBase):
    """A parameter stepped over a grid: explicit ``values``, or ``count`` points from ``low`` to ``high``."""

    distribution: Literal["grid"]
    values: tuple[float, ...] = ()
    low: float | None = None
    high: float | None = None
    count: int | None = Field(default=None, ge=2, le=100_000)

    @model_validator(mode="after")
    def _one_form(self) -> GridParam:
        ranged = self.low is not None and self.high is not None and self.count is not None
        if bool(self.values) == ranged:
            raise ValueError("give either 'values' or all of 'low', 'high' and 'count'")
        return self

    def points(self) -> tuple[float, ...]:
        """The grid points, in order."""
        if self.values:
            return self.values
        assert self.low is not None and self.high is not None and self.count is not None
        step = (self.high - self.low) / (self.count - 1)
        return tuple(self.low + i * step for i in range(self.count))


Param = Annotated[UniformParam | NormalParam | FixedParam | GridParam, Field(discriminator="distribution")]


class ModelSource(FrozenModel):
    """Where the base parameters come from: a preset name or a parameter TOML file (relative to the spec)."""

    preset: str = "thesis"
    params_file: str = ""


class ScenarioSpec(FrozenModel):
    """The scenario every sample runs, and its settings."""

    kind: ScenarioKind
    speed_mm_s: float = Field(default=20.0, gt=0, le=1000, description="insertion speed (first_contact)")
    function: str = Field(default="", description="'module:attribute' of a batch function (kind = 'callable')")

    @model_validator(mode="after")
    def _function_given(self) -> ScenarioSpec:
        if self.kind == "callable" and ":" not in self.function:
            raise ValueError("kind 'callable' needs function = 'package.module:function'")
        return self


class SobolSpec(FrozenModel):
    """Variance-based (Sobol) indices by SALib: a Saltelli/Sobol' design of ``base_samples`` × (D + 2) rows."""

    enabled: bool = False
    base_samples: int = Field(default=256, ge=8, le=1_048_576)
    resamples: int = Field(default=100, ge=10, le=10_000)

    @field_validator("base_samples")
    @classmethod
    def _power_of_two(cls, v: int) -> int:
        # Sobol' sequences keep their balance properties only for powers of two; SALib warns otherwise.
        if v & (v - 1):
            raise ValueError(f"must be a power of two (e.g. {1 << (v.bit_length() - 1)} or {1 << v.bit_length()})")
        return v


class Finding(FrozenModel):
    """One finding the study is expected to reproduce, and how to check it.

    kinds: ``negligible`` — ``|measure| < threshold`` for the parameter against every listed output;
    ``sign`` — the measure has the given sign and ``|measure| ≥ threshold``;
    ``linear`` — Pearson ≥ threshold in magnitude with the given sign (a near-linear relation);
    ``dominant`` — the parameter has the largest ``|measure|`` of all parameters for each listed output;
    ``output_range`` — the output's 5–95 % range lies within ``[low, high]``;
    ``output_max`` — the output's largest value lies within ``[low, high]`` (for "grows by up to …");
    ``not_computed`` — the study cannot check it; ``argument`` says why;
    ``report`` — the thesis states no result: the run's measure for the parameter is shown, with no verdict.

    ``argument`` is the physical reasoning that goes with the verdict: why the model disagrees, or that an agreement
    holds by construction.  Every finding of the thesis is listed, so the report compares them all point by point.
    """

    text: str = Field(min_length=1, description="the finding as the thesis states it")
    kind: Literal["negligible", "sign", "linear", "dominant", "output_range", "output_max", "not_computed",
                  "report"]
    parameter: str = ""
    outputs: tuple[str, ...] = ()
    measure: Measure = "prcc"
    threshold: float = Field(default=0.2, ge=0, le=1)
    sign: Literal[-1, 1] = 1
    low: float | None = None
    high: float | None = None
    argument: str = Field(default="", description="physical argument beside the verdict")

    @model_validator(mode="after")
    def _complete(self) -> Finding:
        if self.kind == "not_computed":
            if not self.argument:
                raise ValueError("a 'not_computed' finding needs 'argument' (why it is not computed)")
            return self
        about_output = self.kind in ("output_range", "output_max")
        if not about_output and not self.parameter:
            raise ValueError(f"a '{self.kind}' finding needs 'parameter'")
        if about_output and (self.low is None or self.high is None or not self.outputs):
            raise ValueError(f"an '{self.kind}' finding needs 'outputs', 'low' and 'high'")
        return self


class StudySpec(FrozenModel):
    """A whole sensitivity study, as read from a sweep TOML file."""

    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")
    title: str = ""
    description: str = ""
    samples: int = Field(default=200, ge=3, le=10_000_000)
    seed: int = Field(default=0, ge=0, le=2**63 - 1)
    chunk_size: int = Field(default=256, ge=1, le=10_000_000)
    model: ModelSource = ModelSource()
    scenario: ScenarioSpec
    # No min_length here: pydantic would report it as well whenever one element is bad; checked in _consistent.
    parameters: tuple[Param, ...]
    outputs: tuple[str, ...] = Field(min_length=1)
    sobol: SobolSpec = SobolSpec()
    findings: tuple[Finding, ...] = ()

    @model_validator(mode="after")
    def _consistent(self) -> StudySpec:
        names = [param_name(p) for p in self.parameters]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"parameter names must be unique; repeated: {', '.join(dupes)} (set 'name')")
        paths = [t for p in self.parameters for t in p.targets]
        if len(set(paths)) != len(paths):
            raise ValueError("a field path is set by two parameters")
        if not self.parameters:
            raise ValueError("list at least one [[parameters]] table")
        if not [p for p in self.parameters if not isinstance(p, FixedParam)]:
            raise ValueError("at least one parameter must vary (uniform, normal or grid)")
        if len(set(self.outputs)) != len(self.outputs):
            raise ValueError("an output is listed twice")
        grid = [p for p in self.parameters if isinstance(p, GridParam)]
        if grid and self.sobol.enabled:
            raise ValueError("Sobol indices need random parameters; a grid study cannot enable [sobol]")
        for f in self.findings:
            if f.parameter and f.parameter not in names:
                raise ValueError(f"finding '{f.text}' names parameter '{f.parameter}'; known: {', '.join(names)}")
            unknown = [o for o in f.outputs if o not in self.outputs]
            if unknown:
                raise ValueError(f"finding '{f.text}' names unknown output(s) {', '.join(unknown)}")
        return self

    @property
    def varied(self) -> tuple[UniformParam | NormalParam | GridParam, ...]:
        """The parameters that vary between samples (the ones the measures are computed for)."""
        return tuple(p for p in self.parameters if not isinstance(p, FixedParam))

    @property
    def is_grid(self) -> bool:
        """True when the design is a full factorial grid rather than random samples."""
        return any(isinstance(p, GridParam) for p in self.parameters)

    def with_overrides(self, *, samples: int | None = None, seed: int | None = None,
                       chunk_size: int | None = None) -> StudySpec:
        """A copy with command-line overrides applied (validated like the file)."""
        data = self.model_dump()
        for key, value in (("samples", samples), ("seed", seed), ("chunk_size", chunk_size)):
            if value is not None:
                data[key] = value
        return validate(StudySpec, data, f"sweep '{self.name}' (command-line overrides)")


def param_name(p: UniformParam | NormalParam | FixedParam | GridParam) -> str:
    """The column name of a parameter: its ``name``, else the last component of its path."""
    return p.name or p.path.rsplit(".", 1)[-1]


def param_label(p: UniformParam | NormalParam | FixedParam | GridParam) -> str:
    """The plot label of a parameter: its ``label``, else its name."""
    return p.label or param_name(p)


def load_spec(path: str | Path) -> StudySpec:
    """Read and validate a sweep TOML file (or a shipped one by name, e.g. ``sweeps/tissue.toml``:
    :func:`~pcnl_rig.resources.resolve_shipped`).

    :raises ConfigError: naming the file, each bad field, its value and the allowed range.
    """
    path = resolve_shipped(path, "sweep")
    spec = load_toml_model(StudySpec, path)
    if spec.model.params_file and not Path(spec.model.params_file).is_absolute():
        # A parameter file is found next to the spec, so a study directory can be moved as a whole.
        resolved = (Path(path).parent / spec.model.params_file).resolve()
        if not resolved.exists():
            raise ConfigError(f"{path}: field 'model.params_file' = {spec.model.params_file!r}: file not found "
                              f"(looked at {resolved})")
        data = spec.model_dump()
        data["model"]["params_file"] = str(resolved)
        spec = validate(StudySpec, data, str(path))
    return spec
