"""The Sobol' design follows the study's seed like the Monte Carlo design: the same seed gives the same rows, another
seed other rows (SALib scrambles the sequence with it), so a study is reproduced from its file alone."""

from __future__ import annotations

import numpy as np
import pandas as pd
from sweep_helpers import synthetic_spec

from pcnl_rig.analysis.sensitivity.sampling import draw_sobol_samples


def test_the_sobol_design_follows_the_seed() -> None:
    def design(seed: int) -> pd.DataFrame:
        return draw_sobol_samples(synthetic_spec(seed=seed, sobol={"enabled": True, "base_samples": 32}))

    pd.testing.assert_frame_equal(design(7), design(7))
    other = design(8)
    assert not np.allclose(design(7)["a"], other["a"])
    assert not np.allclose(design(7)["c"], other["c"])
