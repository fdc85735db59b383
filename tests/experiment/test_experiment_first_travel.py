"""The first travel starts from wherever the arm is: planned (purely) from a pose and checked like every target."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from experiment_helpers import DEPTH_PROTOCOL, TEST_LIMITS
from support.mock_rig import MockRobot, gel_profile, mock_rig, needle_down

from pcnl_rig.config import RigConfig
from pcnl_rig.errors import RigTimeoutError
from pcnl_rig.experiment.plan import build_plan, move_duration_s, plan_from_pose, site_pose
from pcnl_rig.experiment.protocol import Protocol, load_protocol
from pcnl_rig.experiment.rig import Rig
from pcnl_rig.experiment.runner import Runner
from pcnl_rig.recording.loader import load_run
from pcnl_rig.records import Pose

DOWN = (math.pi, 0.0, 0.0)


def test_dry_run_plans_first_travel_from_above_first_site_and_runner_replans_from_pose() -> None:
    protocol = load_protocol(DEPTH_PROTOCOL)
    dry = build_plan(protocol, RigConfig(), predicted_peaks=[1.0, 2.0, 3.0])
    assert dry.trials[0].phases[0].name == "travel" and dry.trials[0].phases[0].distance_mm == 0.0
    # Where the last series (the velocity series' block) left the arm: 260 mm away at the travel height.
    here = Pose(0.30, 0.12, dry.travel_z_m, *DOWN)
    plan = plan_from_pose(dry, here, RigConfig())
    travel = plan.trials[0].phases[0]
    assert travel.name == "travel"
    above = site_pose(protocol.sites[0], (plan.travel_z_m - protocol.sites[0].surface[2]) * 1000.0)
    expected = 1000.0 * math.dist((here.x, here.y, here.z), (above.x, above.y, above.z))
    assert travel.distance_mm == pytest.approx(expected)
    assert travel.duration_s == pytest.approx(move_duration_s(expected, 80.0, 800.0))
    assert plan.start == here and plan.ok
    # Everything after the first travel is the dry run's plan, predictions included.
    assert plan.trials[0].phases[1:] == dry.trials[0].phases[1:] and plan.trials[1:] == dry.trials[1:]
    assert plan.duration_s == pytest.approx(dry.duration_s + travel.duration_s)


def test_start_below_travel_height_lifts_straight_up_first() -> None:
    protocol = load_protocol(DEPTH_PROTOCOL)
    low = Pose(0.50, 0.0, 0.11, *DOWN)  # beside the gel, 10 mm above its surface height
    plan = build_plan(protocol, RigConfig(), start=low)
    lift, travel = plan.trials[0].phases[:2]
    assert (lift.name, travel.name) == ("lift", "travel")
    assert lift.target is not None and (lift.target.x, lift.target.y) == (low.x, low.y)
    assert lift.target.z == pytest.approx(plan.travel_z_m)
    assert lift.distance_mm == pytest.approx(1000.0 * (plan.travel_z_m - low.z))
    assert travel.target is not None and travel.target.z == pytest.approx(plan.travel_z_m)  # level, clear of the gel
    assert plan.trials[1].phases[0].name == "travel"  # only the first trial starts anywhere


def test_first_travel_from_outside_the_workspace_is_refused_by_the_checks() -> None:
    protocol = load_protocol(DEPTH_PROTOCOL)
    dry = build_plan(protocol, RigConfig())
    # Far to the side and low: the lift's target (straight up from there) lies outside the workspace's y range.
    plan = plan_from_pose(dry, Pose(0.40, 0.35, 0.05, *DOWN), RigConfig())
    failed = plan.failed_checks()
    assert not plan.ok
    assert {(c.trial, c.phase) for c in failed} == {(1, "lift")}
    assert "workspace" in failed[0].limit


@pytest.fixture
def mock() -> Iterator[tuple[Rig, MockRobot]]:
    r, robot, sensor = mock_rig(RigConfig(limits=TEST_LIMITS), needle_down(0.40, -0.12, 0.13),
                                gel_profile(0.10, stiffness_n_per_mm=0.1))
    yield r, robot
    sensor.close()
    robot.close()


def test_second_series_on_the_same_rig_starts_from_where_the_first_left_the_arm(
        mock: tuple[Rig, MockRobot], tmp_path: Path, make_protocol: Callable[..., Protocol]) -> None:
    r, _ = mock
    first = make_protocol()
    second = make_protocol(lambda d: d["sites"].reverse())  # starts at V4, 80 mm from V3 where the first ends
    for n, protocol in enumerate((first, second)):
        plan = build_plan(protocol, r.config)  # what a dry run plans: the first travel from above its first site
        result = Runner(r, plan, tmp_path / f"s{n}", {"operator": "t", "protocol_bytes": b"#"}).run()
        assert result.status == "success", result.reason
    travel = load_run(tmp_path / "s1" / "series.mcap")["/experiment/events"]
    row = travel[travel["name"] == "first_travel"].iloc[0]
    assert row["fields.start.1"] == pytest.approx(first.sites[2].surface[1], abs=1e-3)  # where series 1 ended
    assert row["fields.phases"][0]["distance_mm"] == pytest.approx(80.0, abs=1.0)


def test_a_move_slower_than_planned_names_its_trial_and_says_what_to_check(
        mock: tuple[Rig, MockRobot], tmp_path: Path, make_protocol: Callable[..., Protocol]) -> None:
    r, robot = mock
    original = robot.start_move
    # The arm runs at 2 % of the commanded speed, as with the teach pendant's speed slider turned down.
    robot.start_move = lambda pose, speed, accel: original(pose, speed * 0.02, accel)  # type: ignore[method-assign]
    runner = Runner(r, build_plan(make_protocol(), r.config), tmp_path / "s", {"operator": "t", "protocol_bytes": b"#"})
    with pytest.raises(RigTimeoutError) as info:
        runner.run()
    message = str(info.value)
    assert "trial 001 V1" in message and "travel" in message and "speed slider" in message
    assert "planned 0.0 s" not in message
    assert robot.motion_done()  # the runner stopped the arm on its way out
