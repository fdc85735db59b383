"""Seeded sample designs: every sample is drawn up front from the seed, before any chunking.

Because the whole design exists before execution, the results cannot depend on the chunk size, the order in which
chunks finish, or whether they ran locally or on a cluster.  Each parameter draws from its own stream, seeded by the
study seed and a stable hash of the parameter's name, so adding a parameter to a study does not change the samples of
the others.
"""

from __future__ import annotations

import hashlib
import itertools
import math

import numpy as np
import pandas as pd

from pcnl_rig.analysis.sensitivity.spec import (
    FixedParam,
    GridParam,
    NormalParam,
    StudySpec,
    UniformParam,
    param_name,
)
from pcnl_rig.errors import ConfigError


def _stream(seed: int, key: str) -> np.random.Generator:
    """An independent generator for one parameter: seed + a stable (not Python ``hash``) digest of its path."""
    digest = int.from_bytes(hashlib.sha256(key.encode("utf-8")).digest()[:8], "little")
    return np.random.default_rng(np.random.SeedSequence([seed, digest]))


def _draw(p: UniformParam | NormalParam, n: int, seed: int) -> np.ndarray:
    rng = _stream(seed, param_name(p))
    if isinstance(p, UniformParam):
        return rng.uniform(p.low, p.high, n)
    values = rng.normal(p.mean, p.std, n)
    # Clipping (not rejection) keeps each sample's value a function of the seed and its index alone.
    lo = -np.inf if p.low is None else p.low
    hi = np.inf if p.high is None else p.high
    return np.clip(values, lo, hi)


def design_size(spec: StudySpec) -> int:
    """Rows of the correlation design: ``samples``, or the number of grid points of a grid study."""
    grid = [p for p in spec.parameters if isinstance(p, GridParam)]
    if grid:
        return math.prod(len(p.points()) for p in grid)
    return spec.samples


def draw_samples(spec: StudySpec) -> pd.DataFrame:
    """The Monte Carlo (or grid) design of a study: one row per sample, one column per parameter name.

    Fixed parameters are included as constant columns so the Parquet file is a complete record of each run.

    :raises ConfigError: if the design would be empty or unreasonably large.
    """
    n = design_size(spec)
    if n < 3:
        raise ConfigError(f"sweep '{spec.name}': {n} sample(s) — correlation measures need at least 3")
    grid = [p for p in spec.parameters if isinstance(p, GridParam)]
    columns: dict[str, np.ndarray] = {}
    if grid:
        # Full factorial: the first grid parameter varies slowest, like nested loops written in file order.
        rows = np.array(list(itertools.product(*(p.points() for p in grid))), dtype=float)
        for i, g in enumerate(grid):
            columns[param_name(g)] = rows[:, i]
    for p in spec.parameters:
        if isinstance(p, UniformParam | NormalParam):
            columns[param_name(p)] = _draw(p, n, spec.seed)
        elif isinstance(p, FixedParam):
            columns[param_name(p)] = np.full(n, p.value, dtype=float)
    order = [param_name(p) for p in spec.parameters]
    frame = pd.DataFrame({k: columns[k] for k in order})
    frame.index.name = "sample"
    return frame


def sobol_problem(spec: StudySpec) -> dict[str, object]:
    """The SALib problem dictionary of a study's random parameters (fixed ones stay overrides)."""
    names: list[str] = []
    bounds: list[list[float]] = []
    dists: list[str] = []
    for p in spec.varied:
        if isinstance(p, UniformParam):
            names.append(param_name(p))
            bounds.append([p.low, p.high])
            dists.append("unif")
        elif isinstance(p, NormalParam):
            if p.low is not None or p.high is not None:
                raise ConfigError(f"sweep '{spec.name}': parameter '{param_name(p)}': Sobol indices support "
                                  "untruncated normal distributions only (remove low/high, or use uniform)")
            names.append(param_name(p))
            bounds.append([p.mean, p.std])
            dists.append("norm")
    return {"num_vars": len(names), "names": names, "bounds": bounds, "dists": dists}


def draw_sobol_samples(spec: StudySpec) -> pd.DataFrame:
    """The Sobol' design (SALib, first and total order): ``base_samples × (D + 2)`` rows.

    :raises ConfigError: if Sobol indices are not enabled or a parameter's distribution is unsupported.
    """
    from SALib.sample import sobol as sobol_sample

    if not spec.sobol.enabled:
        raise ConfigError(f"sweep '{spec.name}': [sobol] is not enabled")
    problem = sobol_problem(spec)
    values = sobol_sample.sample(problem, spec.sobol.base_samples, calc_second_order=False, seed=spec.seed)
    names = list(problem["names"])  # type: ignore[call-overload]
    columns: dict[str, np.ndarray] = {name: values[:, i] for i, name in enumerate(names)}
    for p in spec.parameters:
        if isinstance(p, FixedParam):
            columns[param_name(p)] = np.full(values.shape[0], p.value, dtype=float)
    frame = pd.DataFrame({param_name(p): columns[param_name(p)] for p in spec.parameters})
    frame.index.name = "sample"
    return frame
