"""The fusion of the two streams: which depth a force sample is paired with, in the insertion's samples and on
``/needle`` (a real safety monitor and a real recorder; the samples are built as the drivers deliver them)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from pcnl_rig.config import Workspace
from pcnl_rig.experiment.fusion import MAX_DEPTH_EXTRAPOLATION_S, MAX_PAIRING_WAIT_S, StreamFusion
from pcnl_rig.experiment.safety import SafetyLimits, SafetyMonitor
from pcnl_rig.recording import Recorder, load_run
from pcnl_rig.recording import topics as t
from pcnl_rig.records import Pose, RobotState, Wrench, WrenchSample
from pcnl_rig.timebase import monotonic_ns

SURFACE_Z = 0.10
T0 = 5_000_000_000
#: Inserting at 20 mm/s: the TCP moves along −z at 0.02 m/s.
SPEED_MM_S = 20.0


def _fusion() -> StreamFusion:
    limits = SafetyLimits(max_force_n=50.0, max_depth_mm=80.0, force_stale_s=1.0, robot_stale_s=1.0,
                          workspace=Workspace(x=(-1.0, 1.0), y=(-1.0, 1.0), z=(-1.0, 1.0)))
    monitor = SafetyMonitor(limits, lambda: None, lambda s: (SURFACE_Z - s.tcp_pose.z) * 1000.0)
    return StreamFusion(monitor)


def _state(t_ns: int, depth_mm: float) -> RobotState:
    return RobotState(t_ns, t_ns / 1e9, Pose(0.4, 0.0, SURFACE_Z - depth_mm / 1000.0, math.pi, 0.0, 0.0),
                      tcp_speed=(0.0, 0.0, -SPEED_MM_S / 1000.0, 0.0, 0.0, 0.0), runtime_state=2)


def _force(t_ns: int, axial_n: float) -> WrenchSample:
    return WrenchSample(t_ns, Wrench(0.0, 0.0, -axial_n))  # resistance reads as −fz at the sensor


def test_a_force_sample_is_paired_with_the_depth_at_its_own_time() -> None:
    f = _fusion()
    f.on_state(_state(T0, 10.0))
    assert f.depth_mm == pytest.approx(10.0)
    assert f.velocity_mm_s == pytest.approx(SPEED_MM_S)  # advancing into the gel is positive
    f.collect_insertion()
    f.on_wrench(_force(T0 + 10_000_000, 1.0))  # 10 ms after the state: the tip went on 0.2 mm
    f.on_wrench(_force(T0 - 5_000_000, 2.0))  # a force sample received before the state: 0.1 mm shallower
    f.on_wrench(_force(T0 + 500_000_000, 3.0))  # long after: carried at most MAX_DEPTH_EXTRAPOLATION_S
    pairs = f.take_insertion()
    cap = SPEED_MM_S * MAX_DEPTH_EXTRAPOLATION_S
    assert pairs[:, 0].tolist() == pytest.approx([10.2, 9.9, 10.0 + cap])
    assert pairs[:, 1].tolist() == pytest.approx([1.0, 2.0, 3.0])


def test_the_needle_topic_carries_each_force_sample_with_its_time_and_depth(tmp_path: Path) -> None:
    f = _fusion()
    f.offset = Wrench(0.0, 0.0, 0.5)  # the bias found at zeroing: removed from every sample before fusing
    path = tmp_path / "fused.mcap"
    forces = [T0 + k * 10_000_000 + 4_000_000 for k in range(5)]  # 100 Hz, 4 ms after each 100 Hz state
    with Recorder(path, run_start={"run_id": "fusion"}) as rec:
        f.recorder = rec
        for k, t_f in enumerate(forces):
            f.on_state(_state(T0 + k * 10_000_000, 10.0 + 0.2 * k))
            f.on_wrench(WrenchSample(t_f, Wrench(0.0, 0.0, 0.5 - (1.0 + k))))
        f.recorder = None
        rec.stop("success", "")
    needle = load_run(path)[t.NEEDLE]
    # Stamped with the force sample's receipt time (the same spacing), not the robot state's.
    stamps = needle["log_time_ns"].to_numpy()
    assert (stamps - stamps[0]).tolist() == [t_f - forces[0] for t_f in forces]
    # Each depth is the state's carried 4 ms on at 20 mm/s (0.08 mm deeper); each force is zeroed and axial.
    assert needle["depth_mm"].tolist() == pytest.approx([10.0 + 0.2 * k + 0.08 for k in range(5)])
    assert needle["axial_force_n"].tolist() == pytest.approx([1.0 + k for k in range(5)])
    assert needle["velocity_mm_s"].tolist() == pytest.approx([SPEED_MM_S] * 5)


def test_a_late_force_sample_takes_the_depth_between_the_states_around_it() -> None:
    # A busy host reads both streams in bursts: the states of the last 30 ms are in before a force sample of 15 ms
    # ago is handled. It takes the depth of its own time, between the states around it — not the newest's.
    f = _fusion()
    for k in range(4):  # states every 10 ms, 0.2 mm apart
        f.on_state(_state(T0 + k * 10_000_000, 10.0 + 0.2 * k))
    f.collect_insertion()
    f.on_wrench(_force(T0 + 15_000_000, 1.0))  # between the states at 10 and 20 ms
    f.on_wrench(_force(T0 + 20_000_000, 2.0))  # at a state's time
    pairs = f.take_insertion()
    assert pairs[:, 0].tolist() == pytest.approx([10.3, 10.4])


def test_a_force_sample_in_a_hole_of_the_robot_stream_waits_for_the_state_after_it() -> None:
    # The robot stream fell silent for 100 ms (the controller skipped packages, or its reader was held off the CPU)
    # while the force stream went on: a force sample 50 ms past the newest state is placed between the states on
    # both sides of the hole once the next arrives, not carried 20 ms and then left standing (which put a 160 mm/s
    # stroke's surface crossing at no depth at all).
    f = _fusion()
    t0 = monotonic_ns()  # recent: a sample waits for the next state only as long as MAX_PAIRING_WAIT_S on this clock
    f.on_state(_state(t0, 10.0))
    f.collect_insertion()
    f.on_wrench(_force(t0 + 50_000_000, 1.0))
    assert f.last_force_t_ns < t0, "paired before the state that places it"
    f.on_state(_state(t0 + 100_000_000, 12.0))
    f.on_wrench(_force(t0 + 105_000_000, 2.0))
    pairs = f.take_insertion()
    assert pairs[:, 0].tolist() == pytest.approx([11.0, 12.0 + SPEED_MM_S * 0.005])
    assert pairs[:, 1].tolist() == pytest.approx([1.0, 2.0])


def test_a_force_sample_waits_no_longer_than_its_bound_for_a_silent_robot_stream() -> None:
    f = _fusion()
    t0 = monotonic_ns() - int(2 * MAX_PAIRING_WAIT_S * 1e9)  # the robot stream has been silent for a while
    f.on_state(_state(t0, 10.0))
    f.collect_insertion()
    f.on_wrench(_force(t0 + int(0.8 * MAX_PAIRING_WAIT_S * 1e9), 1.0))  # older than its bound: paired, carried
    assert f.last_force_t_ns == t0 + int(0.8 * MAX_PAIRING_WAIT_S * 1e9)
    assert f.take_insertion()[:, 0].tolist() == pytest.approx([10.0 + SPEED_MM_S * MAX_DEPTH_EXTRAPOLATION_S])
