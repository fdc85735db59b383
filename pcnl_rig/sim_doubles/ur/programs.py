"""Programs the controller double runs: the pcnl-rig control program (natively) and one-line URScript commands.

The double does not interpret URScript in general.  It recognises the control program the driver uploads and runs
its register protocol natively — the same protocol, read from the same constants, as ``control_program.script`` —
and it interprets single-line ``movel``, ``movej``, ``speedl``, ``stopl`` and ``textmsg``.  Anything else is
rejected with an error text message, as a real controller rejects a script it cannot compile.
"""

from __future__ import annotations

import ast
import re
from collections.abc import Callable

import numpy as np

from pcnl_rig.drivers.ur import control_program as cp
from pcnl_rig.drivers.ur.kinematics import matrix_to_pose, pose_to_matrix
from pcnl_rig.drivers.ur.rtde_codec import LEVEL_INFO
from pcnl_rig.records import Pose
from pcnl_rig.sim_doubles.ur.arm import SimArm


class ControlProgram:
    """Native twin of ``control_program.script``."""

    name = cp.PROGRAM_NAME

    def __init__(self, layout: cp.ProgramLayout) -> None:
        self.layout = layout
        self.started = False
        self.last_seq = 0
        self.move_seq: int | None = None
        self.stop_seq: int | None = None

    def _start(self, arm: SimArm) -> None:
        b = self.layout.register_base
        if self.layout.tcp_offset is not None:
            arm.set_tcp(self.layout.tcp_offset)
        arm.watchdog = (self.layout.watchdog_variable, self.layout.watchdog_hz, "stop")
        # Arming counts as an update: the host gets one watchdog period from the program start.
        arm.input_updated[self.layout.watchdog_variable] = arm.t
        self.last_seq = arm.input_ints[b + 1]
        arm.output_ints[b + 1] = self.last_seq
        arm.output_ints[b + 2] = self.last_seq
        arm.output_ints[b] = cp.STATE_READY
        arm.say("pcnl-rig control program ready", LEVEL_INFO, "URScript")
        self.started = True

    def step(self, arm: SimArm, t: float) -> bool:
        b = self.layout.register_base
        if not self.started:
            self._start(arm)
        out = arm.output_ints
        if self.stop_seq is not None:  # stopl blocks the program's main loop until the arm has stopped
            if arm.moving:
                return True
            out[b + 2] = self.stop_seq
            if out[b] == cp.STATE_HALTED:
                return False
            out[b] = cp.STATE_READY
            self.stop_seq = None
        if self.move_seq is not None and not arm.moving:
            out[b + 2] = self.move_seq
            out[b] = cp.STATE_READY
            self.move_seq = None
        seq = arm.input_ints[b + 1]
        if seq == self.last_seq:
            return True
        self.last_seq = seq
        cmd = arm.input_ints[b]
        d = arm.input_doubles
        self.move_seq = None  # "kill thrd": a new command ends a move in progress
        out[b + 1] = seq
        if cmd in (cp.CMD_MOVEL, cp.CMD_INSERT):
            if cmd == cp.CMD_MOVEL:
                target = Pose.from_seq(d[b:b + 6])
            else:
                tool = pose_to_matrix(arm.pose) @ pose_to_matrix((0.0, 0.0, d[b], 0.0, 0.0, 0.0))
                target = matrix_to_pose(tool)
            arm.movel(target, d[b + 6], d[b + 7])
            self.move_seq = seq
            out[b] = cp.STATE_MOVING
        elif cmd in (cp.CMD_STOP, cp.CMD_HALT):
            arm.stopl(d[b + 6])
            self.stop_seq = seq
            out[b] = cp.STATE_STOPPING if cmd == cp.CMD_STOP else cp.STATE_HALTED
        return True


