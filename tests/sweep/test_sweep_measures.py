"""The seven correlation measures against scipy, statsmodels and independent formulas, on constructed data."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import statsmodels.api as sm
from scipy import stats

from pcnl_rig.analysis.sensitivity.measures import (
    compute_measures,
    measure_matrix,
    measures_for_output,
    partial_correlations,
    regression_coefficients,
)
from pcnl_rig.analysis.sensitivity.spec import MEASURES


@pytest.fixture
def data() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(11)
    x = rng.uniform(0.0, 1.0, (400, 3))
    y = 3.0 * x[:, 0] - 1.0 * x[:, 1] + 0.4 * rng.normal(size=400)
    return x, y


def _zscore(a: np.ndarray) -> np.ndarray:
    return (a - a.mean(axis=0)) / a.std(axis=0, ddof=1)


def _ranks(a: np.ndarray) -> np.ndarray:
    return np.column_stack([stats.rankdata(a[:, j]) for j in range(a.shape[1])])


def _pcc_from_precision(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Partial correlations from the inverse correlation matrix — a formula independent of residual regression."""
    prec = np.linalg.inv(np.corrcoef(np.column_stack([x, y]), rowvar=False))
    k = x.shape[1]
    return np.array([-prec[j, k] / np.sqrt(prec[j, j] * prec[k, k]) for j in range(k)])


def test_pairwise_correlations_match_scipy(data: tuple[np.ndarray, np.ndarray]) -> None:
    x, y = data
    got = measures_for_output(x, y)
    for j in range(3):
        for name, fn in (("pearson", stats.pearsonr), ("spearman", stats.spearmanr), ("kendall", stats.kendalltau)):
            ref = fn(x[:, j], y)
            assert got[name][0][j] == pytest.approx(ref.statistic, abs=1e-12)
            assert got[name][1][j] == pytest.approx(ref.pvalue, rel=1e-9, abs=1e-300)


def test_src_and_rsrc_match_statsmodels_ols(data: tuple[np.ndarray, np.ndarray]) -> None:
    x, y = data
    got = measures_for_output(x, y)
    fit = sm.OLS(_zscore(y), sm.add_constant(_zscore(x))).fit()
    np.testing.assert_allclose(got["src"][0], fit.params[1:], atol=1e-10)
    np.testing.assert_allclose(got["src"][1], fit.pvalues[1:], rtol=1e-6, atol=1e-300)
    rx, ry = _ranks(x), stats.rankdata(y)
    rfit = sm.OLS(_zscore(ry), sm.add_constant(_zscore(rx))).fit()
    np.testing.assert_allclose(got["rsrc"][0], rfit.params[1:], atol=1e-10)


def test_pcc_and_prcc_match_precision_matrix_formula(data: tuple[np.ndarray, np.ndarray]) -> None:
    x, y = data
    got = measures_for_output(x, y)
    np.testing.assert_allclose(got["pcc"][0], _pcc_from_precision(x, y), atol=1e-10)
    np.testing.assert_allclose(got["prcc"][0], _pcc_from_precision(_ranks(x), stats.rankdata(y)), atol=1e-10)


def test_pcc_matches_statsmodels_residuals(data: tuple[np.ndarray, np.ndarray]) -> None:
    x, y = data
    r, p = partial_correlations(x, y)
    for j in range(3):
        others = sm.add_constant(np.delete(x, j, axis=1))
        rx = sm.OLS(x[:, j], others).fit().resid
        ry = sm.OLS(y, others).fit().resid
        assert r[j] == pytest.approx(np.corrcoef(rx, ry)[0, 1], abs=1e-10)
    # The partial-correlation t-test has n − 2 − (k − 1) degrees of freedom.
    dof = len(y) - 2 - 2
    t = r[2] * np.sqrt(dof / (1 - r[2] ** 2))
    assert p[2] == pytest.approx(2 * stats.t.sf(abs(t), dof), rel=1e-9)


def test_exact_linear_relation_gives_unit_partial_correlation() -> None:
    # y = 2a − b exactly: once the other parameter is accounted for, each one explains y completely.
    rng = np.random.default_rng(3)
    x = rng.uniform(size=(50, 3))
    y = 2.0 * x[:, 0] - x[:, 1]
    r, _ = partial_correlations(x, y)
    assert r[0] == pytest.approx(1.0, abs=1e-9)
    assert r[1] == pytest.approx(-1.0, abs=1e-9)
    assert np.isnan(r[2])  # a and b explain y exactly: the partial correlation of c is undefined
    # SRC of an exact linear model: β·σx/σy, computed by hand.
    src, _ = regression_coefficients(x, y)
    sx, sy = x.std(axis=0, ddof=1), y.std(ddof=1)
    np.testing.assert_allclose(src, [2.0 * sx[0] / sy, -1.0 * sx[1] / sy, 0.0], atol=1e-9)


