"""The thesis' seven correlation measures for every parameter–output pair.

Pearson, Spearman (rank) and Kendall correlation come from :mod:`scipy.stats`.  Standardized regression coefficients
(SRC) are the ordinary-least-squares coefficients of the standardized output on all standardized parameters; RSRC is
the same on ranks.  Partial correlation (PCC) correlates the residuals of a parameter and of the output after a linear
regression of each on all *other* parameters; PRCC is the same on ranks.  Rows where an output is not finite (a
sample whose scenario failed) are left out of that output's measures only.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
from scipy import stats

from pcnl_rig.analysis.sensitivity.spec import MEASURES

#: Columns of the long-format measure table.
MEASURE_COLUMNS = ("output", "parameter", "measure", "value", "p_value")


def _standardize(a: np.ndarray) -> np.ndarray:
    std = a.std(axis=0, ddof=1)
    return (a - a.mean(axis=0)) / std


def _ranks(a: np.ndarray) -> np.ndarray:
    return np.column_stack([stats.rankdata(a[:, j]) for j in range(a.shape[1])]) if a.ndim == 2 else stats.rankdata(a)


def regression_coefficients(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Standardized regression coefficients of ``y`` (n,) on the columns of ``x`` (n, k), with two-sided p-values.

    :returns: (coefficients (k,), p-values (k,)); NaN if the fit is degenerate (fewer rows than k + 2).
    """
    n, k = x.shape
    if n < k + 2:
        return np.full(k, np.nan), np.full(k, np.nan)
    zx = _standardize(x)
    zy = _standardize(y)
    coef, *_ = np.linalg.lstsq(zx, zy, rcond=None)
    # Standardized data have zero mean, so no intercept column is needed; one degree of freedom is still spent on it.
    dof = n - k - 1
    resid = zy - zx @ coef
    sigma2 = float(resid @ resid) / dof
    try:
        cov = sigma2 * np.linalg.inv(zx.T @ zx)
    except np.linalg.LinAlgError:
        return coef, np.full(k, np.nan)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = coef / se
    p = 2.0 * stats.t.sf(np.abs(t), dof)
    return coef, p


def partial_correlations(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Partial correlation of ``y`` with each column of ``x``, controlling linearly for the other columns.

    :returns: (coefficients (k,), two-sided p-values (k,)).
    """
    n, k = x.shape
    ones = np.ones((n, 1))
    r = np.full(k, np.nan)
    p = np.full(k, np.nan)
    dof = n - 2 - (k - 1)
    if dof < 1:
        return r, p
    for j in range(k):
        others = np.hstack([ones, np.delete(x, j, axis=1)])
        # One least-squares solve for both the parameter and the output against the other parameters.
        both = np.column_stack([x[:, j], y])
        coef, *_ = np.linalg.lstsq(others, both, rcond=None)
        res = both - others @ coef
        rx, ry = res[:, 0], res[:, 1]
        # If the other parameters explain y (or x_j) exactly, the residuals are rounding noise and the partial
        # correlation is 0/0: undefined, so NaN rather than a random number.
        tiny = 1e-20 * n
        if rx @ rx <= tiny * float(np.var(x[:, j]) + 1e-300) or ry @ ry <= tiny * float(np.var(y) + 1e-300):
            continue
        denom = float(np.sqrt((rx @ rx) * (ry @ ry)))
        r[j] = float(np.clip((rx @ ry) / denom, -1.0, 1.0))
        with np.errstate(divide="ignore"):
            t = r[j] * np.sqrt(dof / max(1.0 - r[j] ** 2, 1e-300))
        p[j] = float(2.0 * stats.t.sf(abs(t), dof))
    return r, p


def _pairwise(x: np.ndarray, y: np.ndarray, measure: str) -> tuple[np.ndarray, np.ndarray]:
    fn = {"pearson": stats.pearsonr, "spearman": stats.spearmanr, "kendall": stats.kendalltau}[measure]
    vals = np.full(x.shape[1], np.nan)
    ps = np.full(x.shape[1], np.nan)
    for j in range(x.shape[1]):
        res = fn(x[:, j], y)
        vals[j] = float(res.statistic)
        ps[j] = float(res.pvalue)
    return vals, ps


def measures_for_output(x: np.ndarray, y: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """All seven measures of one output ``y`` (n,) against parameters ``x`` (n, k).

    :returns: measure name → (values (k,), p-values (k,)); all NaN when ``y`` is constant or too short.
    """
    k = x.shape[1]
    nan = (np.full(k, np.nan), np.full(k, np.nan))
    keep = np.isfinite(y)
    x, y = x[keep], y[keep]
    if y.size < 3 or np.ptp(y) == 0.0:
        return dict.fromkeys(MEASURES, nan)
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    with warnings.catch_warnings():
        # A parameter constant within the kept rows gives NaN with a warning; NaN is the honest answer.
        warnings.simplefilter("ignore", stats.ConstantInputWarning)
        warnings.simplefilter("ignore", RuntimeWarning)
        for m in ("pearson", "spearman", "kendall"):
            out[m] = _pairwise(x, y, m)
        rx, ry = _ranks(x), _ranks(y)
        out["src"] = regression_coefficients(x, y)
        out["rsrc"] = regression_coefficients(rx, ry)
        out["pcc"] = partial_correlations(x, y)
        out["prcc"] = partial_correlations(rx, ry)
    return out


def compute_measures(samples: pd.DataFrame, outputs: pd.DataFrame, parameters: list[str]) -> pd.DataFrame:
    """The long table of every measure for every (output, parameter) pair.

    :param samples: one column per parameter (other columns ignored), one row per sample.
    :param outputs: one column per output, rows aligned with ``samples``.
    :param parameters: the varied parameters (columns of ``samples``) to compute measures for.
    :returns: columns ``output, parameter, measure, value, p_value``.
    """
    x = samples[parameters].to_numpy(dtype=float)
    rows: list[tuple[str, str, str, float, float]] = []
    for out_name in outputs.columns:
        y = outputs[out_name].to_numpy(dtype=float)
        per = measures_for_output(x, y)
        for m in MEASURES:
            vals, ps = per[m]
            rows.extend((str(out_name), par, m, float(vals[j]), float(ps[j])) for j, par in enumerate(parameters))
    return pd.DataFrame(rows, columns=list(MEASURE_COLUMNS))


def measure_matrix(table: pd.DataFrame, output: str) -> pd.DataFrame:
    """One output's measures as a parameter × measure matrix (the numbers behind one tornado plot)."""
    sub = table[table["output"] == output]
    wide = sub.pivot(index="parameter", columns="measure", values="value")
    return wide.reindex(columns=[m for m in MEASURES if m in wide.columns])
