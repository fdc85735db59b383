"""The rank-based measures (Spearman, Kendall, RSRC, PRCC) depend only on the order of the values: a strictly
increasing transformation of a parameter or of the output leaves them exactly as they were, while the value-based
ones (Pearson, SRC, PCC) change.  A rank measure fed raw values somewhere would break the first rule."""

from __future__ import annotations

import numpy as np
import pytest

from pcnl_rig.analysis.sensitivity.measures import measures_for_output

RANKED = ("spearman", "kendall", "rsrc", "prcc")


def _inputs() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(2026)
    x = rng.uniform(0.0, 1.0, size=(200, 3))
    y = np.exp(4.0 * x[:, 0]) - 2.0 * x[:, 1] + 0.3 * rng.normal(size=200)
    return x, y


def test_rank_measures_ignore_monotone_transformations_of_parameters_and_output() -> None:
    x, y = _inputs()
    base = measures_for_output(x, y)
    warped = x.copy()
    warped[:, 0] = np.exp(6.0 * x[:, 0])   # strictly increasing, far from linear
    warped[:, 1] = x[:, 1] ** 3
    for xs, ys in ((warped, y), (x, np.cbrt(y) * 7.0 + 1.0), (warped, np.exp(y / 20.0))):
        other = measures_for_output(xs, ys)
        for m in RANKED:
            assert other[m][0] == pytest.approx(base[m][0], rel=1e-9, abs=1e-12), m
    value_based = measures_for_output(warped, y)
    assert value_based["pearson"][0][0] != pytest.approx(base["pearson"][0][0], rel=1e-3)
