"""Seeded designs: deterministic given the seed, independent of chunking, correct distributions and grids."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from sweep_helpers import synthetic_spec

from pcnl_rig.analysis.sensitivity.execute import chunk_bounds, execute
from pcnl_rig.analysis.sensitivity.sampling import design_size, draw_samples, draw_sobol_samples
from pcnl_rig.analysis.sensitivity.scenarios import field_overrides, synthetic
from pcnl_rig.analysis.sensitivity.study import run_study
from pcnl_rig.errors import ConfigError, RigError


def test_same_seed_same_samples_other_seed_other_samples() -> None:
    a = draw_samples(synthetic_spec(seed=42))
    b = draw_samples(synthetic_spec(seed=42))
    c = draw_samples(synthetic_spec(seed=43))
    pd.testing.assert_frame_equal(a, b)
    assert not np.allclose(a["a"], c["a"])


def test_uniform_draws_stay_in_range_and_cover_it() -> None:
    design = draw_samples(synthetic_spec(samples=2000))
    assert design["c"].between(-1.0, 1.0).all()
    assert design["c"].min() < -0.95 and design["c"].max() > 0.95
    assert design["b"].mean() == pytest.approx(0.5, abs=0.03)
    assert design["b"].std() == pytest.approx(0.2, abs=0.02)


def test_adding_a_parameter_leaves_the_others_samples_unchanged() -> None:
    base = synthetic_spec()
    fewer = synthetic_spec(parameters=[p.model_dump() for p in base.parameters if p.path != "synthetic.b"],
                           findings=[f.model_dump() for f in base.findings if f.parameter != "b"])
    full, part = draw_samples(base), draw_samples(fewer)
    np.testing.assert_array_equal(full["a"], part["a"])
    np.testing.assert_array_equal(full["c"], part["c"])


def test_normal_truncation_clips() -> None:
    spec = synthetic_spec(parameters=[{"path": "synthetic.a", "distribution": "normal", "mean": 0.0, "std": 1.0,
                                       "low": -0.5, "high": 0.5}], findings=[], samples=500)
    a = draw_samples(spec)["a"]
    assert a.min() == -0.5 and a.max() == 0.5


def test_grid_is_a_full_factorial_with_random_columns_per_row() -> None:
    spec = synthetic_spec(parameters=[{"path": "synthetic.a", "distribution": "grid", "values": [0.0, 1.0, 2.0]},
                                      {"path": "synthetic.b", "distribution": "grid", "low": 0, "high": 1, "count": 4},
                                      {"path": "synthetic.c", "distribution": "uniform", "low": 0, "high": 1}],
                          findings=[])
    design = draw_samples(spec)
    assert design_size(spec) == 12 == len(design)
    assert sorted(set(zip(design["a"], design["b"], strict=True))) == [
        (a, b) for a in (0.0, 1.0, 2.0) for b in (0.0, 1 / 3, 2 / 3, 1.0)]
    assert design["c"].nunique() == 12


def test_sobol_design_has_n_times_d_plus_2_rows_within_bounds() -> None:
    spec = synthetic_spec(sobol={"enabled": True, "base_samples": 64})
    design = draw_sobol_samples(spec)
    assert len(design) == 64 * (3 + 2)
    assert design["a"].between(0, 1).all() and design["c"].between(-1, 1).all()
    pd.testing.assert_frame_equal(design, draw_sobol_samples(spec))


def test_chunk_bounds_cover_every_row_once() -> None:
    for n, size in ((10, 3), (9, 3), (1, 5), (200, 200), (201, 50)):
        bounds = chunk_bounds(n, size)
        rows = [i for start, stop in bounds for i in range(start, stop)]
        assert rows == list(range(n))
        assert all(stop - start <= size for start, stop in bounds)


def test_results_do_not_depend_on_chunk_size() -> None:
    spec = synthetic_spec(samples=101)
    design = draw_samples(spec)
    seen: list[tuple[int, int]] = []
    one = execute(spec, design, None, chunk_size=7, on_progress=lambda d, t: seen.append((d, t)))
    other = execute(spec, design, None, chunk_size=1000)
    pd.testing.assert_frame_equal(one, other)
    assert seen[-1] == (101, 101) and len(seen) == 15
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)


def test_study_outputs_are_the_scenario_applied_to_the_samples() -> None:
    result = run_study(synthetic_spec(samples=50))
    expected = synthetic({f"synthetic.{k}": result.samples[k].to_numpy() for k in "abc"})
    np.testing.assert_allclose(result.outputs["linear"], expected["linear"])
    np.testing.assert_allclose(result.outputs["null"], expected["null"])
    verdicts = [c.verdict for c in result.checks]
    assert verdicts[:2] == ["agrees", "agrees"]
    # b does not enter the monotonic output at all: the "b lowers it" finding must not be confirmed.
    assert verdicts[2] != "agrees"


def test_unknown_output_and_unknown_path_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="not produced by the scenario; it produces: linear, monotonic, null"):
        run_study(synthetic_spec(outputs=["linear", "force"], findings=[]))
    with pytest.raises(ConfigError, match="unknown parameter path"):
        run_study(synthetic_spec(parameters=[{"path": "synthetic.z", "distribution": "uniform", "low": 0,
                                              "high": 1}], findings=[]))


def test_scaling_needs_model_fields() -> None:
    spec = synthetic_spec(parameters=[{"path": "synthetic.a", "distribution": "uniform", "low": 0, "high": 1,
                                       "nominal": 0.5}], findings=[])
    with pytest.raises(ConfigError, match="cannot scale"):
        field_overrides(spec.parameters, None, {"a": np.ones(3)})


def test_a_failing_chunk_names_its_rows() -> None:
    spec = synthetic_spec(scenario={"kind": "callable", "function": "sweep_helpers:no_such_function"}, findings=[])
    with pytest.raises(ConfigError, match="cannot import"):
        run_study(spec, base="no model needed")
    spec = synthetic_spec(scenario={"kind": "callable", "function": "math:sqrt"}, findings=[], chunk_size=40)
    with pytest.raises(RigError, match=r"chunk 0 \(samples 0–39\) failed"):
        run_study(spec, base="no model needed")
