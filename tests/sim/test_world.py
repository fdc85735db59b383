"""The shared world: geometry of the gel scene, the sign of the sensed force, the payload's weight."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pcnl_rig.config import ToolConfig
from pcnl_rig.records import Pose
from pcnl_rig.sim_doubles.world import GelScene, GelVolume, World

DOWN = (math.pi, 0.0, 0.0)


def drive(world: World, site: tuple[float, float, float], depths_m: np.ndarray, speed_m_s: float,
          dt_s: float = 0.008) -> list[float]:
    """Move the tip straight down through ``depths_m`` below the site's surface; return the axial forces."""
    forces = []
    for k, d in enumerate(depths_m):
        pose = Pose(site[0], site[1], site[2] - d, *DOWN)
        world.set_tcp(int((1.0 + k * dt_s) * 1e9), pose, (0.0, 0.0, -speed_m_s, 0.0, 0.0, 0.0))
        forces.append(world.contact.axial_force_n)
    return forces


def test_depth_is_measured_below_the_surface_inside_the_footprint_only() -> None:
    v = GelVolume("a", (0.4, 0.0, 0.1), radius_m=0.03, depth_m=0.2)
    assert v.tip_depth_m(np.array([0.4, 0.0, 0.08])) == pytest.approx(0.02)
    assert v.tip_depth_m(np.array([0.4, 0.0, 0.15])) == pytest.approx(-0.05)
    assert v.tip_depth_m(np.array([0.45, 0.0, 0.08])) is None  # beside the volume
    assert v.tip_depth_m(np.array([0.4, 0.0, -0.2])) is None  # through its bottom


def test_inserting_gives_resistance_as_negative_fz_and_free_space_gives_only_weight() -> None:
    tool = ToolConfig(payload_kg=0.25)
    world = World(GelScene.default(), "gel10", tool)
    site = world.scene.volumes[0].entry_m
    speed = 0.02
    depths = np.arange(-0.005, 0.04, speed * 0.008)
    forces = drive(world, site, depths, speed)
    assert max(forces) > 0.5  # the gel resists the needle
    w = world.wrench_at(10**18)  # read after the newest cycle: the newest
    # Needle down: the payload's weight pulls along +z of the sensor (tool z points down), resistance along -z.
    assert w.fz == pytest.approx(tool.payload_kg * 9.81 - world.contact.axial_force_n, rel=1e-6)
    assert world.tool_force_n() == pytest.approx(abs(world.contact.axial_force_n), rel=1e-6)

    fresh = World(GelScene.default(), "gel10", tool)
    fresh.set_tcp(1_000_000_000, Pose(site[0], site[1], site[2] + 0.05, *DOWN), (0.0,) * 6)
    assert fresh.tool_force_n() == 0.0
    assert fresh.wrench_at(10**18).fz == pytest.approx(tool.payload_kg * 9.81)


def test_each_volume_keeps_its_own_history_and_long_cycles_are_substepped() -> None:
    world = World(GelScene.default(), "gel10")
    a, b = world.scene.volumes[0].entry_m, world.scene.volumes[1].entry_m
    depths = np.arange(-0.005, 0.03, 0.02 * 0.008)
    first_a = drive(world, a, depths, 0.02)
    first_b = drive(world, b, depths, 0.02)
    # Fresh gel in the second volume: the same insertion gives the same forces as in the first.
    assert np.allclose(first_a, first_b, rtol=1e-9, atol=1e-12)
    # The same insertion at 500 Hz cycles agrees with 125 Hz cycles (the world sub-steps to the model's step).
    fine = World(GelScene.default(), "gel10")
    depths_fine = np.arange(-0.005, 0.03, 0.02 * 0.002)
    forces_fine = drive(fine, a, depths_fine, 0.02, dt_s=0.002)
    # Compare at the same final depth (a peak sampled every 8 ms can fall between samples).
    assert forces_fine[-1] == pytest.approx(first_a[-1], rel=0.02)
    assert max(forces_fine) == pytest.approx(max(first_a), rel=0.10)
