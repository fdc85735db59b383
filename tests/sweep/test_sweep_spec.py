"""The sweep TOML schema: what it accepts, and errors that name the file, the field, the value and the range."""

from __future__ import annotations

from pathlib import Path

import pytest
from sweep_helpers import synthetic_spec, write_synthetic

from pcnl_rig.analysis.sensitivity.spec import FixedParam, GridParam, UniformParam, load_spec
from pcnl_rig.errors import ConfigError


def test_loads_the_synthetic_spec(tmp_path: Path) -> None:
    spec = load_spec(write_synthetic(tmp_path, samples=77, seed=9))
    assert spec.samples == 77 and spec.seed == 9
    assert [p.path for p in spec.parameters] == ["synthetic.a", "synthetic.b", "synthetic.c"]
    assert isinstance(spec.parameters[0], UniformParam)
    assert spec.outputs == ("linear", "monotonic", "null")
    assert len(spec.findings) == 3


def _bad(tmp_path: Path, text: str) -> str:
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_spec(path)
    return str(info.value)


BASE = """
name = "bad"
outputs = ["linear"]
[scenario]
kind = "synthetic"
"""


def test_error_names_file_field_value_and_range(tmp_path: Path) -> None:
    msg = _bad(tmp_path, 'name = "x"\nsamples = 2\noutputs = ["linear"]\n[scenario]\nkind = "synthetic"\n'
                         '[[parameters]]\npath = "synthetic.a"\ndistribution = "uniform"\nlow = 0\nhigh = 1\n')
    assert "bad.toml" in msg and "samples" in msg and "2" in msg and "≥ 3" in msg


def test_unknown_key_and_unknown_distribution_are_refused(tmp_path: Path) -> None:
    msg = _bad(tmp_path, BASE + '[[parameters]]\npath = "synthetic.a"\ndistribution = "uniform"\nlow = 0\n'
                                'high = 1\nhihg = 3\n')
    assert "hihg" in msg and "unknown key" in msg
    msg = _bad(tmp_path, BASE + '[[parameters]]\npath = "synthetic.a"\ndistribution = "lognormal"\n')
    assert "lognormal" in msg and "uniform" in msg


def test_reversed_range_is_refused(tmp_path: Path) -> None:
    msg = _bad(tmp_path, BASE + '[[parameters]]\npath = "synthetic.a"\ndistribution = "uniform"\nlow = 2\nhigh = 1\n')
    assert "must be greater than low" in msg and "parameters.0" in msg


def test_sobol_base_samples_must_be_a_power_of_two(tmp_path: Path) -> None:
    msg = _bad(tmp_path, BASE + '[sobol]\nenabled = true\nbase_samples = 200\n[[parameters]]\npath = "synthetic.a"\n'
                                'distribution = "uniform"\nlow = 0\nhigh = 1\n')
    assert "power of two" in msg and "128" in msg and "256" in msg


def test_findings_must_name_known_parameters_and_outputs() -> None:
    with pytest.raises(ConfigError, match="names parameter 'zeta'"):
        synthetic_spec(findings=[{"text": "t", "kind": "negligible", "parameter": "zeta"}])
    with pytest.raises(ConfigError, match="unknown output"):
        synthetic_spec(findings=[{"text": "t", "kind": "negligible", "parameter": "a", "outputs": ["nope"]}])


def test_duplicate_names_and_all_fixed_are_refused() -> None:
    with pytest.raises(ConfigError, match="unique"):
        synthetic_spec(parameters=[{"path": "synthetic.a", "distribution": "uniform", "low": 0, "high": 1},
                                   {"path": "other.a", "distribution": "fixed", "value": 1}])
    with pytest.raises(ConfigError, match="must vary"):
        synthetic_spec(parameters=[{"path": "synthetic.a", "distribution": "fixed", "value": 1}], findings=[])


def test_paths_need_a_name_and_exclude_path() -> None:
    with pytest.raises(ConfigError, match="needs a 'name'"):
        synthetic_spec(parameters=[{"paths": ["x.0.k", "x.1.k"], "distribution": "uniform", "low": 0, "high": 1}],
                       findings=[])
    with pytest.raises(ConfigError, match="exactly one of"):
        synthetic_spec(parameters=[{"path": "a", "paths": ["b"], "name": "n", "distribution": "uniform", "low": 0,
                                    "high": 1}], findings=[])


def test_grid_forms() -> None:
    spec = synthetic_spec(parameters=[{"path": "synthetic.a", "distribution": "grid", "low": 0, "high": 1,
                                       "count": 5},
                                      {"path": "synthetic.b", "distribution": "grid", "values": [1, 2]},
                                      {"path": "synthetic.c", "distribution": "fixed", "value": 0.5}], findings=[])
    grid = spec.parameters[0]
    assert isinstance(grid, GridParam) and grid.points() == (0.0, 0.25, 0.5, 0.75, 1.0)
    assert isinstance(spec.parameters[2], FixedParam) and spec.is_grid
    with pytest.raises(ConfigError, match="either 'values'"):
        synthetic_spec(parameters=[{"path": "synthetic.a", "distribution": "grid", "low": 0, "high": 1}])


def test_overrides_are_validated() -> None:
    spec = synthetic_spec()
    assert spec.with_overrides(samples=1000, seed=3).samples == 1000
    with pytest.raises(ConfigError, match="samples"):
        spec.with_overrides(samples=1)


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="file not found"):
        load_spec(tmp_path / "nope.toml")


def test_dummy_parameters_set_nothing_but_are_analysed() -> None:
    from pcnl_rig.analysis.sensitivity.scenarios import field_overrides
    from pcnl_rig.analysis.sensitivity.study import run_study

    params = [{"path": "synthetic.a", "distribution": "uniform", "low": 0, "high": 1},
              {"name": "ghost", "dummy": True, "distribution": "uniform", "low": 0, "high": 1}]
    spec = synthetic_spec(parameters=params, findings=[{"text": "ghost does nothing", "kind": "negligible",
                                                        "parameter": "ghost", "outputs": ["linear"]}])
    import numpy as np

    assert set(field_overrides(spec.parameters, None, {"a": np.ones(2), "ghost": np.ones(2)})) == {"synthetic.a"}
    result = run_study(spec)
    assert "ghost" in result.samples and result.checks[0].verdict == "agrees"
    with pytest.raises(ConfigError, match="dummy parameter has a 'name' and no 'path'"):
        synthetic_spec(parameters=[{"name": "g", "path": "synthetic.a", "dummy": True, "distribution": "fixed",
                                    "value": 1}], findings=[])
