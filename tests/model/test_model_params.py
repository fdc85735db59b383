"""Parameter sets: presets, TOML round trip, errors that name file/field/value, batches."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pcnl_rig.errors import ConfigError
from pcnl_rig.model import (
    PRESETS,
    ModelParams,
    batch_from_overrides,
    load_params,
    preset,
    save_params,
    stack_params,
    varying_paths,
)


@pytest.mark.parametrize("name", PRESETS)
def test_preset_round_trips_exactly_through_toml(name: str, tmp_path: Path) -> None:
    params = preset(name)
    path = tmp_path / f"{name}.toml"
    save_params(params, path)
    assert load_params(path) == params


def test_awkward_floats_round_trip(tmp_path: Path) -> None:
    base = preset("thesis")
    rng = np.random.default_rng(3)
    values = {p: float(getattr_path(base, p)) * (1 + rng.uniform(0.01, 0.1)) / 3.0 for p in
              ("tissue.layers.0.stiffness", "needle.alpha_s", "deflection.natural_length_m")}
    varied = batch_from_overrides(base, {k: np.array([v]) for k, v in values.items()}).params(0)
    path = tmp_path / "odd.toml"
    save_params(varied, path)
    back = load_params(path)
    assert back == varied
    assert back.tissue.layers[0].stiffness == values["tissue.layers.0.stiffness"]


def getattr_path(obj: object, path: str) -> object:
    for part in path.split("."):
        obj = obj[int(part)] if part.isdigit() else getattr(obj, part)  # type: ignore[index]
    return obj


def test_bad_value_names_file_field_value_and_range(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    save_params(preset("gel10"), path)
    text = path.read_text().replace("puncture_force_n = 1.5", "puncture_force_n = -2.0")
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_params(path)
    msg = str(info.value)
    assert str(path) in msg and "tissue.layers.0.puncture_force_n" in msg and "-2.0" in msg and "> 0" in msg


def test_unknown_key_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "typo.toml"
    path.write_text('name = "x"\n[needle]\nlenght_m = 0.2\n')
    with pytest.raises(ConfigError, match=r"needle\.lenght_m"):
        load_params(path)


def test_unknown_preset_lists_known() -> None:
    with pytest.raises(ConfigError, match="gel10"):
        preset("nope")


def test_inner_diameter_must_be_inside() -> None:
    with pytest.raises(ValueError, match="inner_diameter_m"):
        ModelParams.model_validate({"needle": {"outer_diameter_m": 1e-3, "inner_diameter_m": 2e-3}})


def test_batch_from_overrides_varies_only_named_fields() -> None:
    base = preset("thesis")
    stiff = np.array([5000.0, 6000.0, 7000.0])
    batch = batch_from_overrides(base, {"tissue.layers.0.stiffness": stiff})
    assert batch.size == 3
    assert batch.params(2).tissue.layers[0].stiffness == 7000.0
    assert batch.params(2).tissue.layers[1].stiffness == base.tissue.layers[1].stiffness
    assert np.array_equal(batch.layer("stiffness")[:, 0], stiff)


def test_unknown_path_lists_valid_ones() -> None:
    with pytest.raises(ConfigError) as info:
        batch_from_overrides(preset("thesis"), {"tissue.layers.0.stifness": np.ones(2)})
    assert "tissue.layers.0.stiffness" in str(info.value) and "stifness" in str(info.value)


def test_structural_path_is_refused_with_reason() -> None:
    with pytest.raises(ConfigError, match="structural"):
        batch_from_overrides(preset("thesis"), {"needle.n_segments": np.array([5.0, 10.0])})


def test_out_of_range_override_is_refused() -> None:
    with pytest.raises(ConfigError, match="batch item 1"):
        batch_from_overrides(preset("thesis"), {"deflection.force_angle_deg": np.array([10.0, 120.0])})


def test_mismatched_lengths_are_refused() -> None:
    with pytest.raises(ConfigError, match="lengths"):
        batch_from_overrides(preset("thesis"), {"deflection.force_angle_deg": np.ones(2),
                                                "deflection.natural_length_m": np.ones(3) * 0.05})


def test_stack_params_refuses_different_structure() -> None:
    a = preset("thesis")
    with pytest.raises(ConfigError):
        stack_params([a, preset("gel10")])


def test_varying_paths_include_contract_examples() -> None:
    paths = varying_paths(preset("thesis"))
    assert "tissue.layers.0.stiffness" in paths and "deflection.natural_length_m" in paths
    assert "grid.radius_m" in paths and "grid.enabled" in paths
