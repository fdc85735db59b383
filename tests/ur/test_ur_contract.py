"""The UR5 contract: the same tests against the double (always) and a real arm (``--hardware``, PCNL_UR_HOST).

On hardware the arm moves only 2 mm, backwards along the needle (away from whatever it points at), at 5 mm/s.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator

import numpy as np
import pytest
from ur_helpers import make_ur5

from pcnl_rig.drivers.ur.ur5 import UR5
from pcnl_rig.sim_doubles.ur import URControllerDouble


@pytest.fixture(params=["double", pytest.param("hardware", marks=pytest.mark.hardware)])
def arm(request: pytest.FixtureRequest) -> Iterator[UR5]:
    if request.param == "double":
        with URControllerDouble(frequency_hz=500.0) as d, make_ur5(d) as ur:
            yield ur
        return
    host = os.environ.get("PCNL_UR_HOST")
    if not host:
        pytest.skip("set PCNL_UR_HOST to the controller's address")
    freq = float(os.environ.get("PCNL_UR_HZ", "125"))
    with UR5(host, frequency_hz=freq) as ur:
        yield ur


def test_state_stream_is_fresh_and_consistent(arm: UR5) -> None:
    s0 = arm.latest_state
    assert s0 is not None and not arm.stale
    arm.rtde.wait_for_package(s0.t_mono_ns, 2)
    s1 = arm.latest_state
    assert s1 is not None and s1.controller_time_s > s0.controller_time_s
    assert s1.robot_mode == 7 and s1.safety_mode == 1 and arm.program_running
    # Nominal kinematics agree with the controller's calibrated pose to within a few mm on any arm.
    fk = arm.forward_kinematics(s1.q)
    assert float(np.linalg.norm(fk.position - s1.tcp_pose.position)) < 0.005


def test_small_retract_along_the_needle_and_stop(arm: UR5) -> None:
    s0 = arm.latest_state
    assert s0 is not None
    result = arm.insert(-0.002, 0.005, 0.1)
    assert result.completed
    s1 = arm.latest_state
    assert s1 is not None
    moved = float((s1.tcp_pose.position - s0.tcp_pose.position) @ s0.tcp_pose.tool_z())
    assert moved == pytest.approx(-0.002, abs=2e-4)
    t0 = time.monotonic()
    arm.stop()
    assert time.monotonic() - t0 < 0.05  # stop() returns at once
    arm.wait_motion_done(5)
    assert not arm.is_moving
