"""The safety monitor's rules and the headline figures, in isolation (no devices)."""

from __future__ import annotations

import dataclasses
import math
import threading

import numpy as np
import pytest

from pcnl_rig.config import Workspace
from pcnl_rig.experiment.after_trip import decide_retraction
from pcnl_rig.experiment.metrics import insertion_metrics
from pcnl_rig.experiment.protocol import AfterTripSpec
from pcnl_rig.experiment.safety import SafetyLimits, SafetyMonitor, Trip
from pcnl_rig.records import Pose, RobotState
from pcnl_rig.timebase import monotonic_ns

LIMITS = SafetyLimits(max_force_n=10.0, max_depth_mm=50.0, force_stale_s=0.2, robot_stale_s=0.2,
                      workspace=Workspace(x=(0.0, 1.0), y=(-1.0, 1.0), z=(-0.5, 1.0)))


def _state(z: float, safety_mode: int = 1, runtime_state: int = 2, x: float = 0.4) -> RobotState:
    return RobotState(monotonic_ns(), 0.0, Pose(x, 0.0, z, math.pi, 0.0, 0.0), safety_mode=safety_mode,
                      runtime_state=runtime_state)


class _Arm:
    def __init__(self) -> None:
        self.stops = 0

    def stop(self) -> int:
        self.stops += 1
        return monotonic_ns()


def _monitor(arm: _Arm, trips: list[Trip], limits: SafetyLimits = LIMITS) -> SafetyMonitor:
    return SafetyMonitor(limits, arm.stop, lambda s: (0.10 - s.tcp_pose.z) * 1000.0, on_trip=trips.append)


def test_force_trip_once_per_arming_and_rearm() -> None:
    arm, trips = _Arm(), []
    with _monitor(arm, trips) as m:
        m.arm()
        m.on_robot_state(_state(0.09))
        m.on_force(9.9, monotonic_ns())
        assert not m.tripped.is_set()
        m.on_force(-10.5, monotonic_ns())  # either sign: a pull beyond the limit trips too
        m.on_force(20.0, monotonic_ns())
        assert arm.stops == 1 and len(trips) == 1
        trip = trips[0]
        assert trip.monitor == "force" and trip.value == -10.5 and trip.limit == 10.0
        assert trip.depth_at_trip_mm == pytest.approx(10.0)
        assert trip.t_stop_ns >= trip.t_sample_ns
        m.on_robot_state(_state(0.0895))  # the arm coasts 0.5 mm further
        assert m.trip is not None and m.trip.overshoot_mm == pytest.approx(0.5)
        m.arm()
        assert m.trip is None and not m.tripped.is_set()
        m.on_force(11.0, monotonic_ns())
        assert arm.stops == 2


def test_a_trip_records_how_old_its_depth_was() -> None:
    # A host that fell behind its stream knows the depth late: the trip says by how much (on the host clock).
    arm, trips = _Arm(), []
    with _monitor(arm, trips) as m:
        m.arm()
        sampled = monotonic_ns()
        m.on_robot_state(dataclasses.replace(_state(0.09), t_mono_ns=sampled))
        m.on_force(12.0, sampled + 40_000_000)  # the force sample that trips, 40 ms after that robot state
    assert trips[0].depth_at_trip_mm == pytest.approx(10.0)
    assert trips[0].state_age_ms == pytest.approx(40.0)
    assert trips[0].as_fields()["state_age_ms"] == pytest.approx(40.0)  # recorded with the trip


def test_a_trip_right_after_arming_counts_its_depths_age_from_the_state() -> None:
    # Arming restarts the streams' staleness clocks (a grace for the next trial), but not the age of the depth the
    # rig knows: a state sampled 100 ms before the arming is 100 ms old at a trip that follows it at once.
    arm, trips = _Arm(), []
    with _monitor(arm, trips) as m:
        sampled = monotonic_ns() - 100_000_000
        m.on_robot_state(dataclasses.replace(_state(0.09), t_mono_ns=sampled))
        m.arm()
        m.on_force(12.0, monotonic_ns())
    assert trips[0].monitor == "force" and trips[0].depth_at_trip_mm == pytest.approx(10.0)
    assert trips[0].state_age_ms >= 100.0, trips[0]


@pytest.mark.parametrize(("state", "monitor"), [
    (_state(0.04), "depth"),
    (_state(0.09, safety_mode=3), "protective_stop"),
    (_state(0.09, safety_mode=7), "emergency_stop"),
    (_state(0.09, runtime_state=1), "program_stopped"),
    (_state(0.09, x=1.5), "workspace"),
])
def test_robot_state_monitors(state: RobotState, monitor: str) -> None:
    arm, trips = _Arm(), []
    with _monitor(arm, trips) as m:
        m.arm()
        m.on_robot_state(state)
        assert [t.monitor for t in trips] == [monitor]
        assert arm.stops == 1
        # Only a depth trip leaves the arm free to pull the needle out (the protocol's default rule in insert).
        assert decide_retraction(AfterTripSpec(), trips[0], "insert").retract == (monitor == "depth")


