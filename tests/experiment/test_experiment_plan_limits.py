"""Protocol + rig → plan: the travel height clears the highest surface, and the pre-flight depth check uses the tighter
of the protocol's and the rig's limit, accepting a depth exactly at it ("≤ limit") and refusing one just past it."""

from __future__ import annotations

from typing import Any

import pytest
from experiment_helpers import fast_protocol_dict

from pcnl_rig.config import LimitsConfig, RigConfig
from pcnl_rig.errors import ConfigError
from pcnl_rig.experiment.plan import Plan, build_plan
from pcnl_rig.experiment.protocol import protocol_from_dict


def _plan(depth_mm: float, protocol_max_mm: float, rig_max_mm: float, **changes: Any) -> Plan:
    data = fast_protocol_dict()
    data["series"].update(depths_mm=[depth_mm])
    data["limits"]["max_depth_mm"] = protocol_max_mm
    for section, values in changes.items():
        data[section] = values
    protocol = protocol_from_dict(data, "<limits protocol>")
    return build_plan(protocol, RigConfig(limits=LimitsConfig(max_depth_mm=rig_max_mm)))


def _depth_failures(plan: Plan) -> list[str]:
    return [f"{c.phase}: {c.limit}" for c in plan.failed_checks() if c.what == "end depth (mm)"]


@pytest.mark.parametrize(("protocol_max", "rig_max"), [(20.0, 150.0), (150.0, 20.0), (20.0, 20.0)])
def test_a_depth_exactly_at_the_effective_limit_is_allowed(protocol_max: float, rig_max: float) -> None:
    plan = _plan(20.0, protocol_max, rig_max)
    assert _depth_failures(plan) == []
    assert plan.ok


@pytest.mark.parametrize(("protocol_max", "rig_max"), [(19.5, 150.0), (150.0, 19.5)])
def test_a_depth_past_either_limit_is_refused_before_motion(protocol_max: float, rig_max: float) -> None:
    plan = _plan(20.0, protocol_max, rig_max)
    assert not plan.ok
    assert _depth_failures(plan) == ["insert: ≤ 19.5 mm"]  # the one phase whose target is at full depth


def test_the_travel_height_clears_the_highest_surface() -> None:
    data = fast_protocol_dict()
    sites = data["sites"]
    sites[0]["surface"] = [0.40, -0.12, 0.08]   # a lower block first,
    sites[1]["surface"] = [0.40, -0.04, 0.13]   # a taller one next
    data["series"].update(depths_mm=[10.0, 15.0])
    plan = build_plan(protocol_from_dict(data, "<two heights>"), RigConfig())
    assert plan.travel_z_m == pytest.approx(0.13 + 0.015)  # the taller surface + the 15 mm clearance
    low, high = plan.trials
    for trial in plan.trials:
        for name in ("travel", "retract"):
            target = trial.phase(name).target
            assert target is not None and target.z == pytest.approx(plan.travel_z_m)
    # Above the lower block the approach comes down 50 + 15 − 5 mm to its stand-off, above the taller 15 − 5 mm.
    assert low.phase("approach").distance_mm == pytest.approx(50.0 + 15.0 - 5.0)
    assert high.phase("approach").distance_mm == pytest.approx(15.0 - 5.0)


def test_the_clearance_range_holds_at_its_edges() -> None:
    for ok in (5.0, 500.0):
        data = fast_protocol_dict()
        data["approach"]["clearance_mm"] = ok
        assert protocol_from_dict(data, "<edge>").approach.clearance_mm == ok
    for bad in (0.0, 4.9, 500.5):
        data = fast_protocol_dict()
        data["approach"]["clearance_mm"] = bad
        with pytest.raises(ConfigError, match=r"<edge>.*approach\.clearance_mm.*5"):
            protocol_from_dict(data, "<edge>")


@pytest.mark.parametrize(("order", "expected"), [
    ("speed_first", [(10.0, 5.0), (10.0, 8.0), (20.0, 5.0), (20.0, 8.0)]),
    ("depth_first", [(10.0, 5.0), (20.0, 5.0), (10.0, 8.0), (20.0, 8.0)]),
])
def test_trials_follow_the_series_order_one_fresh_site_each(order: str, expected: list[tuple[float, float]]) -> None:
    data = fast_protocol_dict()
    data["series"].update(speeds_mm_s=[10.0, 20.0], depths_mm=[5.0, 8.0], order=order)
    protocol = protocol_from_dict(data, "<order>")
    plan = build_plan(protocol, RigConfig())
    assert [(t.speed_mm_s, t.depth_mm) for t in plan.trials] == expected
    assert [t.site.name for t in plan.trials] == [s.name for s in protocol.sites[:4]]  # sites in file order
    for t in plan.trials:
        assert t.phase("insert").speed_mm_s == t.speed_mm_s
