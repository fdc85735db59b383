"""The world's two readers see one contact: the force the UR double's protective stop watches is the magnitude of
the contact force the FT300 double senses — lateral forces included (a sideways load on the needle counts too)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pcnl_rig.config import ToolConfig
from pcnl_rig.records import Pose
from pcnl_rig.sim_doubles.world import GelScene, World

DOWN = (math.pi, 0.0, 0.0)


def test_the_protective_stop_sees_the_whole_contact_force_the_sensor_senses() -> None:
    # The thesis' preset has the lateral deflection subsystem on; no payload, so the sensed force is the contact's.
    world = World(GelScene.default(), "thesis", ToolConfig(payload_kg=0.0))
    x, y, z = world.scene.volumes[0].entry_m
    speed, dt = 0.02, 0.004
    lateral_seen = 0.0
    for k, d in enumerate(np.arange(-0.003, 0.05, speed * dt)):
        t_ns = int((1.0 + k * dt) * 1e9)
        world.set_tcp(t_ns, Pose(x, y, z - d, *DOWN), (0.0, 0.0, -speed, 0.0, 0.0, 0.0))
        w = world.wrench_at(t_ns)
        sensed = math.hypot(w.fx, w.fy, w.fz)
        assert world.tool_force_n() == pytest.approx(sensed, rel=1e-9, abs=1e-12)
        lateral_seen = max(lateral_seen, math.hypot(w.fx, w.fy))
    assert lateral_seen > 0.01  # the scenario really loads the needle sideways
