"""A minimal in-process *mock* rig for the runner's logic tests — not a simulation of the devices.

The mock robot moves its TCP in straight lines at the commanded speed from a thread ticking at ``rate_hz`` and calls
its subscribers with :class:`RobotState`; the mock sensor calls its subscribers at 100 Hz with a wrench given by a
function of the robot's tip position.  No sockets, no pty, no physics: the wire-level doubles in
:mod:`pcnl_rig.sim_doubles` (through :class:`~pcnl_rig.sim_doubles.simrig.SimRig`) are what the end-to-end tests use.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

import numpy as np

from pcnl_rig.config import RigConfig
from pcnl_rig.experiment.rig import Rig, StateCallback, WrenchCallback
from pcnl_rig.records import Pose, RobotState, Wrench, WrenchSample
from pcnl_rig.timebase import monotonic_ns

ForceProfile = Callable[[Pose], float]


class MockRobot:
    """Moves the TCP at constant speed towards the target; ``stop()`` halts it within one tick."""

    def __init__(self, start: Pose, rate_hz: float = 125.0) -> None:
        self._pose = start
        self._target: Pose | None = None
        self._speed = 0.0
        self._lock = threading.Lock()
        self._subs: list[StateCallback] = []
        self._period = 1.0 / rate_hz
        self._latest: RobotState | None = None
        self._halt = threading.Event()
        self.stalled = False
        self.safety_mode = 1
        self.stop_calls: list[int] = []
        self.moves: list[Pose] = []
        self._thread = threading.Thread(target=self._run, name="mock-robot", daemon=True)
        self._thread.start()

    def subscribe(self, callback: StateCallback) -> None:
        self._subs.append(callback)

    def latest_state(self) -> RobotState | None:
        return self._latest

    def start_move(self, pose: Pose, speed_m_s: float, accel_m_s2: float) -> None:
        with self._lock:
            self._target, self._speed = pose, speed_m_s
            self.moves.append(pose)

    def motion_done(self) -> bool:
        with self._lock:
            return self._target is None

    def stop(self) -> int | None:
        with self._lock:
            self._target = None
        t = monotonic_ns()
        self.stop_calls.append(t)
        return t

    def close(self) -> None:
        self._halt.set()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while not self._halt.wait(self._period):
            with self._lock:
                speed: tuple[float, float, float] = (0.0, 0.0, 0.0)
                if self._target is not None and self.safety_mode == 1:
                    a, b = self._pose.position, self._target.position
                    d = b - a
                    dist = float(np.linalg.norm(d))
                    step = self._speed * self._period
                    if dist <= step:
                        self._pose, self._target = self._target, None
                    else:
                        v = d / dist
                        self._pose = self._pose.translated(v * step)
                        vx, vy, vz = (float(x) for x in v * self._speed)
                        speed = (vx, vy, vz)
                state = RobotState(monotonic_ns(), 0.0, self._pose, tcp_speed=(*speed, 0.0, 0.0, 0.0),
                                   safety_mode=self.safety_mode, runtime_state=2)
            if self.stalled:
                continue
            self._latest = state
            for cb in list(self._subs):
                cb(state)


class MockSensor:
    """Calls subscribers at 100 Hz with ``fz = −profile(tip pose) + bias`` (resistance shows as negative fz)."""

    def __init__(self, robot: MockRobot, profile: ForceProfile, bias: Wrench | None = None) -> None:
        self._robot = robot
        self._profile = profile
        self._bias = bias or Wrench(0.3, -0.2, 1.5, 0.0, 0.0, 0.0)
        self._subs: list[WrenchCallback] = []
        self._halt = threading.Event()
        self.stalled = False
        self._thread = threading.Thread(target=self._run, name="mock-sensor", daemon=True)
        self._thread.start()

    def subscribe(self, callback: WrenchCallback) -> None:
        self._subs.append(callback)

    def close(self) -> None:
        self._halt.set()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while not self._halt.wait(0.01):
            if self.stalled:
                continue
            state = self._robot.latest_state()
            force = self._profile(state.tcp_pose) if state is not None else 0.0
            sample = WrenchSample(monotonic_ns(), self._bias + Wrench(fz=-force))
            for cb in list(self._subs):
                cb(sample)


def gel_profile(surface_z_m: float, stiffness_n_per_mm: float = 0.05, puncture_n: float = 2.0) -> ForceProfile:
    """A crude force-versus-depth curve: a rise to ``puncture_n`` over 3 mm, a drop, then linear friction."""

    def force(pose: Pose) -> float:
        depth = (surface_z_m - pose.z) * 1000.0
        if depth <= 0:
            return 0.0
        if depth < 3.0:
            return puncture_n * depth / 3.0
        return 0.3 * puncture_n + stiffness_n_per_mm * depth

    return force


def mock_rig(config: RigConfig, start: Pose, profile: ForceProfile) -> tuple[Rig, MockRobot, MockSensor]:
    """A :class:`Rig` over a mock robot and mock sensor; close both when done."""
    robot = MockRobot(start, rate_hz=config.robot.rtde_frequency_hz)
    sensor = MockSensor(robot, profile)
    rig = Rig(config, robot, sensor, identity={"robot": "mock", "sensor": "mock"})
    return rig, robot, sensor


def needle_down(x: float, y: float, z: float) -> Pose:
    """A pose with the needle pointing straight down."""
    return Pose(x, y, z, math.pi, 0.0, 0.0)