class MotionCommand:
    """A one-line script: runs one motion, then the program ends (and the arm stops, as at a program's end)."""

    def __init__(self, name: str, start: Callable[[SimArm], None], stop_decel: float,
                 stop_after_s: float | None = None) -> None:
        self.name = name
        self._start_motion = start
        self._stop_decel = stop_decel
        self._stop_after = stop_after_s
        self._started = False
        self._t0 = 0.0

    def step(self, arm: SimArm, t: float) -> bool:
        if not self._started:
            self._started = True
            self._t0 = t
            self._start_motion(arm)
            return True
        if self._stop_after is not None and t - self._t0 >= self._stop_after:
            # speedl returns after its time; the program then ends and the arm decelerates.
            self._stop_after = None
            arm.stopl(self._stop_decel)
            return True
        if arm.moving:
            return True
        if np.any(arm.speed):
            arm.stopl(self._stop_decel)
            return True
        return False


_CALL_RE = re.compile(r"^\s*([a-z_]+)\((.*)\)\s*$", re.S)
_SIMPLE = {"movel", "movej", "speedl", "stopl", "textmsg"}


class ScriptError(ValueError):
    """The double cannot run this script (a real controller would fail to compile it)."""


def _parse_args(text: str) -> tuple[list[object], dict[str, object]]:
    # URScript pose literals p[...] become lists; keyword arguments follow Python syntax.
    src = re.sub(r"\bp\[", "[", text)
    try:
        call = ast.parse(f"f({src})", mode="eval").body
        assert isinstance(call, ast.Call)
        args = [ast.literal_eval(a) for a in call.args]
        kwargs = {k.arg: ast.literal_eval(k.value) for k in call.keywords if k.arg}
    except (SyntaxError, ValueError, AssertionError) as err:
        raise ScriptError(f"cannot parse arguments '{text}'") from err
    return args, kwargs


def _arg(args: list[object], kwargs: dict[str, object], i: int, name: str, default: float | None) -> object:
    if len(args) > i:
        return args[i]
    if name in kwargs:
        return kwargs[name]
    if default is None:
        raise ScriptError(f"missing argument '{name}'")
    return default


def _vec6(value: object, what: str) -> tuple[float, ...]:
    if not isinstance(value, list | tuple) or len(value) != 6:
        raise ScriptError(f"{what} needs 6 numbers")
    return tuple(float(v) for v in value)


def parse_one_line(line: str, arm: SimArm) -> MotionCommand | None:
    """A program for one supported command line, or None for ``textmsg`` (logged at once).

    :raises ScriptError: anything the double does not support.
    """
    m = _CALL_RE.match(line)
    if not m or m.group(1) not in _SIMPLE:
        raise ScriptError(f"unsupported script: '{line.strip()[:80]}'")
    name, args, kwargs = m.group(1), *_parse_args(m.group(2))
    if name == "textmsg":
        arm.say(" ".join(str(a) for a in args), LEVEL_INFO, "URScript")
        return None
    if name == "stopl":
        a = float(_arg(args, kwargs, 0, "a", None))  # type: ignore[arg-type]
        return MotionCommand("stopl", lambda arm: arm.stopl(a), a)
    if name == "movel":
        pose = Pose.from_seq(_vec6(_arg(args, kwargs, 0, "pose", None), "movel pose"))
        a = float(_arg(args, kwargs, 1, "a", 1.2))  # type: ignore[arg-type]
        v = float(_arg(args, kwargs, 2, "v", 0.25))  # type: ignore[arg-type]
        return MotionCommand("movel", lambda arm: arm.movel(pose, a, v), a)
    if name == "movej":
        target = _vec6(_arg(args, kwargs, 0, "q", None), "movej target")
        a = float(_arg(args, kwargs, 1, "a", 1.4))  # type: ignore[arg-type]
        v = float(_arg(args, kwargs, 2, "v", 1.05))  # type: ignore[arg-type]
        is_pose = line.split("(", 1)[1].lstrip().startswith("p[")
        q = arm.kin.inverse(Pose.from_seq(target), arm.q) if is_pose else target
        return MotionCommand("movej", lambda arm: arm.movej(q, a, v), a)
    xd = _vec6(_arg(args, kwargs, 0, "xd", None), "speedl speed")
    a = float(_arg(args, kwargs, 1, "a", None))  # type: ignore[arg-type]
    t = float(_arg(args, kwargs, 2, "t", 0.0))  # type: ignore[arg-type]
    return MotionCommand("speedl", lambda arm: arm.speedl(xd, a, t), a, stop_after_s=t)