def test_tripped_is_set_only_after_the_trip_is_recorded_and_listeners_ran() -> None:
    """A waiter on ``tripped`` must find the trip and its listeners' work done (the watchdog test flaked on this)."""
    arm = _Arm()
    entered, release = threading.Event(), threading.Event()
    seen: list[Trip] = []
    state: dict[str, object] = {}

    def slow_listener(trip: Trip) -> None:
        entered.set()
        # While a listener is still running, nobody may have been told "tripped" yet.
        state["tripped_while_listening"] = m.tripped.is_set()
        release.wait(10.0)
        seen.append(trip)

    m = SafetyMonitor(LIMITS, arm.stop, lambda s: 0.0, on_trip=slow_listener)
    with m:
        m.arm()
        firing = threading.Thread(target=m.on_force, args=(50.0, monotonic_ns()), daemon=True)
        firing.start()
        assert entered.wait(10.0)
        assert not m.tripped.is_set()  # the listener is blocked: the announcement must wait for it
        release.set()
        assert m.tripped.wait(10.0)
        # The moment "tripped" is visible, the trip is recorded and every listener has finished.
        assert seen and m.trip is not None and seen[0].monitor == "force"
        firing.join(10.0)
    assert state["tripped_while_listening"] is False
    assert arm.stops == 1


def test_a_trip_still_being_handled_is_waited_for_not_missed() -> None:
    # The stop is written before the listeners run, so a waiter can see the arm at rest while "tripped" is not yet
    # set: asking for the trip then must wait for the handling, not answer "no trip".
    arm = _Arm()
    entered, release = threading.Event(), threading.Event()
    seen: list[Trip] = []

    def slow_listener(trip: Trip) -> None:
        entered.set()
        release.wait(30.0)
        seen.append(trip)

    m = SafetyMonitor(LIMITS, arm.stop, lambda s: 0.0, on_trip=slow_listener)
    with m:
        m.arm()
        assert m.settled_trip() is None  # nothing fired
        firing = threading.Thread(target=m.on_force, args=(50.0, monotonic_ns()), daemon=True)
        firing.start()
        assert entered.wait(10.0) and arm.stops == 1 and not m.tripped.is_set()
        threading.Timer(0.3, release.set).start()  # the listener's hold (the fault's length)
        trip = m.settled_trip(timeout_s=30.0)
        assert trip is not None and trip.monitor == "force"
        assert seen and m.tripped.is_set()  # returned once the handling was done
        firing.join(10.0)


def test_tripped_is_set_even_when_a_listener_raises() -> None:
    arm = _Arm()

    def broken(trip: Trip) -> None:
        raise RuntimeError("listener bug")

    with SafetyMonitor(LIMITS, arm.stop, lambda s: 0.0, on_trip=broken) as m:
        m.arm()
        with pytest.raises(RuntimeError, match="listener bug"):
            m.on_force(50.0, monotonic_ns())
        assert m.tripped.is_set() and m.trip is not None and arm.stops == 1


def test_disarmed_monitor_never_stops() -> None:
    arm, trips = _Arm(), []
    with _monitor(arm, trips) as m:
        m.on_force(100.0, monotonic_ns())
        m.on_robot_state(_state(0.0, safety_mode=3))
        assert arm.stops == 0 and not trips


def test_stale_streams_trip_from_the_watchdog() -> None:
    arm, trips = _Arm(), []
    # Only the force stream may go stale here: a busy machine can hold the feeding thread back too.
    with _monitor(arm, trips, dataclasses.replace(LIMITS, robot_stale_s=60.0)) as m:
        m.arm()
        # Keep the robot stream fresh from a thread, send no force: stale_force must trip.
        stop = threading.Event()

        def feed() -> None:
            while not stop.wait(0.008):
                m.on_robot_state(_state(0.09))

        t = threading.Thread(target=feed, daemon=True)
        t.start()
        try:
            assert m.tripped.wait(5.0)
        finally:
            stop.set()
            t.join()
        assert trips[0].monitor == "stale_force"
        assert trips[0].value >= LIMITS.force_stale_s


