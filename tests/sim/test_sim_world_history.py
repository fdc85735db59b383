"""The simulated world answers a sensor read at the read's own time: a late FT300 thread catching up after a stall
reads each frame's force where the needle was then, as the real sensor samples on its own clock."""

from __future__ import annotations

import math

from pcnl_rig.records import Pose
from pcnl_rig.sim_doubles.world import GelScene, World

CYCLE_NS = 2_000_000  # the UR double's 500 Hz


def _insert(world: World, cycles: int, t0: int) -> list[float]:
    """Drive the tip from 2 mm above the first block down at 20 mm/s; the wrench's fz read at each cycle's time."""
    entry = world.scene.volumes[0].entry_m
    fz = []
    for k in range(cycles):
        t = t0 + k * CYCLE_NS
        world.set_tcp(t, Pose(entry[0], entry[1], entry[2] + 0.002 - 0.00004 * k, math.pi, 0.0, 0.0),
                      (0.0, 0.0, -0.02, 0.0, 0.0, 0.0))
        fz.append(world.wrench_at(t).fz)
    return fz


def test_a_read_in_the_past_gets_the_wrench_of_that_cycle() -> None:
    world = World(GelScene.default())
    t0 = 10**9
    fz = _insert(world, 400, t0)  # 0.8 s: into the gel from cycle ~50 on
    assert world.contact.axial_force_n > 0.5  # in the gel, resisting
    for k in (10, 120, 250, 398):  # catching up: frames stamped in the past read their own cycle's wrench
        assert world.wrench_at(t0 + k * CYCLE_NS).fz == fz[k]
        assert world.wrench_at(t0 + k * CYCLE_NS + CYCLE_NS // 2).fz == fz[k]  # between cycles: the one before
    assert abs(world.wrench_at(t0 + 10 * CYCLE_NS).fz - fz[-1]) > 0.5  # in air then, in the gel now
    assert world.wrench_at(t0 + 10**12).fz == fz[-1]  # ahead of the arm's newest cycle: the newest


def test_a_reset_forgets_the_history() -> None:
    world = World(GelScene.default())
    t0 = 10**9
    fz = _insert(world, 400, t0)
    world.reset()
    assert world.contact.axial_force_n == 0.0
    assert world.wrench_at(t0 + 398 * CYCLE_NS).fz != fz[398]  # the old contact is not read back after fresh gel
