"""Robot states are stamped when the controller sampled them (on the host's clock), not when a busy host read them:
packages held back and delivered in bursts keep the controller's 2 ms spacing, so the force samples are paired with
the depth of their own time."""

from __future__ import annotations

import numpy as np
from ur_helpers import make_ur5
from waits import wait_until

from pcnl_rig.records import RobotState
from pcnl_rig.sim_doubles.ur import URControllerDouble, URFaults


def test_states_delivered_in_bursts_keep_the_controllers_spacing() -> None:
    # One package in five held back for up to 20 cycles (40 ms) and sent with a later one: bursts, as from a busy
    # controller link or a host that was off the CPU.
    faults = URFaults(late_probability=0.2, late_max_cycles=20)
    states: list[RobotState] = []
    with URControllerDouble(frequency_hz=500.0, faults=faults, seed=4) as d, make_ur5(d) as ur:
        ur.subscribe(states.append)
        wait_until(lambda: len(states) >= 1500, what="3 s of states", timeout_s=60.0)
    seen = list(states)[500:1500]  # after the clock fit has settled
    t = np.array([s.t_mono_ns for s in seen], dtype=float)
    ct = np.array([s.controller_time_s for s in seen]) * 1e9
    # Held packages arrive up to 40 ms late (stamped at receipt, they would be off by that much); stamped at their
    # sampling time, they follow the controller's clock within the clock fit's own error (its offset re-anchors
    # by a few ms when a less-delayed package turns up): at 20 mm/s, 10 ms is 0.2 mm of depth.
    assert np.all(np.diff(ct) > 0)
    err = (t - t[0]) - (ct - ct[0])
    assert np.max(np.abs(err - np.median(err))) < 10e6, np.max(np.abs(err - np.median(err)))
