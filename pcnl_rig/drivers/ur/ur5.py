"""The UR5 facade: connect, stream state, move linearly, insert along the tool axis, stop, recover.

Motion runs on the controller as the uploaded control program (``control_program.script``) commanded through RTDE
input registers; a keep-alive thread feeds the program's RTDE watchdog, so if this process dies or hangs the arm
stops.  ``stop()`` is safe from any thread and returns at once: it writes the stop command to the registers, and
falls back to the dashboard's ``stop`` when RTDE is down.

A stop from outside this process stays a stop: once the program is running, anything that ends it or stops the arm
(an operator's ``stop`` on the dashboard or the pendant, the RTDE watchdog, a script error, a protective, safeguard
or emergency stop) makes every later motion command raise :class:`~pcnl_rig.errors.DeviceFault` saying what
happened, until the operator's code calls :meth:`UR5.rearm` (or :meth:`UR5.recover_protective_stop`, which unlocks
a protective stop and re-arms).  The facade never re-uploads the program by itself.
"""

from __future__ import annotations

import contextlib
import logging
import math
import operator
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType

import numpy as np

from pcnl_rig.config import RobotConfig, ToolConfig
from pcnl_rig.drivers.ur import control_program as cp
from pcnl_rig.drivers.ur.dashboard import DashboardClient
from pcnl_rig.drivers.ur.kinematics import UR5Kinematics, pose_to_matrix
from pcnl_rig.drivers.ur.modes import (
    SAFETY_ESTOPPED,
    SAFETY_PROTECTIVE_STOPPED,
    SAFETY_ROBOT_ESTOP,
    SAFETY_SAFEGUARD_STOPPED,
    SAFETY_SYSTEM_ESTOP,
    RobotMode,
    RuntimeState,
    SafetyMode,
)
from pcnl_rig.drivers.ur.motion_timing import motion_timeout
from pcnl_rig.drivers.ur.rtde_client import RTDEClient, RTDEPackage
from pcnl_rig.drivers.ur.rtde_codec import TextMessage
from pcnl_rig.drivers.ur.urscript import URScriptSender
from pcnl_rig.errors import ConfigError, DeviceFault, RigConnectionError, RigError, RigTimeoutError
from pcnl_rig.records import Pose, RobotState
from pcnl_rig.timebase import DeviceClockFit

log = logging.getLogger(__name__)

STATE_OUTPUTS = ("timestamp", "actual_TCP_pose", "actual_TCP_speed", "actual_q", "actual_qd", "robot_mode",
                 "safety_mode", "runtime_state", "robot_status_bits", "safety_status_bits")
#: Sanity bounds on commanded motion (the rig's own limits are checked by the experiment, tighter).
MAX_SPEED_M_S = 1.0
MAX_ACCEL_M_S2 = 10.0
DEFAULT_STOP_DECEL = 2.0
#: safety_status_bits that mean the safety system stopped the arm.
_SAFETY_STOP_BITS = (SAFETY_PROTECTIVE_STOPPED | SAFETY_SAFEGUARD_STOPPED | SAFETY_SYSTEM_ESTOP | SAFETY_ROBOT_ESTOP
                     | SAFETY_ESTOPPED)
_RUNNING_SAFETY = (SafetyMode.NORMAL, SafetyMode.REDUCED)


@dataclass(frozen=True, slots=True)
class MoveResult:
    """What a finished (or started, when not waited for) motion command reports."""

    seq: int
    target: Pose | None
    duration_s: float
    timeout_s: float
    #: True when waited for and the TCP ended within 0.1 mm of the target (False: stopped early, or not waited).
    completed: bool = False


