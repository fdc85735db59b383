"""The exception tree, the time base and the shared records."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pcnl_rig import errors
from pcnl_rig.records import Pose, RobotState, Wrench, matrix_to_rotvec, rotvec_to_matrix
from pcnl_rig.timebase import NS_PER_S, DeviceClockFit, HostClock


@pytest.mark.parametrize(
    ("cls", "builtin"),
    [
        (errors.RigConnectionError, ConnectionError),
        (errors.ConfigError, ValueError),
        (errors.RigTimeoutError, TimeoutError),
        (errors.DecodeError, errors.ProtocolError),
    ],
)
def test_branches_are_rig_errors_and_their_builtin_kind(cls: type[Exception], builtin: type[Exception]) -> None:
    assert issubclass(cls, errors.RigError)
    assert issubclass(cls, builtin)


def test_every_branch_is_caught_as_rig_error() -> None:
    for cls in (errors.ProtocolError, errors.DeviceFault, errors.SafetyTrip, errors.NotBuiltError):
        with pytest.raises(errors.RigError):
            raise cls("x")


def test_safety_trip_carries_its_numbers() -> None:
    trip = errors.SafetyTrip("force over limit", monitor="force", value=61.2, limit=60.0)
    assert (trip.monitor, trip.value, trip.limit) == ("force", 61.2, 60.0)
    assert "force over limit" in str(trip)


def test_foreign_errors_are_wrapped_with_their_cause() -> None:
    try:
        try:
            raise OSError(111, "Connection refused")
        except OSError as err:
            raise errors.RigConnectionError("127.0.0.1:30004: refused") from err
    except errors.RigError as caught:
        assert isinstance(caught.__cause__, OSError)


def test_host_clock_maps_monotonic_to_wall_and_back() -> None:
    clock = HostClock(mono_anchor_ns=1_000, wall_anchor_ns=1_700_000_000 * NS_PER_S)
    assert clock.to_wall_ns(1_000 + 5 * NS_PER_S) == (1_700_000_005) * NS_PER_S
    assert clock.to_mono_ns(clock.to_wall_ns(123_456_789)) == 123_456_789
    live = HostClock.now()
    assert abs(live.to_wall_ns(live.mono_anchor_ns) - live.wall_anchor_ns) == 0


def test_device_clock_fit_recovers_offset_and_drift_from_jittery_receipts() -> None:
    rng = np.random.default_rng(7)
    offset_ns, drift = 5_000_000_000.0, 50e-6  # controller uptime started 5 s after host boot; clock runs 50 ppm slow
    fit = DeviceClockFit(window=4000)
    truth = offset_ns + 105.0 * (1 + drift) * NS_PER_S
    # 3008 pairs: the last one (47 × 64) refits the drift and takes the offset again from the whole window.
    for k in range(3008):
        device_s = 100.0 + k * 0.002
        true_host = offset_ns + device_s * (1 + drift) * NS_PER_S
        delay = rng.exponential(200_000)  # transport delay: always positive, mostly ~0.2 ms
        fit.add(device_s, int(true_host + delay))
        if k + 1 in (3000, 3008):  # between refits, and just after one
            assert fit.drift_ppm == pytest.approx(50.0, abs=2.0)
            # Within 0.1 ms: the lower envelope (the least-delayed pair), not the mean nor the largest delay.
            assert abs(fit.to_host_ns(105.0) - truth) < 100_000, k + 1
    fit.reset()
    assert not fit.ready


def test_device_clock_drift_ignores_a_busy_stretch_of_late_receipts() -> None:
    # As a loaded host receives them: 4 s at 500 Hz, and through the last second most packages wait ~15 ms in the
    # socket (the reader was descheduled), a few got through at once.  A least-squares line through every pair read
    # 5660 ppm for 2000 (a test under load); the lower envelope of the window is not tilted by the late stretch.
    rng = np.random.default_rng(11)
    drift = 2000e-6
    fit = DeviceClockFit(window=2000)
    for k in range(2000):
        device_s = 10.0 + k * 0.002
        delay = rng.exponential(300_000)
        if k >= 1500 and k % 40:
            delay += 15_000_000
        fit.add(device_s, int(device_s * (1 + drift) * NS_PER_S + delay))
    assert fit.drift_ppm == pytest.approx(2000.0, abs=100.0)


def test_rotvec_matrix_round_trip_and_tool_axis() -> None:
    down = Pose(0.4, 0.0, 0.3, math.pi, 0.0, 0.0)
    assert np.allclose(down.tool_z(), [0.0, 0.0, -1.0])
    moved = down.along_tool_z(0.05)
    assert moved.z == pytest.approx(0.25)
    assert type(moved.x) is float and repr(moved.z).startswith("0.2")  # formats cleanly into URScript
    v = np.array([0.3, -1.1, 0.4])
    assert np.allclose(matrix_to_rotvec(rotvec_to_matrix(v)), v)
    x, y, z, w = down.quaternion_xyzw()
    assert (x, y, z) == pytest.approx((1.0, 0.0, 0.0), abs=1e-12) and w == pytest.approx(0.0, abs=1e-12)


def test_wrench_arithmetic_and_robot_state_flags() -> None:
    a = Wrench(1, 2, 3, 0.1, 0.2, 0.3)
    b = Wrench(0.5, 0.5, 0.5, 0.0, 0.0, 0.0)
    assert (a - b).as_tuple() == pytest.approx((0.5, 1.5, 2.5, 0.1, 0.2, 0.3))
    assert (a - b + b) == a
    assert Wrench(3, 4, 0).force_norm == pytest.approx(5.0)
    st = RobotState(t_mono_ns=1, controller_time_s=0.0, tcp_pose=Pose(), safety_mode=3)
    assert st.protective_stopped and not st.emergency_stopped
    assert RobotState(1, 0.0, Pose(), safety_status_bits=1 << 6).emergency_stopped


def test_the_fast_constructors_build_the_same_frozen_records() -> None:
    pose = Pose.fast(0.4, -0.1, 0.3, 3.1, 0.0, 0.1)
    assert pose == Pose(0.4, -0.1, 0.3, 3.1, 0.0, 0.1) and hash(pose) == hash(Pose(0.4, -0.1, 0.3, 3.1, 0.0, 0.1))
    six = (0.5,) * 6
    state = RobotState.fast(7, 12.5, pose, six, six, six, 7, 1, 2, 3, 0, 1, {"ack_seq": 4})
    assert state == RobotState(7, 12.5, pose, tcp_speed=six, q=six, qd=six, robot_mode=7, safety_mode=1,
                               runtime_state=2, robot_status_bits=3, safety_status_bits=0, program_state=1,
                               extra={"ack_seq": 4})
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.robot_mode = 3  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        pose.x = 1.0  # type: ignore[misc]
