"""The steering run's target phases are angles in degrees: a full turn (±360°) is the same target motion as none,
and half a turn apart (−180° and +180°) are the same too, while a quarter turn moves the target elsewhere."""

from __future__ import annotations

import pytest

from pcnl_rig.model import preset, reach_target


def _run(phase_deg: float = 0.0, phase_z_deg: float = 0.0) -> dict[str, float]:
    base = preset("thesis")
    p = base.model_copy(update={"target": base.target.model_copy(update={"phase_deg": phase_deg,
                                                                         "phase_z_deg": phase_z_deg})})
    return {k: float(v[0]) for k, v in reach_target(p).items()}


KEYS = ("arrival_time_s", "miss_distance_mm", "final_depth_mm")


@pytest.mark.parametrize(("a", "b"), [((360.0, 0.0), (0.0, 0.0)), ((0.0, -360.0), (0.0, 0.0)),
                                      ((-180.0, 180.0), (180.0, -180.0))])
def test_a_full_turn_of_either_phase_changes_nothing(a: tuple[float, float], b: tuple[float, float]) -> None:
    one, other = _run(*a), _run(*b)
    for key in KEYS:
        assert one[key] == pytest.approx(other[key], rel=1e-6, abs=1e-6, nan_ok=True), key


def test_a_quarter_turn_moves_the_target() -> None:
    base, turned = _run(), _run(phase_deg=90.0)
    assert (base["arrival_time_s"], base["miss_distance_mm"]) != pytest.approx(
        (turned["arrival_time_s"], turned["miss_distance_mm"]), rel=1e-3, nan_ok=True)
