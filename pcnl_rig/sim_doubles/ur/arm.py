"""The simulated arm and controller state: modes, motion, registers, the running program, watchdog, safety.

No sockets here: the servers and the control loop (``controller.py``) call into one :class:`SimArm`, always holding
its lock, so every cycle sees one consistent state.
"""

from __future__ import annotations

import threading
from collections import deque
from typing import Any, Protocol

import numpy as np

from pcnl_rig.drivers.ur.kinematics import UR5_HOME_Q, UR5Kinematics, fast_rotvec, pose_to_matrix
from pcnl_rig.drivers.ur.modes import (
    ROBOT_POWER_ON,
    ROBOT_PROGRAM_RUNNING,
    SAFETY_ESTOPPED,
    SAFETY_NORMAL,
    SAFETY_PROTECTIVE_STOPPED,
    SAFETY_ROBOT_ESTOP,
    SAFETY_STOPPED_DUE_TO_SAFETY,
    RobotMode,
    RuntimeState,
    SafetyMode,
)
from pcnl_rig.drivers.ur.rtde_codec import LEVEL_ERROR, LEVEL_INFO, LEVEL_WARNING, TextMessage
from pcnl_rig.records import Pose
from pcnl_rig.sim_doubles.ur.motion import JointMove, JointVelocityRamp, LinearMove, Segment, ServoJ, VelocityRamp
from pcnl_rig.sim_doubles.ur.primary_messages import robot_text_message, runtime_exception_message
from pcnl_rig.sim_doubles.ur.world import FreeSpace, MotionWorld

#: A protective stop can be unlocked only this long after it happened (as the real controller insists).
UNLOCK_DELAY_S = 5.0


class Program(Protocol):
    """A program the controller runs: stepped once per control cycle."""

    name: str

    def step(self, arm: SimArm, t: float) -> bool:
        """Advance one cycle; return False when the program has ended by itself."""


