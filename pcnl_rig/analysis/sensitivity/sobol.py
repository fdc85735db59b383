"""Variance-based (Sobol') sensitivity indices through SALib — first order (S1) and total order (ST)."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from pcnl_rig.analysis.sensitivity.sampling import sobol_problem
from pcnl_rig.analysis.sensitivity.spec import StudySpec

#: Columns of the long-format Sobol table.
SOBOL_COLUMNS = ("output", "parameter", "S1", "S1_conf", "ST", "ST_conf")


def sobol_indices(spec: StudySpec, outputs: pd.DataFrame) -> pd.DataFrame:
    """S1 and ST (with bootstrap confidence half-widths) of every output, from the outputs of the Sobol' design.

    Outputs that are constant or contain non-finite values get NaN indices: SALib's estimators need every row of
    the design, and a constant output has no variance to apportion.

    :param outputs: one column per output, rows in the order of :func:`draw_sobol_samples`.
    """
    from SALib.analyze import sobol as sobol_analyze

    problem = sobol_problem(spec)
    names: list[str] = list(problem["names"])  # type: ignore[call-overload]
    rows: list[tuple[str, str, float, float, float, float]] = []
    for out_name in outputs.columns:
        y = outputs[out_name].to_numpy(dtype=float)
        if not np.all(np.isfinite(y)) or np.ptp(y) == 0.0:
            rows.extend((str(out_name), n, np.nan, np.nan, np.nan, np.nan) for n in names)
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            res = sobol_analyze.analyze(problem, y, calc_second_order=False, num_resamples=spec.sobol.resamples,
                                        seed=spec.seed)
        rows.extend(
            (str(out_name), n, float(res["S1"][j]), float(res["S1_conf"][j]), float(res["ST"][j]),
             float(res["ST_conf"][j]))
            for j, n in enumerate(names)
        )
    return pd.DataFrame(rows, columns=list(SOBOL_COLUMNS))
