"""The Sobol' design follows the study's seed like the Monte Carlo design: the same seed gives the same rows, another
seed other rows (SALib scrambles the sequence with it), so a study is reproduced from its file alone."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from sweep_helpers import synthetic_spec

from pcnl_rig.analysis.sensitivity.sampling import draw_sobol_samples


def test_the_sobol_design_follows_the_seed() -> None:
    def design(seed: int) -> pd.DataFrame:
        return draw_sobol_samples(synthetic_spec(seed=seed, sobol={"enabled": True, "base_samples": 32}))

    pd.testing.assert_frame_equal(design(7), design(7))
    other = design(8)
    assert not np.allclose(design(7)["a"], other["a"])
    assert not np.allclose(design(7)["c"], other["c"])


def test_first_and_total_order_indices_of_a_pure_interaction() -> None:
    # y = a·c with a ~ U(0, 1), c ~ U(−1, 1), b unused.  By hand: E[y|a] = 0, so S1(a) = 0; E[y|c] = c/2, so
    # S1(c) = Var(c/2) / Var(a·c) = (1/12) / (1/9) = 3/4; ST(a) = 1 − S1(c) = 1/4, ST(c) = 1 − S1(a) = 1; b: 0, 0.
    from pcnl_rig.analysis.sensitivity.sobol import sobol_indices

    spec = synthetic_spec(seed=3, sobol={"enabled": True, "base_samples": 4096})
    design = draw_sobol_samples(spec)
    outputs = pd.DataFrame({"y": design["a"] * design["c"]})
    table = sobol_indices(spec, outputs).set_index("parameter")
    expected = {"a": (0.0, 0.25), "b": (0.0, 0.0), "c": (0.75, 1.0)}
    for name, (s1, st) in expected.items():
        assert table.loc[name, "S1"] == pytest.approx(s1, abs=0.06), name
        assert table.loc[name, "ST"] == pytest.approx(st, abs=0.06), name