class SimArm:
    """State of the simulated UR5 and its controller.

    :param world: told the TCP pose every cycle; asked the contact force.
    :param initial_pose: TCP pose at start (reached by inverse kinematics from the home configuration).
    :param tcp_offset: flange → TCP, as in the controller installation.
    :param protective_stop_force_n: contact force that triggers a protective stop.
    :param powered: start powered with brakes released (RUNNING) rather than POWER_OFF.
    :param period_s: the control cycle (controller time between two steps when none is skipped).
    """

    def __init__(self, world: MotionWorld | None, initial_pose: Pose, tcp_offset: tuple[float, ...],
                 protective_stop_force_n: float = 150.0, powered: bool = True, period_s: float = 0.008) -> None:
        self.period_s = period_s
        self.lock = threading.RLock()
        self.world: MotionWorld = world if world is not None else FreeSpace()
        self.kin = UR5Kinematics(tcp_offset)
        self.q = self.kin.inverse(initial_pose, UR5_HOME_Q)
        self.qd: tuple[float, ...] = (0.0,) * 6
        tcp = self.kin.forward_matrix(self.q)
        self.pos = tcp[:3, 3].copy()
        self.rot = tcp[:3, :3].copy()
        self.speed = np.zeros(6)
        self.segment: Segment | None = None
        self.seg_t0 = 0.0
        self.t = 0.0
        #: Controller time of the motion state above (a segment starts from it).
        self.state_t = 0.0
        #: Joint positions of the last cycles, newest last (``get_actual_joint_positions_history``).
        self.q_history: deque[tuple[float, ...]] = deque([self.q], maxlen=1000)
        self.protective_stop_force_n = protective_stop_force_n
        self.program_stop_decel = 2.0
        self.safety_stop_decel = 5.0
        self.robot_mode = RobotMode.RUNNING if powered else RobotMode.POWER_OFF
        self.safety_mode = SafetyMode.NORMAL
        self.program: Program | None = None
        #: ``sec`` programs running beside the program (each must finish within one cycle).
        self.secondary_programs: list[Program] = []
        self.paused = False
        self.loaded_urp: str | None = None
        self.input_ints = [0] * 48
        self.input_doubles = [0.0] * 48
        self.input_bits = [False] * 128
        self.output_ints = [0] * 48
        self.output_doubles = [0.0] * 48
        self.output_bits = [False] * 128
        self.digital_out = [False] * 8
        self.tool_digital_out = [False] * 2
        #: Settings programs make that the double keeps but does not simulate (force-mode damping, gravity, …).
        self.settings: dict[str, object] = {}
        self.payload: dict[str, Any] = {"mass": 0.0, "cog": [0.0, 0.0, 0.0], "inertia": [0.0] * 6}
        self.input_updated: dict[str, float] = {}
        self.watchdog: tuple[str, float, str] | None = None
        self.protective_stop_t: float | None = None
        self.popup_open = False
        self.messages: deque[TextMessage] = deque(maxlen=100)
        #: Primary-protocol robot messages for the primary and secondary interfaces' clients.
        self.robot_messages: deque[bytes] = deque(maxlen=500)
        self._pending_modes: list[tuple[float, RobotMode]] = []
        self.force_n = 0.0
        self._q_old: tuple[float, ...] | None = None
        self._pose: Pose | None = None
        #: Why the last program was stopped from outside (watchdog, dashboard stop, protective stop, …).
        self.last_stop_reason: str | None = None
        #: When it was stopped (controller time, s): tests time the watchdog on the controller's clock with it.
        self.last_stop_t: float | None = None
        #: How long the watched input had gone without an update when the RTDE watchdog last fired (controller s;
        #: the double's own stalls forgiven).
        self.watchdog_silence_s: float | None = None

    # --- what the outputs report -------------------------------------------------------------------------------

    @property
    def runtime_state(self) -> RuntimeState:
        if self.program is None:
            return RuntimeState.STOPPED
        return RuntimeState.PAUSED if self.paused else RuntimeState.PLAYING

    @property
    def robot_status_bits(self) -> int:
        bits = ROBOT_POWER_ON if self.robot_mode >= RobotMode.POWER_ON else 0
        if self.program is not None and not self.paused:
            bits |= ROBOT_PROGRAM_RUNNING
        return bits

    @property
    def safety_status_bits(self) -> int:
        if self.safety_mode == SafetyMode.NORMAL:
            return SAFETY_NORMAL
        if self.safety_mode == SafetyMode.PROTECTIVE_STOP:
            return SAFETY_PROTECTIVE_STOPPED | SAFETY_STOPPED_DUE_TO_SAFETY
        if self.safety_mode == SafetyMode.ROBOT_EMERGENCY_STOP:
            return SAFETY_ROBOT_ESTOP | SAFETY_ESTOPPED | SAFETY_STOPPED_DUE_TO_SAFETY
        return SAFETY_STOPPED_DUE_TO_SAFETY

    @property
    def pose(self) -> Pose:
        # Cached between motion steps: converting the rotation costs more than everything else in an idle cycle.
        if self._pose is None:
            rv = fast_rotvec(self.rot)
            self._pose = Pose(float(self.pos[0]), float(self.pos[1]), float(self.pos[2]),
                              float(rv[0]), float(rv[1]), float(rv[2]))
        return self._pose

    @property
    def moving(self) -> bool:
        return self.segment is not None

    @property
    def can_move(self) -> bool:
        return self.robot_mode == RobotMode.RUNNING and self.safety_mode == SafetyMode.NORMAL

    def say(self, text: str, level: int = LEVEL_INFO, source: str = "Controller") -> None:
        """Queue a text message for RTDE clients (sent after their START, never during setup)."""
        self.messages.append(TextMessage(text, source, level))

    def robot_text(self, text: str) -> None:
        """``textmsg``: a robot text message to the primary and secondary interfaces' clients, and an RTDE text."""
        self.robot_messages.append(robot_text_message(text, int(self.t * 1000)))
        self.say(text, LEVEL_INFO, "URScript")

    def script_error(self, kind: str, text: str, line: int, column: int) -> None:
        """A compile error or runtime exception: on the primary/secondary streams and as an RTDE error."""
        where = f" at line {line}, column {column}" if line else ""
        self.robot_messages.append(runtime_exception_message(line, column, f"{kind}: {text}", int(self.t * 1000)))
        self.say(f"{kind}{where}: {text}", LEVEL_ERROR, "URScript")

    def arm_watchdog(self, variable: str, min_hz: float, action: str) -> None:
        """``rtde_set_watchdog``: arming counts as an update, so the host gets one period from now."""
        self.watchdog = (variable, min_hz, action)
        self.input_updated[variable] = self.t

    def pause(self, why: str) -> None:
        if self.program is not None:
            self.paused = True
            self.last_stop_reason = why
            self.stopl(self.program_stop_decel)

    def target_pose(self) -> Pose:
        """Where the current motion ends (the current pose when there is none or it has no end)."""
        seg = self.segment
        if isinstance(seg, LinearMove):
            s = seg.sample(seg.duration)
            return Pose.from_seq([*s.position, *fast_rotvec(s.rotation)])
        if isinstance(seg, JointMove | ServoJ):
            return self.kin.forward(seg.sample(seg.duration).q or self.q)
        return self.pose

    # --- motion commands (from programs) -----------------------------------------------------------------------

    def movel(self, target: Pose, a: float, v: float) -> Segment:
        """Start a straight line to ``target``.

        :raises RigError: the target is out of reach.
        """
        self.kin.inverse(target, self.q)
        t1 = pose_to_matrix(target)
        return self._start(LinearMove(self.pos.copy(), self.rot.copy(), t1[:3, 3].copy(), t1[:3, :3].copy(), a, v,
                                      self.speed.copy()))

    def set_tcp(self, offset: tuple[float, ...]) -> None:
        """``set_tcp``: the flange stays where it is; the reported TCP moves to the new offset."""
        self.kin = UR5Kinematics(offset)
        tcp = self.kin.forward_matrix(self.q)
        self.pos = tcp[:3, 3].copy()
        self.rot = tcp[:3, :3].copy()
        self._pose = None

    def movej(self, q: tuple[float, ...], a: float, v: float) -> Segment:
        return self._start(JointMove(self.kin, self.q, q, a, v))

    def speedl(self, xd: tuple[float, ...], a: float) -> VelocityRamp:
        seg = VelocityRamp(self.pos.copy(), self.rot.copy(), self.speed.copy(), np.asarray(xd, float), a)
        self._start(seg)
        return seg

    def speedj(self, qd: tuple[float, ...], a: float) -> JointVelocityRamp:
        seg = JointVelocityRamp(self.kin, self.q, self.qd, qd, a)
        self._start(seg)
        return seg

    def stopl(self, a: float) -> Segment | None:
        """Decelerate the tool to rest; None when it already is."""
        if self.segment is None and not np.any(self.speed):
            return None
        return self._start(VelocityRamp(self.pos.copy(), self.rot.copy(), self.speed.copy(), np.zeros(6), a))

    def stopj(self, a: float) -> Segment | None:
        """Decelerate the joints to rest; None when they already are."""
        if self.segment is None and not any(self.qd):
            return None
        return self._start(JointVelocityRamp(self.kin, self.q, self.qd, (0.0,) * 6, a))

    def servoj(self, q: tuple[float, ...], t: float) -> Segment:
        return self._start(ServoJ(self.kin, self.q, q, t))

    def _start(self, seg: Segment) -> Segment:
        # From the state last sampled, and at most one cycle before this one: the first sample of the new motion is
        # this cycle's.  After skipped cycles (the double held off the CPU) the last state is older than that, but
        # the command that starts the motion was read in this cycle and may have arrived during the skip: started
        # from the last state, the motion would be sampled a whole skip in, and the states would show the arm moving
        # before it was commanded (a 128 ms hold once carried a 160 mm/s insertion 15 mm in one cycle, through the
        # gel surface).  Segments already running when cycles are skipped go on through the skip, as an arm does.
        self.segment = seg
        self.seg_t0 = max(self.state_t, self.t - self.period_s)
        return seg

    # --- program control ---------------------------------------------------------------------------------------

    def run_program(self, program: Program) -> bool:
        """Start ``program`` (a new program replaces the running one, as on the robot)."""
        if not self.can_move:
            self.say(f"Program {program.name} not started: robot is {self.robot_mode.name}, "
                     f"safety {self.safety_mode.name}", LEVEL_ERROR)
            return False
        if self.program is not None:
            self.stop_program("replaced by a new program")
        self.program = program
        self.paused = False
        self.last_stop_reason = None
        return True

    def run_secondary(self, program: Program) -> None:
        """Start a ``sec`` program beside the running one."""
        self.secondary_programs.append(program)

    def stop_program(self, why: str, decel: float | None = None) -> None:
        """Stop the running program: the watchdog goes with it and the arm decelerates."""
        if self.program is not None:
            self.say(f"Program {self.program.name} stopped: {why}", LEVEL_INFO)
            self.last_stop_reason = why
            self.last_stop_t = self.t
        self.program = None
        self.paused = False
        self.watchdog = None
        if self.moving or np.any(self.speed):
            self.stopl(decel if decel is not None else self.program_stop_decel)

    def protective_stop(self, why: str, at_s: float | None = None) -> None:
        """:param at_s: the controller time of the stop (default: the last step's)."""
        if self.safety_mode == SafetyMode.PROTECTIVE_STOP:
            return
        self.say(f"Protective stop: {why}", LEVEL_ERROR, "Safety")
        self.stop_program("protective stop", self.safety_stop_decel)
        self.safety_mode = SafetyMode.PROTECTIVE_STOP
        self.protective_stop_t = self.t if at_s is None else at_s
        self.popup_open = True

    def emergency_stop(self) -> None:
        self.say("Robot emergency stop pressed", LEVEL_ERROR, "Safety")
        self.stop_program("emergency stop", self.safety_stop_decel)
        self.safety_mode = SafetyMode.ROBOT_EMERGENCY_STOP
        self.popup_open = True

    def release_emergency_stop(self) -> None:
        """The e-stop button is twisted out: the arm stays powered off until powered on again."""
        if self.safety_mode == SafetyMode.ROBOT_EMERGENCY_STOP:
            self.safety_mode = SafetyMode.NORMAL
            self.robot_mode = RobotMode.POWER_OFF

    def unlock_protective_stop(self) -> bool:
        """True when released; False when refused (less than 5 s after the stop)."""
        if self.safety_mode != SafetyMode.PROTECTIVE_STOP:
            return True
        assert self.protective_stop_t is not None
        if self.t - self.protective_stop_t < UNLOCK_DELAY_S:
            return False
        self.safety_mode = SafetyMode.NORMAL
        self.popup_open = False
        return True

    def set_mode_later(self, delay_s: float, mode: RobotMode) -> None:
        self._pending_modes.append((self.t + delay_s, mode))

    def power_off(self) -> None:
        self.stop_program("power off", self.safety_stop_decel)
        self._pending_modes.clear()
        self.robot_mode = RobotMode.POWER_OFF

    # --- one control cycle -------------------------------------------------------------------------------------

    def write_inputs(self, names: tuple[str, ...], values: tuple[object, ...]) -> None:
        """An RTDE client's input package: store the values and note the update time (the watchdog's food)."""
        for name, value in zip(names, values, strict=True):
            self.input_updated[name] = self.t
            if name.startswith("input_int_register_"):
                self.input_ints[int(name[19:])] = int(value)  # type: ignore[call-overload]
            elif name.startswith("input_double_register_"):
                self.input_doubles[int(name[22:])] = float(value)  # type: ignore[arg-type]
            elif name.startswith("input_bit_register_"):
                self.input_bits[int(name[19:])] = bool(value)

    def forgive(self, seconds: float) -> None:
        """Move every input's last-update time forward by ``seconds`` (the double's own stall)."""
        for name in self.input_updated:
            self.input_updated[name] += seconds

    def step(self, t: float, t_mono_ns: int) -> None:
        """Advance the controller to time ``t`` (s since start)."""
        dt = t - self.t
        self.t = t
        if self._pending_modes and self._pending_modes[0][0] <= t:
            self.robot_mode = self._pending_modes.pop(0)[1]
        self._check_watchdog()
        if self.program is not None and not self.paused and not self.program.step(self, t):
            # The program ended (or failed): its watchdog goes with it, and the arm comes to rest.
            self.program = None
            self.watchdog = None
            if self.moving or np.any(self.speed):
                self.stopl(self.program_stop_decel)
        if self.secondary_programs:
            self.secondary_programs = [p for p in self.secondary_programs if p.step(self, t)]
        self._step_motion(t, dt)
        self.q_history.append(self.q)
        self.world.set_tcp(t_mono_ns, self.pose, tuple(float(v) for v in self.speed))
        self.force_n = float(self.world.tool_force_n())
        if self.force_n > self.protective_stop_force_n and self.safety_mode == SafetyMode.NORMAL:
            self.protective_stop(f"tool force {self.force_n:.1f} N exceeds the limit of "
                                 f"{self.protective_stop_force_n:.1f} N")

    def _check_watchdog(self) -> None:
        if self.watchdog is None or self.program is None:
            return
        name, min_hz, action = self.watchdog
        last = self.input_updated.get(name, -1e9)
        if self.t - last > 1.0 / min_hz:
            if action == "ignore":
                return
            self.watchdog_silence_s = self.t - last
            self.say(f"RTDE input watchdog: {name} not updated at {min_hz} Hz; program {action}ped", LEVEL_WARNING,
                     "RTDE")
            if action == "pause":
                self.paused = True
                self.stopl(self.program_stop_decel)
            else:
                self.stop_program("RTDE watchdog")

    def _step_motion(self, t: float, dt: float) -> None:
        seg = self.segment
        self.state_t = t
        if seg is None:
            self._q_old = None
            self.speed = np.zeros(6)
            self.qd = (0.0,) * 6
            return
        s = seg.sample(t - self.seg_t0)
        prev_q = self.q
        prev_pos = self.pos
        self.pos = s.position
        self.rot = s.rotation
        self._pose = None
        if s.q is not None:
            self.q = s.q
        else:
            target = np.eye(4)
            target[:3, :3] = self.rot
            target[:3, 3] = self.pos
            # Extrapolate last cycle's joint step: the first guess is then off by second-order terms only.
            old = self._q_old if self._q_old is not None else prev_q
            seed = [2 * a - b for a, b in zip(prev_q, old, strict=True)]
            self.q = self.kin.track(target, seed)
        dt = max(dt, 1e-9)
        self.qd = tuple((a - b) / dt for a, b in zip(self.q, prev_q, strict=True))
        self._q_old = prev_q
        if s.q is not None:
            self.speed = np.concatenate([(self.pos - prev_pos) / dt, np.zeros(3)])
        else:
            self.speed = s.speed
        if s.done:  # every segment ends at rest
            self.segment = None
            self.speed = np.zeros(6)
            self.qd = (0.0,) * 6
