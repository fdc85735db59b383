"""Independent clients against the double: SDU's ur_rtde receive interface and dashboard client.

ur_rtde's RTDE port is fixed at 30004 in its Python binding, so the double listens on 30004 of a loopback address
of its own (127.x.y.z); ur_rtde holds the GIL while it blocks, so it runs in a child process.
"""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys

import numpy as np
import pytest
from ur_helpers import make_ur5

from pcnl_rig.sim_doubles.ur import URControllerDouble

pytest.importorskip("rtde_receive")

_CHILD = """
import json, sys, time
import rtde_receive, dashboard_client
host, dport, hz = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
r = rtde_receive.RTDEReceiveInterface(host, hz, [], False, False)
deadline = time.monotonic() + 5
while r.getTimestamp() == 0.0 and time.monotonic() < deadline:
    time.sleep(0.01)
out = {"connected": r.isConnected(), "pose": r.getActualTCPPose(), "q": r.getActualQ(), "mode": r.getRobotMode(),
       "safety": r.getSafetyMode(), "runtime": r.getRuntimeState(), "ts": r.getTimestamp()}
r.disconnect()
dc = dashboard_client.DashboardClient(host, dport)
dc.connect()
out["dash_mode"] = dc.robotmode()
out["dash_safety"] = dc.safetymode()
out["running"] = dc.running()
out["program_state"] = dc.programState()
dc.disconnect()
print(json.dumps(out))
"""


def _loopback_double(hz: float) -> URControllerDouble:
    rng = random.Random(os.getpid())
    for _ in range(10):
        host = f"127.{rng.randint(20, 250)}.{rng.randint(1, 250)}.{rng.randint(1, 250)}"
        try:
            d = URControllerDouble(frequency_hz=hz, host=host, rtde_port=30004)
        except OSError:
            continue
        return d
    pytest.skip("no free loopback address for port 30004")


@pytest.mark.parametrize("hz", [125.0, 500.0])
def test_ur_rtde_reads_the_same_state_as_our_driver(hz: float) -> None:
    with _loopback_double(hz) as d, make_ur5(d) as ur:
        ur.move_linear(ur.latest_state.tcp_pose.translated([0.01, -0.02, 0.005]), 0.1, 1.0)  # type: ignore
        proc = subprocess.run([sys.executable, "-c", _CHILD, d.host, str(d.dashboard_port), str(hz)],
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 0, proc.stderr[-2000:]
        got = json.loads(proc.stdout.strip().splitlines()[-1])
        ours = ur.latest_state
        assert ours is not None
        assert got["connected"]
        assert np.allclose(got["pose"], ours.tcp_pose.as_list(), atol=1e-9)
        assert np.allclose(got["q"], ours.q, atol=1e-9)
        assert got["mode"] == ours.robot_mode == 7 and got["safety"] == ours.safety_mode == 1
        assert got["runtime"] == ours.runtime_state == 2  # our control program is running
        assert got["ts"] > 0
        assert got["dash_mode"] == "Robotmode: RUNNING" and got["dash_safety"] == "Safetymode: NORMAL"
        assert got["running"] is True
        assert got["program_state"].startswith("PLAYING")
