"""A straight-line move through the driver, the control program and the controller double runs at the commanded
speed and ramps at the commanded acceleration (measured on the controller's clock), so the driver, the program's
registers and the double agree on which number is which."""

from __future__ import annotations

import numpy as np
import pytest
from ur_helpers import make_ur5

from pcnl_rig.records import Pose, RobotState
from pcnl_rig.sim_doubles.ur import URControllerDouble


def _speed(s: RobotState) -> float:
    return float(np.linalg.norm(s.tcp_speed[:3]))


@pytest.mark.parametrize(("speed", "accel"), [(0.05, 0.5), (0.03, 0.25)])
def test_a_linear_move_cruises_at_its_speed_and_ramps_at_its_acceleration(speed: float, accel: float) -> None:
    with URControllerDouble(frequency_hz=500.0, seed=1) as d, make_ur5(d) as ur:
        states: list[RobotState] = []
        ur.subscribe(states.append)
        start = ur.latest_state
        assert start is not None
        p = start.tcp_pose
        target = Pose(p.x + 0.03, p.y, p.z, p.rx, p.ry, p.rz)  # 30 mm sideways: long enough to reach speed
        assert ur.move_linear(target, speed, accel).completed
        got = list(states)  # one snapshot: the receive thread goes on appending
        speeds = [_speed(s) for s in got]
        assert max(speeds) == pytest.approx(speed, rel=0.01)
        # The ramp up: speed against controller time, a straight line of slope ``accel``, up to the first state at
        # 90 % of the speed.  0.1 s or more of ramp: dozens of 2 ms cycles even where a busy host makes the double
        # skip some.
        first = next(i for i, v in enumerate(speeds) if v > 0.0)
        cruise = next(i for i, v in enumerate(speeds) if v >= 0.9 * speed)
        ramp = [(s.controller_time_s, v) for s, v in zip(got[first:cruise], speeds[first:cruise], strict=True)
                if v > 0.1 * speed]
        assert len(ramp) >= 3
        slope = np.polyfit([t for t, _ in ramp], [v for _, v in ramp], 1)[0]
        assert slope == pytest.approx(accel, rel=0.02)
        end = got[-1].tcp_pose
        assert (end.x, end.y, end.z) == pytest.approx((target.x, target.y, target.z), abs=1e-5)