def test_hand_computed_three_point_correlations() -> None:
    # x = (1, 2, 3), y = (1, 3, 2): r = 0.5 by hand (cov 0.5 / (1 · 1)), ρ = 0.5, τ = (2 − 1)/3.
    x = np.array([[1.0], [2.0], [3.0]])
    y = np.array([1.0, 3.0, 2.0])
    got = measures_for_output(x, y)
    assert got["pearson"][0][0] == pytest.approx(0.5)
    assert got["spearman"][0][0] == pytest.approx(0.5)
    assert got["kendall"][0][0] == pytest.approx(1.0 / 3.0)


def test_monotonic_nonlinear_relation_is_rank_perfect_not_linear() -> None:
    rng = np.random.default_rng(5)
    x = rng.uniform(size=(300, 2))
    y = np.exp(6.0 * x[:, 0])
    got = measures_for_output(x, y)
    for m in ("spearman", "kendall", "rsrc", "prcc"):
        assert got[m][0][0] == pytest.approx(1.0, abs=1e-9), m
    assert 0.5 < got["pearson"][0][0] < 0.95
    # The rank of y is the rank of x0 alone: with x0 controlled for, nothing is left to correlate (0/0).
    assert np.isnan(got["prcc"][0][1])


def test_null_relation_gives_small_measures() -> None:
    rng = np.random.default_rng(9)
    n = 1000
    x = rng.uniform(size=(n, 3))
    y = rng.normal(size=n)
    got = measures_for_output(x, y)
    bound = 4.0 / np.sqrt(n)  # four standard errors of a correlation under independence
    for m in MEASURES:
        assert np.all(np.abs(got[m][0]) < bound), m


def test_constant_output_gives_nan_and_non_finite_rows_are_dropped() -> None:
    rng = np.random.default_rng(1)
    x = rng.uniform(size=(40, 2))
    const = measures_for_output(x, np.ones(40))
    assert all(np.all(np.isnan(const[m][0])) for m in MEASURES)
    y = x[:, 0] + 0.01 * rng.normal(size=40)
    y_holed = y.copy()
    y_holed[[3, 17]] = np.nan
    holed = measures_for_output(x, y_holed)
    keep = np.isfinite(y_holed)
    clean = measures_for_output(x[keep], y[keep])
    for m in MEASURES:
        np.testing.assert_allclose(holed[m][0], clean[m][0])


def test_long_table_and_matrix_shapes() -> None:
    rng = np.random.default_rng(2)
    samples = pd.DataFrame(rng.uniform(size=(60, 3)), columns=["a", "b", "c"])
    outputs = pd.DataFrame({"y1": samples["a"] * 2, "y2": -samples["b"] + 0.1 * rng.normal(size=60)})
    table = compute_measures(samples, outputs, ["a", "b", "c"])
    assert len(table) == 2 * 3 * len(MEASURES)
    matrix = measure_matrix(table, "y2")
    assert list(matrix.columns) == list(MEASURES)
    assert matrix.loc["b", "pearson"] < -0.9
    assert matrix.loc["a", "pearson"] == pytest.approx(stats.pearsonr(samples["a"], outputs["y2"]).statistic)


def test_rank_measures_ignore_monotonic_transforms_and_all_flip_with_the_output() -> None:
    from hypothesis import given, settings
    from hypothesis import strategies as st

    @settings(max_examples=25, deadline=None, derandomize=True)
    @given(seed=st.integers(0, 2**32 - 1), n=st.integers(12, 80))
    def check(seed: int, n: int) -> None:
        rng = np.random.default_rng(seed)
        x = rng.uniform(size=(n, 3))
        y = x[:, 0] - 0.5 * x[:, 1] + 0.3 * rng.normal(size=n)
        base = measures_for_output(x, y)
        warped = measures_for_output(x, np.exp(3.0 * y) + 7.0)   # strictly increasing: same ranks
        flipped = measures_for_output(x, -y)
        for m in ("spearman", "kendall", "rsrc", "prcc"):
            np.testing.assert_allclose(warped[m][0], base[m][0], atol=1e-9)
        for m in MEASURES:
            np.testing.assert_allclose(flipped[m][0], -base[m][0], atol=1e-9)
            finite = base[m][0][np.isfinite(base[m][0])]
            if m in ("pearson", "spearman", "kendall", "pcc", "prcc"):
                assert np.all(np.abs(finite) <= 1.0 + 1e-12)

    check()
