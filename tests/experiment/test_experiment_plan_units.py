"""Protocol → plan: every phase takes its numbers from the right section of the protocol, in the plan's units
(durations in s, speeds in mm/s, accelerations in mm/s², targets in m).  The protocol's values are all different,
so a value taken from the wrong section, or scaled by a wrong unit factor, is noticed."""

from __future__ import annotations

import pytest
from experiment_helpers import fast_protocol_dict

from pcnl_rig.config import RigConfig
from pcnl_rig.experiment.plan import Plan, build_plan, move_duration_s, tip_depth_mm
from pcnl_rig.experiment.protocol import Protocol, protocol_from_dict


def _plan() -> tuple[Protocol, Plan]:
    data = fast_protocol_dict()
    data["approach"].update(clearance_mm=15.0, standoff_mm=5.0, speed_mm_s=150.0, acceleration_mm_s2=1200.0,
                            settle_s=0.25)
    data["zeroing"]["samples"] = 40
    data["insertion"].update(speed_mm_s=40.0, acceleration_mm_s2=900.0, dwell_s=1.5)
    data["retraction"].update(speed_mm_s=120.0, acceleration_mm_s2=1100.0)
    data["series"].update(speeds_mm_s=[40.0], depths_mm=[12.0])
    protocol = protocol_from_dict(data, "<units protocol>")
    return protocol, build_plan(protocol, RigConfig())


def test_waits_last_what_the_protocol_says_in_seconds() -> None:
    _, plan = _plan()
    trial = plan.trials[0]
    assert trial.phase("settle").duration_s == pytest.approx(0.25)
    assert trial.phase("dwell").duration_s == pytest.approx(1.5)
    assert trial.phase("zero").duration_s == pytest.approx(0.4)  # 40 samples of the FT300's 100 Hz stream
    for name in ("settle", "zero", "dwell"):
        assert trial.phase(name).target is None  # waits do not move


#: (speed mm/s, acceleration mm/s²) of each move: the approach's, the series' speed with the insertion's
#: acceleration, the retraction's — as set in _plan().
MOVES = {"approach": (150.0, 1200.0), "insert": (40.0, 900.0), "retract": (120.0, 1100.0)}


@pytest.mark.parametrize("phase", sorted(MOVES))
def test_each_move_takes_speed_and_acceleration_from_its_own_section(phase: str) -> None:
    _, plan = _plan()
    p = plan.trials[0].phase(phase)
    assert (p.speed_mm_s, p.accel_mm_s2) == MOVES[phase]
    assert p.duration_s == pytest.approx(move_duration_s(p.distance_mm, p.speed_mm_s, p.accel_mm_s2))


def test_targets_are_in_metres_and_depths_in_millimetres() -> None:
    protocol, plan = _plan()
    trial = plan.trials[0]
    site = trial.site
    insert, approach, retract = trial.phase("insert"), trial.phase("approach"), trial.phase("retract")
    assert insert.target is not None and approach.target is not None and retract.target is not None
    assert tip_depth_mm(site, insert.target) == pytest.approx(12.0)
    assert insert.target.z == pytest.approx(site.surface[2] - 0.012)
    assert approach.target.z == pytest.approx(site.surface[2] + 0.005)  # the 5 mm stand-off
    assert insert.distance_mm == pytest.approx(5.0 + 12.0)
    top = max(s.surface[2] for s in protocol.sites)
    assert plan.travel_z_m == pytest.approx(top + 0.015)  # the 15 mm clearance
    assert retract.target.z == pytest.approx(plan.travel_z_m)
