"""Safety monitors, checked on every sample: force, depth, workspace, protective / emergency stop, stale streams.

The monitors run *in the thread that delivered the sample* (the FT300 or RTDE reader), so a limit crossing stops the
arm without waiting for the runner's loop: :meth:`SafetyMonitor.on_force` compares, and on a crossing calls the stop
function (the UR5 driver's ``stop()``: the control program, with the dashboard as fallback) before returning.  A
watchdog thread catches streams that go silent.  The first trip of an arming wins; later crossings only update the
overshoot bookkeeping.  The runner then sees :attr:`SafetyMonitor.tripped` and fails the trial.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Protocol

from pcnl_rig.config import Workspace
from pcnl_rig.records import RobotState
from pcnl_rig.timebase import monotonic_ns

log = logging.getLogger(__name__)

#: How often the watchdog looks at the streams' ages and the Ctrl-C flag (s): well below the stale limits.
WATCHDOG_PERIOD_S = 0.004
#: Bound on waiting for a fired trip's handling (its stop and listeners) to finish.
TRIP_SETTLE_S = 5.0
#: RTDE runtime_state of a running program; anything else means the control program no longer moves the arm.
RUNTIME_PLAYING = 2


@dataclass(frozen=True, slots=True)
class SafetyLimits:
    """What the monitors enforce (the tighter of the protocol's and the rig's limits)."""

    max_force_n: float
    max_depth_mm: float
    force_stale_s: float
    robot_stale_s: float
    workspace: Workspace


@dataclass(frozen=True, slots=True)
class Trip:
    """One safety trip and its numbers.

    :param monitor: force | depth | workspace | protective_stop | emergency_stop | program_stopped | stale_force |
        stale_robot | recording.
    :param t_sample_ns: host receipt time of the sample that crossed the limit (monotonic ns).
    :param t_stop_ns: when the stop command was written (monotonic ns; the driver's own stamp when it gives one).
    :param depth_at_trip_mm: tip depth (latest robot state) when the trip happened.
    :param max_depth_after_mm: deepest tip depth seen after the trip (overshoot = this − depth_at_trip_mm).
    :param state_age_ms: how old that latest robot state was at the trip (ms, from its sampling to ``t_sample_ns``):
        a host that fell behind its stream knew the depth late, and the arm had moved on by this long.
    """

    monitor: str
    value: float
    limit: float
    message: str
    t_sample_ns: int
    t_stop_ns: int = 0
    depth_at_trip_mm: float = float("nan")
    max_depth_after_mm: float = float("nan")
    stop_error: str = ""
    state_age_ms: float = float("nan")

    @property
    def stop_latency_ms(self) -> float:
        return (self.t_stop_ns - self.t_sample_ns) / 1e6 if self.t_stop_ns else float("nan")

    @property
    def overshoot_mm(self) -> float:
        return self.max_depth_after_mm - self.depth_at_trip_mm

    def as_fields(self) -> dict[str, Any]:
        return {"monitor": self.monitor, "value": self.value, "limit": self.limit, "message": self.message,
                "t_sample_ns": self.t_sample_ns, "t_stop_ns": self.t_stop_ns,
                "stop_latency_ms": self.stop_latency_ms, "depth_at_trip_mm": self.depth_at_trip_mm,
                "max_depth_after_mm": self.max_depth_after_mm, "overshoot_mm": self.overshoot_mm,
                "state_age_ms": self.state_age_ms, "stop_error": self.stop_error}


class StopFlag(Protocol):
    """What the watchdog watches for a stop request (the runner's :class:`InterruptGuard`)."""

    @property
    def requested(self) -> bool: ...


StopFn = Callable[[], int | None]
DepthFn = Callable[[RobotState], float]


class SafetyMonitor:
    """Every safety check of a run, armed for the trial being run.

    :param limits: the limits to enforce.
    :param stop: stops the arm at once; thread-safe; may return the monotonic ns at which the stop was written.
    :param depth_of: tip depth (mm) below the current site's surface for a robot state.
    :param on_trip: called once per trip, after the stop, from the thread that tripped (for recording); it has
        run before :attr:`tripped` is set, so whoever waits on ``tripped`` finds the trip recorded.
    """

    def __init__(self, limits: SafetyLimits, stop: StopFn, depth_of: DepthFn,
                 on_trip: Callable[[Trip], None] | None = None) -> None:
        self.limits = limits
        self._stop = stop
        self._depth_of = depth_of
        self._on_trip = on_trip
        self._lock = threading.Lock()
        self._trip: Trip | None = None
        self.tripped = threading.Event()
        self._armed = False
        self._force_checked = True
        self._force_watched = True
        self._last_force_ns = 0
        self._last_robot_ns = 0
        self._last_depth_mm = float("nan")
        self._last_depth_ns = 0  # when the state of that depth was sampled (not moved on by arm(), unlike the above)
        self._watch_stop = threading.Event()
        self._watchdog: threading.Thread | None = None
        self._interrupt: StopFlag | None = None
        self._interrupt_stopped = False
        #: Monotonic ns at which the watchdog stopped the arm for a Ctrl-C (0: not yet).
        self.interrupt_stop_ns = 0

    # ------------------------------------------------------------------ arming
    def arm(self, depth_of: DepthFn | None = None, check_force: bool = True, watch_force: bool = True) -> None:
        """Start enforcing (again) — clears the last trip.  Stream ages count from now.

        :param depth_of: a new depth function (the next trial's site).
        :param check_force: False while the force offset is being re-zeroed (staleness is still watched).
        :param watch_force: False to ignore the force stream altogether (a retraction after the sensor fell silent).
        """
        with self._lock:
            if depth_of is not None:
                self._depth_of = depth_of
            now = monotonic_ns()
            self._last_force_ns = max(self._last_force_ns, now)
            self._last_robot_ns = max(self._last_robot_ns, now)
            self._trip = None
            self.tripped.clear()
            self._force_checked = check_force and watch_force
            self._force_watched = watch_force
            self._armed = True
        if self._watchdog is None:
            self._watchdog = threading.Thread(target=self._watch, name="safety-watchdog", daemon=True)
            self._watchdog.start()

    def watch_interrupt(self, guard: StopFlag) -> None:
        """Stop the arm from the watchdog thread as soon as ``guard.requested`` turns true (Ctrl-C)."""
        self._interrupt = guard
        if self._watchdog is None:
            self._watchdog = threading.Thread(target=self._watch, name="safety-watchdog", daemon=True)
            self._watchdog.start()

    def set_force_check(self, enabled: bool) -> None:
        """Pause the force limit (zeroing at the stand-off, in air) without pausing anything else."""
        self._force_checked = enabled

    def disarm(self) -> None:
        """Stop enforcing (between trials, once the arm is known stopped)."""
        with self._lock:
            self._armed = False

    def close(self) -> None:
        """Stop the watchdog thread and wait for it."""
        self.disarm()
        self._watch_stop.set()
        if self._watchdog is not None:
            self._watchdog.join(timeout=2.0)
            self._watchdog = None

    def __enter__(self) -> SafetyMonitor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def trip(self) -> Trip | None:
        with self._lock:
            return self._trip

    def settled_trip(self, timeout_s: float = TRIP_SETTLE_S) -> Trip | None:
        """This arming's trip once it is handled (stop written, listeners run); None if none has fired.

        A trip is claimed before its stop is written, on whichever thread fired it, and that stop can bring the arm
        to rest before the handling ends: a waiter that sees the arm at rest may get here first.  It waits for the
        handling, bounded by ``timeout_s`` (a hung listener must not hang the run: the trip is returned as it stands).
        """
        if self.trip is None:
            return None
        self.tripped.wait(timeout_s)
        return self.trip

    @property
    def last_depth_mm(self) -> float:
        return self._last_depth_mm

    # ----------------------------------------------------------------- samples
    def on_force(self, axial_force_n: float, t_mono_ns: int) -> None:
        """Check one force sample (axial force of the zeroed wrench, N; host receipt time)."""
        self._last_force_ns = t_mono_ns
        if self._armed and self._force_checked and abs(axial_force_n) > self.limits.max_force_n:
            self.fire("force", axial_force_n, self.limits.max_force_n, t_mono_ns,
                      f"axial force {axial_force_n:.2f} N beyond the limit ±{self.limits.max_force_n:g} N")

    def on_robot_state(self, state: RobotState) -> None:
        """Check one robot state: e-stop, protective stop, depth, workspace."""
        t = state.t_mono_ns
        self._last_robot_ns = t
        depth = self._depth_of(state)
        self._last_depth_mm = depth
        self._last_depth_ns = t
        trip = self._trip
        if trip is not None and not depth <= trip.max_depth_after_mm:
            with self._lock:
                if self._trip is trip:
                    self._trip = replace(trip, max_depth_after_mm=depth)
        if not self._armed:
            return
        lim = self.limits
        pose = state.tcp_pose
        if state.emergency_stopped:
            self.fire("emergency_stop", float(state.safety_mode), 1.0, t,
                      f"emergency stop on the robot (safety mode {state.safety_mode})")
        elif state.protective_stopped:
            self.fire("protective_stop", float(state.safety_mode), 1.0, t,
                      f"protective stop on the robot (safety mode {state.safety_mode})")
        elif state.runtime_state != RUNTIME_PLAYING:
            self.fire("program_stopped", float(state.runtime_state), float(RUNTIME_PLAYING), t,
                      f"the control program on the robot stopped (runtime state {state.runtime_state}): its RTDE "
                      "watchdog, the pendant or a dashboard stop ended it")
        elif depth > lim.max_depth_mm:
            self.fire("depth", depth, lim.max_depth_mm, t,
                      f"tip depth {depth:.2f} mm beyond the limit {lim.max_depth_mm:g} mm")
        elif not lim.workspace.contains((pose.x, pose.y, pose.z)):
            self.fire("workspace", pose.z, 0.0, t,
                      f"TCP ({pose.x:.3f}, {pose.y:.3f}, {pose.z:.3f}) m left the workspace "
                      f"x {list(lim.workspace.x)}, y {list(lim.workspace.y)}, z {list(lim.workspace.z)}")

    def on_device_fault(self, monitor: str, message: str) -> None:
        """A driver reported a fault (stream stall, link lost): trip at once."""
        self.fire(monitor, float("nan"), float("nan"), monotonic_ns(), message)

    # ----------------------------------------------------------------- tripping
    def fire(self, monitor: str, value: float, limit: float, t_sample_ns: int, message: str) -> None:
        """Stop the arm and record the trip — once per arming; thread-safe."""
        with self._lock:
            if not self._armed or self._trip is not None:
                return
            depth = self._last_depth_mm
            age_ms = (t_sample_ns - self._last_depth_ns) / 1e6 if self._last_depth_ns else float("nan")
            self._trip = Trip(monitor, value, limit, message, t_sample_ns, depth_at_trip_mm=depth,
                              max_depth_after_mm=depth, state_age_ms=age_ms)
        stop_error = ""
        t_stop: int | None = None
        try:
            t_stop = self._stop()
        except Exception as err:  # the stop must never be lost to an exception: record it, the runner escalates
            stop_error = f"{type(err).__name__}: {err}"
            log.error("stopping the arm after a %s trip failed: %s", monitor, stop_error)
        t_stop_ns = t_stop if isinstance(t_stop, int) and t_stop > 0 else monotonic_ns()
        with self._lock:
            assert self._trip is not None
            self._trip = replace(self._trip, t_stop_ns=t_stop_ns, stop_error=stop_error)
            trip = self._trip
        log.warning("safety trip (%s): %s", monitor, message)
        try:
            if self._on_trip is not None:
                self._on_trip(trip)
        finally:
            # Last: "tripped" announces a trip that is recorded and whose listeners have run (a waiter reads it).
            self.tripped.set()

    def _watch(self) -> None:
        lim = self.limits
        force_ns = int(lim.force_stale_s * 1e9)
        robot_ns = int(lim.robot_stale_s * 1e9)
        while not self._watch_stop.wait(WATCHDOG_PERIOD_S):
            guard = self._interrupt
            if guard is not None and guard.requested and not self._interrupt_stopped:
                self._interrupt_stopped = True
                try:
                    t = self._stop()
                    self.interrupt_stop_ns = t if isinstance(t, int) and t > 0 else monotonic_ns()
                except Exception as err:  # the runner stops again on its way out; keep watching meanwhile
                    log.error("stopping the arm after Ctrl-C failed: %s", err)
            if not self._armed or self._trip is not None:
                continue
            now = monotonic_ns()
            f_age = now - self._last_force_ns
            r_age = now - self._last_robot_ns
            if f_age > force_ns and self._force_watched:
                self.fire("stale_force", f_age / 1e9, lim.force_stale_s, now,
                          f"no force sample for {f_age / 1e6:.0f} ms (limit {lim.force_stale_s * 1e3:.0f} ms)")
            elif r_age > robot_ns:
                self.fire("stale_robot", r_age / 1e9, lim.robot_stale_s, now,
                          f"no robot state for {r_age / 1e6:.0f} ms (limit {lim.robot_stale_s * 1e3:.0f} ms)")