class UR5:
    """A UR5 driven through RTDE + the uploaded control program.  Context manager.

    :param host: controller address.
    :param register_base: first RTDE register the control program uses (24 = upper range).
    :param watchdog_min_hz: the program stops the arm if the inputs are updated less often.
    :param power_on: power on and release the brakes when connecting (the arm must be clear).
    :param tool: the mounted tool: its TCP offset is set as the controller's TCP by the control program and used by
        :meth:`forward_kinematics` (without a tool the installation's TCP is kept and assumed to be the default).
    """

    def __init__(self, host: str = "127.0.0.1", *, rtde_port: int = 30004, dashboard_port: int = 29999,
                 secondary_port: int = 30002, frequency_hz: float = 125.0, register_base: int = 24,
                 watchdog_min_hz: float = 10.0, connect_timeout_s: float = 5.0, stale_cycles: int = 10,
                 power_on: bool = False, tool: ToolConfig | None = None) -> None:
        self.host = host
        # Given a tool, the program sets it as the controller's TCP: the rig file is then the one place the needle
        # tip is defined, whatever the pendant's installation says.
        self.layout = cp.ProgramLayout(register_base, watchdog_min_hz, tool.tcp_offset if tool else None)
        self.frequency_hz = frequency_hz
        self.connect_timeout_s = connect_timeout_s
        self.power_on = power_on
        self.tool = tool or ToolConfig()
        self.kinematics = UR5Kinematics(self.tool.tcp_offset)
        b = register_base
        self._out_state, self._out_ack, self._out_done = (f"output_int_register_{b + i}" for i in range(3))
        self._in_seq_readback = f"input_int_register_{b + 1}"
        outputs = (*STATE_OUTPUTS, *self.layout.output_names(), self._in_seq_readback)
        self.rtde = RTDEClient(host, rtde_port, outputs=outputs, frequency_hz=frequency_hz,
                               inputs=self.layout.input_names(), on_package=self._on_package,
                               on_stale=self._on_stale, on_text=self._on_text, timeout_s=connect_timeout_s,
                               stale_cycles=stale_cycles)
        self.dashboard = DashboardClient(host, dashboard_port, connect_timeout_s)
        self.script = URScriptSender(host, secondary_port, connect_timeout_s)
        self._cond = threading.Condition()
        self._latest: RobotState | None = None
        self._subscribers: list[Callable[[RobotState], None]] = []
        self._stale_subscribers: list[Callable[[bool], None]] = []
        self._cmd_lock = threading.Lock()
        self._seq = 0
        self._inputs: list[float] = [0.0] * (cp.N_INPUT_INTS + cp.N_INPUT_DOUBLES)
        self._keepalive: threading.Thread | None = None
        self._closing = threading.Event()
        self.messages: list[TextMessage] = []
        self.connected = False
        self._polyscope: str | None = None
        # Set once the control program reported ready; cleared (with the cause kept) by the first package showing
        # the program ended or the arm safety-stopped.  Motion is refused while a stop cause is kept.
        self._armed = False
        self._stop_cause: str | None = None
        self._ix = self.rtde.index
        self._pick = operator.itemgetter(*(self._ix[n] for n in (
            "actual_TCP_pose", "actual_TCP_speed", "actual_q", "actual_qd", "robot_mode", "safety_mode",
            "runtime_state", "robot_status_bits", "safety_status_bits", self._out_state, self._out_ack,
            self._out_done, self._in_seq_readback)))

    @classmethod
    def from_config(cls, cfg: RobotConfig, tool: ToolConfig | None = None) -> UR5:
        """Build from the rig file's ``[robot]`` (and ``[tool]``) sections."""
        return cls(cfg.host, rtde_port=cfg.rtde_port, dashboard_port=cfg.dashboard_port,
                   secondary_port=cfg.secondary_port, frequency_hz=cfg.rtde_frequency_hz,
                   register_base=cfg.register_base, watchdog_min_hz=cfg.watchdog_min_hz,
                   connect_timeout_s=cfg.connect_timeout_s, stale_cycles=cfg.stale_cycles, power_on=cfg.power_on,
                   tool=tool)

    def __enter__(self) -> UR5:
        self.connect()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # --- connecting --------------------------------------------------------------------------------------------

    def connect(self) -> None:
        """Check the robot over the dashboard, set up RTDE, upload and start the control program.

        :raises RigConnectionError: an interface cannot be reached (the message names the address).
        :raises DeviceFault: the robot is not ready (local control, powered off, protective stop, …).
        """
        self._closing.clear()
        try:
            self.dashboard.connect()
            if not self.dashboard.is_in_remote_control():
                raise DeviceFault(f"UR at {self.host} is in local control: switch the teach pendant to remote "
                                  f"control (Settings > System > Remote Control) before connecting")
            self._polyscope = self.dashboard.polyscope_version()
            self._check_ready()
            self.rtde.connect()
            self._seq = self._initial_seq()
            self._keepalive = threading.Thread(target=self._keepalive_loop, name="ur5-keepalive", daemon=True)
            self._keepalive.start()
            self.script.connect()
            self._start_program()
        except BaseException:
            self._teardown()
            raise
        self.connected = True

    def _check_ready(self) -> None:
        safety = self.dashboard.safety_mode()
        if safety != SafetyMode.NORMAL:
            raise DeviceFault(f"UR at {self.host}: safety mode is {safety.name}; inspect the cause, then recover "
                              f"(recover_protective_stop() or the pendant) before connecting")
        mode = self.dashboard.robot_mode()
        if mode != RobotMode.RUNNING:
            if not self.power_on:
                raise DeviceFault(f"UR at {self.host}: robot mode is {mode.name}; power it on and release the "
                                  f"brakes (or set robot.power_on = true in the rig file, with the arm clear)")
            self.dashboard.power_on_and_release_brakes(timeout_s=max(30.0, self.connect_timeout_s))

    def _initial_seq(self) -> int:
        # Continue from the register's current value so the program never mistakes an old command for a new one.
        pkg = self.rtde.wait_for_package(0, self.connect_timeout_s)
        return int(pkg.row[self._ix[self._in_seq_readback]]) + 1  # type: ignore[arg-type]

    def _start_program(self) -> None:
        """Upload the control program and wait until it reports ready; then motion commands are accepted.

        :raises DeviceFault: it did not start (the message includes the controller's last messages).
        """
        self._armed = False
        with self._cmd_lock:
            self._seq += 1
            self._inputs = [0.0] * len(self._inputs)
            self._inputs[1] = self._seq
            seq = self._seq
        self._send_inputs()
        self._wait(lambda s: int(s.extra.get("seq_readback", -1)) == seq, self.connect_timeout_s,  # type: ignore
                   "the controller did not take the command registers", check_program=False)
        self.messages.clear()
        self.script.send(cp.render(self.layout))
        self._wait(lambda s: s.runtime_state == RuntimeState.PLAYING and s.program_state == cp.STATE_READY
                   and s.extra.get("ack_seq") == seq, self.connect_timeout_s,
                   "the control program did not start", check_program=False)
        self._stop_cause = None
        self._armed = True

    def rearm(self) -> None:
        """Accept motion again after a stop: check the robot is ready, then upload and start the control program.

        Motion stays refused after an operator stop (dashboard ``stop``, the pendant), an RTDE watchdog stop, a
        script error, or a protective, safeguard or emergency stop, until this is called.  Call it once the cause
        has been dealt with and the arm and its surroundings have been checked.  Does nothing while motion is
        accepted (nothing stopped it).

        :raises DeviceFault: the robot is not ready (still safety-stopped, powered off, in local control); the
            message says what to do first.
        :raises RigConnectionError: not connected (call :meth:`connect`, which starts the program).
        """
        if not self.connected:
            raise RigConnectionError(f"UR at {self.host}: not connected; connect() starts the control program")
        if self._armed:
            return
        if not self.dashboard.is_in_remote_control():
            raise DeviceFault(f"UR at {self.host} is in local control: switch the teach pendant to remote control "
                              f"before rearm()")
        self._check_ready()
        self._start_program()
        log.warning("UR at %s: re-armed by the caller (the control program runs again)", self.host)

    @property
    def stop_cause(self) -> str | None:
        """Why motion is refused (the program ended or the arm safety-stopped since it was armed), or None."""
        return self._stop_cause

    # --- state -------------------------------------------------------------------------------------------------

    def _on_package(self, pkg: RTDEPackage) -> None:
        # The receive thread's per-package work (500 Hz): the fields picked by precomputed position in one call,
        # the records built by their fast constructors (the same frozen records), no dict of the package.
        (pose, speed, q, qd, robot_mode, safety_mode, runtime_state, robot_bits, safety_bits, program_state, ack,
         done, readback) = self._pick(pkg.row)
        state = RobotState.fast(pkg.t_mono_ns, pkg.controller_time_s, Pose.fast(*pose), speed, q, qd, robot_mode,
                                safety_mode, runtime_state, robot_bits, safety_bits, program_state,
                                {"ack_seq": ack, "done_seq": done, "seq_readback": readback})
        with self._cond:
            # The refusal and its state under one lock: a waiter woken by its own timeout between the two once read
            # the refusal with the state before it (a protective stop raised while protective_stopped read False).
            if self._armed and (state.runtime_state != RuntimeState.PLAYING
                                or state.safety_mode not in _RUNNING_SAFETY
                                or state.safety_status_bits & _SAFETY_STOP_BITS):
                self._disarm(state)  # before the state is announced: whoever sees it also sees the refusal
            self._latest = state
            self._cond.notify_all()
        for cb in list(self._subscribers):
            try:
                cb(state)
            except Exception:  # a subscriber's bug must not stop the state stream (the safety monitor needs it)
                log.exception("UR5 state subscriber %r failed", cb)

    def _disarm(self, s: RobotState) -> None:
        if s.protective_stopped:
            cause = "the arm is protective-stopped"
        elif s.emergency_stopped:
            cause = f"the arm is emergency-stopped ({_name(SafetyMode, s.safety_mode)})"
        elif s.safety_mode not in _RUNNING_SAFETY or s.safety_status_bits & _SAFETY_STOP_BITS:
            cause = (f"the safety system stopped the arm (safety mode {_name(SafetyMode, s.safety_mode)}, status "
                     f"bits {s.safety_status_bits:#x})")
        else:
            cause = (f"the control program stopped (runtime state {_name(RuntimeState, s.runtime_state)}): an "
                     f"operator stop (dashboard 'stop' or the pendant), the RTDE watchdog (this host's inputs "
                     f"stopped) or a script error ended it")
        self._stop_cause = cause
        self._armed = False  # after the cause: whoever finds it disarmed can say why
        log.warning("UR at %s: %s; motion is refused until rearm()", self.host, cause)

    def _refusal(self, prefix: str) -> str:
        cause = self._stop_cause or "the control program is not running"
        if "protective" in cause:
            todo = "inspect the cause, then call recover_protective_stop() (it unlocks the stop and re-arms)"
        elif "emergency" in cause:
            todo = ("release the emergency stop, power on and release the brakes (pendant or dashboard), check the "
                    "arm, then call rearm()")
        else:
            todo = "find out who or what stopped it, check the arm and its surroundings, then call rearm()"
        return f"UR at {self.host}: {prefix}: {cause}; {todo}{self._last_messages()}"

    def _on_stale(self, stale: bool) -> None:
        with self._cond:
            self._cond.notify_all()
        for cb in list(self._stale_subscribers):
            try:
                cb(stale)
            except Exception:
                log.exception("UR5 stale subscriber %r failed", cb)

    def _on_text(self, msg: TextMessage) -> None:
        self.messages.append(msg)
        del self.messages[:-20]

    def subscribe(self, callback: Callable[[RobotState], None]) -> Callable[[], None]:
        """Call ``callback`` with every state (on the receive thread: keep it short).  Returns an unsubscribe."""
        self._subscribers.append(callback)
        return lambda: self._subscribers.remove(callback) if callback in self._subscribers else None

    def on_stale(self, callback: Callable[[bool], None]) -> Callable[[], None]:
        """Call ``callback(True)`` when the state stream goes stale, ``callback(False)`` when it recovers."""
        self._stale_subscribers.append(callback)
        return lambda: self._stale_subscribers.remove(callback) if callback in self._stale_subscribers else None

    @property
    def controller_version(self) -> tuple[int, int, int, int] | None:
        """The controller software version RTDE reported (major, minor, bugfix, build)."""
        return self.rtde.controller_version

    @property
    def identity(self) -> dict[str, object]:
        """What to record about the arm in a run's metadata."""
        version = self.rtde.controller_version
        return {"controller_version": ".".join(map(str, version)) if version else None,
                "polyscope_version": self._polyscope, "rtde_protocol": self.rtde.protocol_version,
                "rtde_frequency_hz": self.frequency_hz, "register_base": self.layout.register_base,
                "watchdog_min_hz": self.layout.watchdog_hz}

    @property
    def latest_state(self) -> RobotState | None:
        return self._latest

    @property
    def stale(self) -> bool:
        return self.rtde.stale

    @property
    def clock(self) -> DeviceClockFit:
        """Controller time → host monotonic time mapping (offset and drift)."""
        return self.rtde.clock

    @property
    def is_moving(self) -> bool:
        s = self._latest
        if s is None:
            return False
        speed = float(np.linalg.norm(s.tcp_speed[:3])) + float(np.linalg.norm(s.tcp_speed[3:])) * 0.1
        return s.program_state in (cp.STATE_MOVING, cp.STATE_STOPPING) or speed > 1e-5

    @property
    def protective_stopped(self) -> bool:
        s = self._latest
        return s is not None and s.protective_stopped

    @property
    def program_running(self) -> bool:
        s = self._latest
        return s is not None and s.runtime_state == RuntimeState.PLAYING

    def forward_kinematics(self, q: tuple[float, ...] | list[float]) -> Pose:
        """TCP pose (with the tool's offset) from joint angles, UR5 nominal parameters."""
        return self.kinematics.forward(q)

    # --- commands ----------------------------------------------------------------------------------------------

    def _send_inputs(self) -> None:
        ints = [int(self._inputs[0]), int(self._inputs[1])]
        self.rtde.send_inputs([*ints, *(float(v) for v in self._inputs[2:])])

    def _command(self, code: int, args: list[float]) -> int:
        with self._cmd_lock:
            self._seq += 1
            vec = [float(code), float(self._seq), *args]
            vec += [0.0] * (len(self._inputs) - len(vec))
            self._inputs = vec
            seq = self._seq
            self._send_inputs()
        return seq

    def _ensure_ready(self, what: str = "motion") -> RobotState:
        s = self._latest
        if s is None or self.rtde.stale:
            raise RigConnectionError(f"UR at {self.host}: no fresh robot state (RTDE stream stale or down)")
        if not self._armed:
            raise DeviceFault(self._refusal(f"{what} refused"))
        return s

    @staticmethod
    def _check_motion(speed: float, accel: float) -> None:
        if not (0 < speed <= MAX_SPEED_M_S and math.isfinite(speed)):
            raise ConfigError(f"speed = {speed} m/s: allowed > 0 and ≤ {MAX_SPEED_M_S}")
        if not (0 < accel <= MAX_ACCEL_M_S2 and math.isfinite(accel)):
            raise ConfigError(f"acceleration = {accel} m/s²: allowed > 0 and ≤ {MAX_ACCEL_M_S2}")

    def move_linear(self, pose: Pose, speed_m_s: float, accel_m_s2: float, wait: bool = True,
                    timeout: float | None = None) -> MoveResult:
        """Move the TCP in a straight line to ``pose`` (base frame).

        :raises RigTimeoutError: not there within ``timeout`` (default: distance / speed + margin); the arm is
            stopped first.
        :raises DeviceFault: a protective stop or program stop during the move.
        """
        self._check_motion(speed_m_s, accel_m_s2)
        s = self._ensure_ready("move")
        dist = float(np.linalg.norm(pose.position - s.tcp_pose.position))
        r0, r1 = pose_to_matrix(s.tcp_pose)[:3, :3], pose_to_matrix(pose)[:3, :3]
        angle = float(np.arccos(np.clip((np.trace(r0.T @ r1) - 1) / 2, -1.0, 1.0)))
        length = dist if dist > 1e-7 else angle
        t_out = timeout if timeout is not None else motion_timeout(length, speed_m_s, accel_m_s2)
        seq = self._command(cp.CMD_MOVEL, [*pose.as_list(), accel_m_s2, speed_m_s])
        return self._finish(seq, pose, t_out, wait, f"move to {pose.as_list()}")

    def insert(self, depth_m: float, speed_m_s: float, accel_m_s2: float, wait: bool = True,
               timeout: float | None = None) -> MoveResult:
        """Move ``depth_m`` along the tool z axis (the needle) from the current pose at constant speed.

        :raises RigTimeoutError: not done within ``timeout`` (default: depth / speed + margin); the arm is stopped.
        :raises DeviceFault: a protective stop or program stop during the insertion.
        """
        self._check_motion(speed_m_s, accel_m_s2)
        if not (math.isfinite(depth_m) and abs(depth_m) <= 0.5):
            raise ConfigError(f"depth = {depth_m} m: allowed between -0.5 and 0.5")
        s = self._ensure_ready("insertion")
        target = s.tcp_pose.along_tool_z(depth_m)
        t_out = timeout if timeout is not None else motion_timeout(abs(depth_m), speed_m_s, accel_m_s2)
        seq = self._command(cp.CMD_INSERT, [depth_m, 0.0, 0.0, 0.0, 0.0, 0.0, accel_m_s2, speed_m_s])
        return self._finish(seq, target, t_out, wait, f"insertion of {depth_m * 1000:.1f} mm")

    def _finish(self, seq: int, target: Pose | None, t_out: float, wait: bool, what: str) -> MoveResult:
        t0 = time.monotonic()
        if not wait:
            return MoveResult(seq, target, 0.0, t_out)
        state = self.wait_motion_done(t_out, seq=seq, what=what)
        reached = target is not None and float(np.linalg.norm(state.tcp_pose.position - target.position)) < 1e-4
        return MoveResult(seq, target, time.monotonic() - t0, t_out, reached)

    def stop(self, decel_m_s2: float = DEFAULT_STOP_DECEL) -> None:
        """Decelerate the arm to rest.  Safe from any thread; returns at once (does not wait for rest).

        Writes the stop command to the RTDE registers; when RTDE is down, the dashboard's ``stop`` stops the
        program (and so the arm) instead.
        """
        decel = decel_m_s2 if math.isfinite(decel_m_s2) and decel_m_s2 > 0 else DEFAULT_STOP_DECEL
        try:
            self._command(cp.CMD_STOP, [0.0] * 6 + [decel, 0.0])
        except RigError as err:
            log.error("UR at %s: stop over RTDE failed (%s); stopping through the dashboard", self.host, err)
        else:
            if not self.rtde.stale:
                return
            # Written, but the stream is silent: we cannot see the program take it.  Stop the program through the
            # dashboard as well, on a thread of its own so this call still returns at once.
            log.error("UR at %s: RTDE stream stale while stopping; also stopping through the dashboard", self.host)
            threading.Thread(target=self._dashboard_stop_quietly, name="ur5-dashboard-stop", daemon=True).start()
            return
        try:
            self.dashboard.stop()
        except RigError as err:
            raise RigConnectionError(f"UR at {self.host}: cannot stop the arm: RTDE and dashboard both failed "
                                     f"({err}); use the pendant's stop") from err

    def _dashboard_stop_quietly(self) -> None:
        try:
            self.dashboard.stop()
        except RigError as err:
            log.error("UR at %s: dashboard stop failed too (%s); use the pendant's stop", self.host, err)

    def motion_done(self, seq: int | None = None) -> bool:
        """True once the last (or the given) command has completed and the program is ready for the next."""
        s, target = self._latest, self._seq if seq is None else seq
        return s is not None and int(s.extra.get("done_seq", -1)) >= target and s.program_state == cp.STATE_READY  # type: ignore

    def wait_motion_done(self, timeout: float, *, seq: int | None = None, what: str = "motion") -> RobotState:
        """Wait until the last (or the given) command has completed.

        :raises RigTimeoutError: not done within ``timeout``; the arm is stopped first.
        :raises DeviceFault: a protective stop, e-stop or program stop during the wait.
        """
        target = self._seq if seq is None else seq

        def done(s: RobotState) -> bool:
            return int(s.extra.get("done_seq", -1)) >= target and s.program_state == cp.STATE_READY  # type: ignore

        try:
            return self._wait(done, timeout, f"{what} did not finish")
        except RigTimeoutError:
            self.stop()
            raise

    def _wait(self, pred: Callable[[RobotState], bool], timeout: float, what: str,
              check_program: bool = True, check_safety: bool = True) -> RobotState:
        if self.rtde.on_receive_thread():
            # The state this wait needs arrives on this very thread: it would hang until the timeout.
            raise RigError("UR5: cannot wait for motion inside a state callback (it runs on the RTDE receive "
                           "thread); call stop() there, and wait from another thread")
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                s = self._latest
                if s is not None and check_safety:
                    if s.protective_stopped:
                        raise DeviceFault(f"UR at {self.host}: protective stop ({what}); inspect the cause, then "
                                          f"recover_protective_stop(){self._last_messages()}")
                    if s.emergency_stopped:
                        raise DeviceFault(f"UR at {self.host}: emergency stop ({what}){self._last_messages()}")
                if s is not None:
                    if pred(s):
                        return s
                    if check_program and self._stop_cause is not None:
                        raise DeviceFault(self._refusal(what))
                    if check_program and s.runtime_state != RuntimeState.PLAYING:
                        raise DeviceFault(f"UR at {self.host}: the control program stopped ({what}); the RTDE "
                                          f"watchdog or a dashboard stop ended it{self._last_messages()}")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise RigTimeoutError(f"UR at {self.host}: {what} within {timeout:.1f} s"
                                          f"{self._last_messages()}")
                self._cond.wait(min(left, 0.1))

    def _last_messages(self) -> str:
        msgs = [m.message for m in self.messages[-3:]] + list(self.script.messages)[-2:]
        return ("; controller said: " + " | ".join(msgs)) if msgs else ""

    # --- protective stop ---------------------------------------------------------------------------------------

    def recover_protective_stop(self, timeout: float = 15.0) -> None:
        """Close the safety popup, unlock the protective stop (the controller allows it 5 s after the stop), and
        re-arm (:meth:`rearm`: the control program starts again).  Inspect the cause first!

        :raises RigTimeoutError: still locked after ``timeout``.
        """
        deadline = time.monotonic() + timeout
        safety = self.dashboard.safety_mode()
        if safety in (SafetyMode.ROBOT_EMERGENCY_STOP, SafetyMode.SYSTEM_EMERGENCY_STOP):
            raise DeviceFault(f"UR at {self.host}: {safety.name}: an emergency stop is not a protective stop; release "
                              f"the e-stop button, power on and release the brakes, then connect again")
        with contextlib.suppress(DeviceFault):
            self.dashboard.close_safety_popup()
        while self.dashboard.safety_mode() == SafetyMode.PROTECTIVE_STOP:
            try:
                self.dashboard.unlock_protective_stop()
            except DeviceFault as err:
                if time.monotonic() > deadline:
                    raise RigTimeoutError(f"UR at {self.host}: protective stop not released within {timeout} s "
                                          f"({err})") from err
                time.sleep(0.25)  # the controller refuses for 5 s after the stop: poll, there is no event
        self._wait(lambda s: not s.protective_stopped, max(1.0, deadline - time.monotonic()),
                   "protective stop release not seen on RTDE", check_program=False, check_safety=False)
        self.rearm()

    # --- closing -----------------------------------------------------------------------------------------------

    def _keepalive_loop(self) -> None:
        # Feed the program's watchdog well above its minimum rate.
        period = 1.0 / min(self.frequency_hz, max(4 * self.layout.watchdog_hz, 25.0))
        next_t = time.monotonic()
        while not self._closing.is_set():
            with self._cmd_lock, contextlib.suppress(RigConnectionError):
                self._send_inputs()
            next_t += period
            self._closing.wait(max(0.0, next_t - time.monotonic()))

    def close(self) -> None:
        """Stop motion, end the control program, and close every connection."""
        self._armed = False  # our own halt is not a stop to report
        if self.connected and self._latest is not None and self.program_running:
            try:
                seq = self._command(cp.CMD_HALT, [0.0] * 6 + [DEFAULT_STOP_DECEL, 0.0])
                self._wait(lambda s: int(s.extra.get("done_seq", -1)) >= seq  # type: ignore[call-overload]
                           or s.runtime_state != RuntimeState.PLAYING, 5.0, "halt", check_program=False)
            except RigError as err:
                log.warning("UR at %s: clean halt failed (%s); stopping through the dashboard", self.host, err)
                with contextlib.suppress(RigError):
                    self.dashboard.stop()
        self._teardown()

    def _teardown(self) -> None:
        self._closing.set()
        if self._keepalive is not None:
            self._keepalive.join(timeout=2)
            self._keepalive = None
        self.rtde.close()
        self.script.close()
        self.dashboard.close()
        self.connected = False


def _name(enum: type[RuntimeState] | type[SafetyMode], value: int) -> str:
    try:
        return enum(value).name
    except ValueError:
        return str(value)
