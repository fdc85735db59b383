"""The simulated world answers a sensor read at the read's own time: a late FT300 thread catching up after a stall
reads each frame's force where the needle was then, as the real sensor samples on its own clock."""

from __future__ import annotations

import math
import threading

import pytest
from waits import wait_until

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


def _down(world: World, depth_m: float) -> Pose:
    entry = world.scene.volumes[0].entry_m
    return Pose(entry[0], entry[1], entry[2] - depth_m, math.pi, 0.0, 0.0)


#: 100 mm/s into the gel, from 2 mm above its surface.
SPEED_M_S = 0.1
VELOCITY = (0.0, 0.0, -SPEED_M_S, 0.0, 0.0, 0.0)


def _every_cycle(t0: int, cycles: int) -> World:
    world = World(GelScene.default())
    for k in range(cycles + 1):
        world.set_tcp(t0 + k * CYCLE_NS, _down(world, -0.002 + SPEED_M_S * k * CYCLE_NS / 1e9), VELOCITY)
    return world


def test_cycles_the_arm_skipped_are_read_where_the_needle_was_then() -> None:
    # The UR double held off the CPU skips cycles and then steps once, the needle 10 mm further: a frame sampled in
    # the gap must read the needle on its way through the surface, as a world stepped every cycle gives it.
    t0 = 10**9
    skipped = World(GelScene.default())
    skipped.set_tcp(t0, _down(skipped, -0.002), VELOCITY)
    skipped.set_tcp(t0 + CYCLE_NS, _down(skipped, -0.002 + SPEED_M_S * CYCLE_NS / 1e9), VELOCITY)
    skipped.set_tcp(t0 + 60 * CYCLE_NS, _down(skipped, -0.002 + SPEED_M_S * 60 * CYCLE_NS / 1e9), VELOCITY)
    reference = _every_cycle(t0, 60)
    for k in (10, 25, 40, 59):  # 0, 3, 6 and 9.8 mm into the gel
        t = t0 + k * CYCLE_NS
        assert skipped.wrench_at(t).fz == pytest.approx(reference.wrench_at(t).fz, abs=1e-9), k
    assert reference.wrench_at(t0 + 59 * CYCLE_NS).fz < reference.wrench_at(t0 + 10 * CYCLE_NS).fz - 0.1  # resisting


def test_a_read_ahead_of_a_held_arm_waits_for_it_and_reads_the_needle_then(monkeypatch: pytest.MonkeyPatch) -> None:
    # A frame due while the UR double is held off the CPU is sampled once the arm has stepped past its time, not
    # from the world frozen before the hold (the sensor's frame then goes out late, stamped with its own time).
    from pcnl_rig.sim_doubles import world as world_module
    from pcnl_rig.timebase import monotonic_ns

    monkeypatch.setattr(world_module, "CATCH_UP_S", 60.0)  # only bounds a hang: the test releases the arm itself
    t0 = monotonic_ns()
    world = World(GelScene.default())
    world.set_tcp(t0, _down(world, -0.002), VELOCITY)
    world.set_tcp(t0 + CYCLE_NS, _down(world, -0.002 + SPEED_M_S * CYCLE_NS / 1e9), VELOCITY)
    read: list[float] = []
    reader = threading.Thread(target=lambda: read.append(world.wrench_at(t0 + 40 * CYCLE_NS).fz))
    reader.start()
    wait_until(lambda: world.reads_waited or not reader.is_alive(), what="the read to start")
    assert world.reads_waited == 1 and not read, "the read did not wait for the held arm"
    world.set_tcp(t0 + 60 * CYCLE_NS, _down(world, -0.002 + SPEED_M_S * 60 * CYCLE_NS / 1e9), VELOCITY)
    reader.join(timeout=60.0)
    assert read == [pytest.approx(_every_cycle(t0, 60).wrench_at(t0 + 40 * CYCLE_NS).fz, abs=1e-9)]


def test_a_long_cycle_is_published_whole_never_part_way(monkeypatch: pytest.MonkeyPatch) -> None:
    # A read woken while the UR double was still stepping through a skip found the arm within three cycles of its
    # time and read a step short of it (1.7005 N for 1.6825 N, seen under load). A cycle is published whole: a read
    # made while its steps are being computed sees the world before it, and one after it the world at its own time.
    from pcnl_rig.sim_doubles import world as world_module
    from pcnl_rig.timebase import monotonic_ns

    monkeypatch.setattr(world_module, "CATCH_UP_S", 0.0)  # no read waits here: the reads below are made in the step
    t0 = monotonic_ns() - 10**9
    mid_cycle: list[float] = []

    class ReadInTheStep(World):
        def _advance(self, name, t_s, depth_m, velocity_m_s):  # type: ignore[no-untyped-def]
            if not mid_cycle and t_s * 1e9 >= t0 + 38 * CYCLE_NS:  # steps through 37 computed, 38 under way
                mid_cycle.append(self.wrench_at(t0 + 20 * CYCLE_NS).fz)
            return super()._advance(name, t_s, depth_m, velocity_m_s)

    world = ReadInTheStep(GelScene.default())
    world.set_tcp(t0, _down(world, -0.002), VELOCITY)
    world.set_tcp(t0 + CYCLE_NS, _down(world, -0.002 + SPEED_M_S * CYCLE_NS / 1e9), VELOCITY)
    before = world.wrench_at(t0 + 20 * CYCLE_NS).fz
    world.set_tcp(t0 + 60 * CYCLE_NS, _down(world, -0.002 + SPEED_M_S * 60 * CYCLE_NS / 1e9), VELOCITY)
    reference = _every_cycle(t0, 60).wrench_at(t0 + 20 * CYCLE_NS).fz
    assert abs(reference - before) > 0.05  # the needle is in the gel 20 cycles on: the two readings differ
    assert mid_cycle == [before], "a read during the cycle saw part of it"
    assert world.wrench_at(t0 + 20 * CYCLE_NS).fz == pytest.approx(reference, abs=1e-9)


def test_a_read_far_past_an_arm_no_longer_stepped_is_answered_at_once() -> None:
    # The arm's double closed (or a test drives the world by hand on its own clock): nothing waits.
    world = _every_cycle(10**9, 10)
    before = world.reads_waited
    world.wrench_at(10**18)
    assert world.reads_waited == before