def test_stop_failure_is_recorded_not_lost() -> None:
    trips: list[Trip] = []

    def broken_stop() -> int:
        raise ConnectionError("socket gone")

    with SafetyMonitor(LIMITS, broken_stop, lambda s: 0.0, on_trip=trips.append) as m:
        m.arm()
        m.on_force(50.0, monotonic_ns())
    assert "socket gone" in trips[0].stop_error
    assert not decide_retraction(AfterTripSpec(), trips[0], "insert").retract


def test_metrics_puncture_peak_steady() -> None:
    depth = np.linspace(-5.0, 60.0, 651)
    force = np.where(depth < 0, 0.0, np.where(depth < 4.0, depth * 0.5, 0.5 + 0.02 * depth))
    m = insertion_metrics(depth, force, 60.0)
    assert m.puncture_depth_mm == pytest.approx(4.0, abs=0.3)
    assert m.peak_force_n == pytest.approx(2.0, abs=0.2)  # the puncture peak (smoothed), above 1.7 N at full depth
    assert m.peak_depth_mm == pytest.approx(4.0, abs=0.3)
    expected = np.mean(0.5 + 0.02 * depth[(depth >= m.puncture_depth_mm + 5) & (depth <= 55.0)])
    assert m.steady_mean_force_n == pytest.approx(expected, rel=1e-6)
    assert m.max_depth_mm == pytest.approx(60.0)


def test_the_deepest_depth_is_the_arms_when_its_last_force_samples_are_missing() -> None:
    # The robot stream sees every position; the force samples of a stroke's last millimetres can be missing (the
    # sensor's reader held off), and the deepest of them is then not how deep the needle went.
    depth = np.linspace(-5.0, 11.6, 200)
    force = np.clip(depth, 0.0, None) * 0.1
    assert insertion_metrics(depth, force, 15.0, deepest_state_mm=15.0).max_depth_mm == pytest.approx(15.0)
    assert insertion_metrics(depth, force, 15.0).max_depth_mm == pytest.approx(11.6)  # no states: the samples'
    assert insertion_metrics(depth, force, 15.0, -math.inf).max_depth_mm == pytest.approx(11.6)  # none collected


def test_metrics_of_no_samples_are_nan() -> None:
    m = insertion_metrics(np.array([]), np.array([]), 50.0)
    assert math.isnan(m.peak_force_n) and m.samples == 0


#: A box whose three ranges do not overlap, so a coordinate checked against another axis's range is always noticed.
BOX = Workspace(x=(0.30, 0.50), y=(-0.10, 0.10), z=(0.60, 0.90))


@pytest.mark.parametrize(("pose", "inside"), [
    ((0.40, 0.00, 0.75), True),
    ((0.29, 0.00, 0.75), False), ((0.51, 0.00, 0.75), False),
    ((0.40, -0.11, 0.75), False), ((0.40, 0.11, 0.75), False),
    ((0.40, 0.00, 0.59), False), ((0.40, 0.00, 0.91), False),
])
def test_the_workspace_is_checked_axis_by_axis(pose: tuple[float, float, float], inside: bool) -> None:
    arm, trips = _Arm(), []
    limits = dataclasses.replace(LIMITS, workspace=BOX)
    with SafetyMonitor(limits, arm.stop, lambda s: -10.0, on_trip=trips.append) as m:  # depth: in the air
        m.arm()
        x, y, z = pose
        m.on_robot_state(RobotState(monotonic_ns(), 0.0, Pose(x, y, z, math.pi, 0.0, 0.0), runtime_state=2))
        assert [t.monitor for t in trips] == ([] if inside else ["workspace"])
        assert arm.stops == (0 if inside else 1)


@pytest.mark.parametrize(("watch_force", "monitor"), [(True, "stale_force"), (False, "stale_robot")])
def test_a_blind_arming_ignores_the_silent_force_stream(watch_force: bool, monitor: str) -> None:
    """A retraction after the sensor fell silent is armed with ``watch_force=False``: only the robot stream's
    staleness can then trip it.  Both streams fall silent here, the force's limit being the shorter; the trip that
    comes tells which streams were watched (no timing assumption: whichever the watchdog sees first, a watched force
    stream is past its limit first)."""
    arm, trips = _Arm(), []
    limits = dataclasses.replace(LIMITS, force_stale_s=0.02, robot_stale_s=1.0)
    with _monitor(arm, trips, limits) as m:
        m.arm(watch_force=watch_force)
        assert m.tripped.wait(30.0)
        assert [t.monitor for t in trips] == [monitor]
        assert arm.stops == 1
        # Each stream is judged by its own limit: the trip came once its age had passed that stream's limit.
        stream_limit = limits.force_stale_s if monitor == "stale_force" else limits.robot_stale_s
        assert trips[0].limit == stream_limit and trips[0].value > stream_limit
