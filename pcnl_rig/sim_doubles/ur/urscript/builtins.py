"""URScript built-in functions, mapped onto the simulated arm (``SimArm``) and its RTDE registers.

Each builtin is registered with its parameter names (as the script manual names them, so keyword arguments work);
optional arguments that were not given arrive as None and take their default here.  Builtins that take physical
time are generators: they start the motion and yield what the thread waits for (see ``runtime.py``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from pcnl_rig.drivers.ur.kinematics import UR5Kinematics, fast_rotvec, matrix_to_pose, pose_to_matrix
from pcnl_rig.drivers.ur.rtde_variables import INPUT_VARIABLES
from pcnl_rig.errors import RigError
from pcnl_rig.records import Pose, rotvec_to_matrix
from pcnl_rig.sim_doubles.ur.urscript.errors import ScriptRuntimeError
from pcnl_rig.sim_doubles.ur.urscript.values import URPose, as_bool, is_number, num, to_str, type_name, vec
from pcnl_rig.sim_doubles.ur.urscript.waits import SYNC, MotionDone, RampDone, Sampled, Until

if TYPE_CHECKING:
    from pcnl_rig.sim_doubles.ur.urscript.runtime import ScriptProgram

@dataclass(frozen=True, slots=True)
class Builtin:
    fn: Callable[..., Any]
    params: tuple[str, ...]
    required: int
    timed: bool


BUILTINS: dict[str, Builtin] = {}
#: Builtins that move the arm or take physical time: refused in secondary programs.
MOTION: frozenset[str] = frozenset()
_motion: set[str] = set()


def builtin(name: str, *params: str, required: int | None = None,
            timed: bool = False) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    def register(fn: Callable[..., Any]) -> Callable[..., Any]:
        BUILTINS[name] = Builtin(fn, params, len(params) if required is None else required, timed)
        if timed:
            _motion.add(name)
        return fn
    return register


def _opt(v: Any, default: Any) -> Any:
    return default if v is None else v


def _pose(v: Any, what: str) -> Pose:
    return Pose.from_seq(vec(v, 6, what))


def _urpose(p: Pose | np.ndarray | list[float] | tuple[float, ...]) -> URPose:
    values = p.as_list() if isinstance(p, Pose) else list(p)
    return URPose(float(x) for x in values)


def _positive(v: Any, default: float, what: str) -> float:
    x = float(num(_opt(v, default), what))
    if not (x > 0 and math.isfinite(x)):
        raise ScriptRuntimeError(f"{what} must be > 0, got {to_str(v)}")
    return x


def _check_reach(fn: Callable[[], Any], what: str) -> Any:
    try:
        return fn()
    except RigError as err:
        raise ScriptRuntimeError(f"{what}: {err}") from None


# --- motion ----------------------------------------------------------------------------------------------------

def _timed_profile(length: float, t: float) -> tuple[float, float]:
    """(a, v) that make a rest-to-rest move of ``length`` take ``t`` s: a third accelerating, a third at speed, a
    third decelerating."""
    return 4.5 * length / (t * t), 1.5 * length / t


@builtin("movel", "pose", "a", "v", "t", "r", required=1, timed=True)
def movel(rt: ScriptProgram, pose: Any, a: Any, v: Any, t: Any, r: Any) -> Generator[Any, None, None]:
    rt.may_move("movel")
    arm = rt.arm
    if type(pose) is URPose:
        target = _pose(pose, "movel target")
    else:  # a joint list: the target is where those joints put the TCP
        target = arm.kin.forward(vec(pose, 6, "movel target"))
    acc, speed = _positive(a, 1.2, "movel a"), _positive(v, 0.25, "movel v")
    duration = float(num(_opt(t, 0.0), "movel t"))
    if duration > 0:
        length = float(np.linalg.norm(target.position - arm.pos))
        if length > 1e-9:
            acc, speed = _timed_profile(length, duration)
    seg = _check_reach(lambda: arm.movel(target, acc, speed), "movel")
    yield from rt.command_motion(seg, _done(seg), False, acc)


@builtin("movej", "q", "a", "v", "t", "r", required=1, timed=True)
def movej(rt: ScriptProgram, q: Any, a: Any, v: Any, t: Any, r: Any) -> Generator[Any, None, None]:
    rt.may_move("movej")
    arm = rt.arm
    if type(q) is URPose:
        target_q = _check_reach(lambda: arm.kin.inverse(_pose(q, "movej target"), arm.q), "movej")
    else:
        target_q = tuple(vec(q, 6, "movej target"))
    acc, speed = _positive(a, 1.4, "movej a"), _positive(v, 1.05, "movej v")
    duration = float(num(_opt(t, 0.0), "movej t"))
    if duration > 0:
        span = max(abs(x - y) for x, y in zip(target_q, arm.q, strict=True))
        if span > 1e-12:
            acc, speed = _timed_profile(span, duration)
    seg = arm.movej(target_q, acc, speed)
    yield from rt.command_motion(seg, _done(seg), True, acc)


def _done(seg: Any) -> Any:
    return MotionDone(seg) if seg is not None else SYNC


def _speed_wait(rt: ScriptProgram, seg: Any, t: Any, what: str) -> Any:
    duration = float(num(_opt(t, 0.0), f"{what} t"))
    if duration > 0:
        return Until(rt.arm.t + max(duration, rt.period))
    return RampDone(seg, rt.arm.t + max(seg.t_ramp, rt.period))


@builtin("speedl", "xd", "a", "t", "aRot", required=2, timed=True)
def speedl(rt: ScriptProgram, xd: Any, a: Any, t: Any, a_rot: Any) -> Generator[Any, None, None]:
    rt.may_move("speedl")
    acc = _positive(a, 0.0, "speedl a")
    seg = rt.arm.speedl(tuple(vec(xd, 6, "speedl xd")), acc)
    yield from rt.command_motion(seg, _speed_wait(rt, seg, t, "speedl"), False, acc)


@builtin("speedj", "qd", "a", "t", required=2, timed=True)
def speedj(rt: ScriptProgram, qd: Any, a: Any, t: Any) -> Generator[Any, None, None]:
    rt.may_move("speedj")
    acc = _positive(a, 0.0, "speedj a")
    seg = rt.arm.speedj(tuple(vec(qd, 6, "speedj qd")), acc)
    yield from rt.command_motion(seg, _speed_wait(rt, seg, t, "speedj"), True, acc)


@builtin("stopl", "a", "aRot", required=1, timed=True)
def stopl(rt: ScriptProgram, a: Any, a_rot: Any) -> Generator[Any, None, None]:
    rt.may_move("stopl")
    acc = _positive(a, 0.0, "stopl a")
    seg = rt.arm.stopl(acc)
    yield from rt.command_motion(seg, _done(seg), False, acc)


@builtin("stopj", "a", required=1, timed=True)
def stopj(rt: ScriptProgram, a: Any) -> Generator[Any, None, None]:
    rt.may_move("stopj")
    acc = _positive(a, 0.0, "stopj a")
    seg = rt.arm.stopj(acc)
    yield from rt.command_motion(seg, _done(seg), True, acc)


@builtin("servoj", "q", "a", "v", "t", "lookahead_time", "gain", required=1, timed=True)
def servoj(rt: ScriptProgram, q: Any, a: Any, v: Any, t: Any, lookahead_time: Any,
           gain: Any) -> Generator[Any, None, None]:
    rt.may_move("servoj")
    duration = _positive(t, rt.period, "servoj t")
    look = float(num(_opt(lookahead_time, 0.1), "servoj lookahead_time"))
    g = float(num(_opt(gain, 300), "servoj gain"))
    if not 0.03 <= look <= 0.2:
        raise ScriptRuntimeError(f"servoj: lookahead_time {to_str(look)} outside 0.03 to 0.2 s")
    if not 100 <= g <= 2000:
        raise ScriptRuntimeError(f"servoj: gain {to_str(g)} outside 100 to 2000")
    seg = rt.arm.servoj(tuple(vec(q, 6, "servoj q")), duration)
    yield from rt.command_motion(seg, Sampled(rt.arm.seg_t0 + duration), True, 10.0)


@builtin("servoc", "pose", "a", "v", "r", required=1, timed=True)
def servoc(rt: ScriptProgram, pose: Any, a: Any, v: Any, r: Any) -> Generator[Any, None, None]:
    rt.may_move("servoc")
    arm = rt.arm
    target = _pose(pose, "servoc pose")
    acc, speed = _positive(a, 1.2, "servoc a"), _positive(v, 0.25, "servoc v")
    last = rt.state.get("servoc")
    if last is None or last[0] != target or arm.segment is not last[1]:
        seg = _check_reach(lambda: arm.movel(target, acc, speed), "servoc")
        rt.state["servoc"] = (target, seg)
    else:
        seg = last[1]
    # Returns after one cycle: the next servoc (or the controller's stop) takes over.
    yield from rt.command_motion(seg, Until(arm.t + rt.period), False, acc)


@builtin("sync", timed=True)
def sync(rt: ScriptProgram) -> Generator[Any, None, None]:
    rt.may_move("sync()")
    yield SYNC


@builtin("sleep", "t", timed=True)
def sleep(rt: ScriptProgram, t: Any) -> Generator[Any, None, None]:
    rt.may_move("sleep()")
    duration = float(num(t, "sleep t"))
    if duration < 0:
        raise ScriptRuntimeError(f"sleep: negative time {to_str(t)}")
    yield Until(rt.arm.t + max(duration, rt.period))


@builtin("force_mode", "task_frame", "selection_vector", "wrench", "type", "limits")
def force_mode(rt: ScriptProgram, *args: Any) -> None:
    raise ScriptRuntimeError("force_mode: the simulated controller has no force control (not simulated)")


@builtin("protective_stop")
def protective_stop(rt: ScriptProgram) -> None:
    rt.arm.protective_stop("protective_stop() called by the program")


# --- state of the arm ------------------------------------------------------------------------------------------

@builtin("get_actual_tcp_pose")
def get_actual_tcp_pose(rt: ScriptProgram) -> URPose:
    return _urpose(rt.arm.pose)


BUILTINS["get_target_tcp_pose"] = BUILTINS["get_actual_tcp_pose"]


@builtin("get_actual_joint_positions")
def get_actual_joint_positions(rt: ScriptProgram) -> list[float]:
    return list(rt.arm.q)


BUILTINS["get_target_joint_positions"] = BUILTINS["get_actual_joint_positions"]


@builtin("get_actual_joint_speeds")
def get_actual_joint_speeds(rt: ScriptProgram) -> list[float]:
    return list(rt.arm.qd)


BUILTINS["get_target_joint_speeds"] = BUILTINS["get_actual_joint_speeds"]


@builtin("get_actual_tcp_speed")
def get_actual_tcp_speed(rt: ScriptProgram) -> list[float]:
    return [float(x) for x in rt.arm.speed]


BUILTINS["get_target_tcp_speed"] = BUILTINS["get_actual_tcp_speed"]


@builtin("get_tcp_force")
def get_tcp_force(rt: ScriptProgram) -> URPose:
    return URPose([0.0, 0.0, rt.arm.force_n, 0.0, 0.0, 0.0])


@builtin("get_actual_joint_positions_history", "steps", required=0)
def get_actual_joint_positions_history(rt: ScriptProgram, steps: Any) -> list[float]:
    n = int(num(_opt(steps, 0), "steps"))
    history = rt.arm.q_history
    if not 0 <= n < len(history):
        raise ScriptRuntimeError(f"get_actual_joint_positions_history: steps {n} outside 0 to {len(history) - 1}")
    return list(history[-1 - n])


@builtin("get_steptime")
def get_steptime(rt: ScriptProgram) -> float:
    return rt.period


@builtin("get_tcp_offset")
def get_tcp_offset(rt: ScriptProgram) -> URPose:
    return _urpose(rt.arm.kin.tcp_offset)


@builtin("set_tcp", "pose")
def set_tcp(rt: ScriptProgram, pose: Any) -> None:
    rt.arm.set_tcp(tuple(vec(pose, 6, "set_tcp pose")))


@builtin("get_actual_tool_flange_pose")
def get_actual_tool_flange_pose(rt: ScriptProgram) -> URPose:
    return _urpose(UR5Kinematics().forward(rt.arm.q))


def _kin(rt: ScriptProgram, tcp: Any) -> UR5Kinematics:
    return rt.arm.kin if tcp is None else UR5Kinematics(vec(tcp, 6, "tcp"))


@builtin("get_forward_kin", "q", "tcp", required=0)
def get_forward_kin(rt: ScriptProgram, q: Any, tcp: Any) -> URPose:
    joints = rt.arm.q if q is None else vec(q, 6, "get_forward_kin q")
    return _urpose(_kin(rt, tcp).forward(joints))


def _inverse(rt: ScriptProgram, x: Any, qnear: Any, tcp: Any) -> tuple[float, ...]:
    seed = rt.arm.q if qnear is None else tuple(vec(qnear, 6, "qnear"))
    return _kin(rt, tcp).inverse(_pose(x, "get_inverse_kin x"), seed)


@builtin("get_inverse_kin", "x", "qnear", "maxPositionError", "maxOrientationError", "tcp", required=1)
def get_inverse_kin(rt: ScriptProgram, x: Any, qnear: Any, max_pos: Any, max_ori: Any, tcp: Any) -> list[float]:
    return list(_check_reach(lambda: _inverse(rt, x, qnear, tcp), "get_inverse_kin"))


@builtin("get_inverse_kin_has_solution", "pose", "qnear", "maxPositionError", "maxOrientationError", "tcp",
         required=1)
def get_inverse_kin_has_solution(rt: ScriptProgram, x: Any, qnear: Any, max_pos: Any, max_ori: Any,
                                 tcp: Any) -> bool:
    try:
        _inverse(rt, x, qnear, tcp)
    except RigError:
        return False
    return True


@builtin("is_within_safety_limits", "pose")
def is_within_safety_limits(rt: ScriptProgram, pose: Any) -> bool:
    if type(pose) is URPose:
        return get_inverse_kin_has_solution(rt, pose, None, None, None, None)
    return all(abs(v) <= 2 * math.pi for v in vec(pose, 6, "is_within_safety_limits q"))


@builtin("is_steady")
def is_steady(rt: ScriptProgram) -> bool:
    return not rt.arm.moving and not np.any(rt.arm.speed)


@builtin("get_target_waypoint")
def get_target_waypoint(rt: ScriptProgram) -> URPose:
    return _urpose(rt.arm.target_pose())


@builtin("get_joint_torques")
def get_joint_torques(rt: ScriptProgram) -> list[float]:
    return [0.0] * 6  # the double has no dynamics


@builtin("tool_contact", "direction", required=0)
def tool_contact(rt: ScriptProgram, direction: Any) -> int:
    return 1 if rt.arm.force_n > TOOL_CONTACT_N else 0


#: Tool force (N) above which ``tool_contact`` reports a contact (the double has no current-based detection).
TOOL_CONTACT_N = 5.0


# --- settings the double keeps but does not simulate -----------------------------------------------------------

def _setter(name: str, *params: str, required: int | None = None) -> None:
    def store(rt: ScriptProgram, *args: Any) -> None:
        rt.arm.settings[name] = args
    BUILTINS[name] = Builtin(store, params, len(params) if required is None else required, False)


_setter("set_gravity", "d")
_setter("force_mode_set_damping", "damping")
_setter("force_mode_set_gain_scaling", "scaling")
_setter("zero_ftsensor")
_setter("end_force_mode")
_setter("enable_external_ft_sensor", "enable", "sensor_mass", "sensor_measuring_offset", "sensor_cog", required=1)
_setter("ft_rtde_input_enable", "enable", "sensor_mass", "sensor_measuring_offset", "sensor_cog", required=1)
# Nobody pushes the simulated arm, so teach and freedrive modes leave it where it is.
_setter("teach_mode")
_setter("end_teach_mode")
_setter("freedrive_mode", "freeAxes", "feature", required=0)
_setter("end_freedrive_mode")


@builtin("get_freedrive_status")
def get_freedrive_status(rt: ScriptProgram) -> int:
    return 1 if "freedrive_mode" in rt.arm.settings else 0


@builtin("set_payload", "m", "cog", required=1)
def set_payload(rt: ScriptProgram, m: Any, cog: Any) -> None:
    set_target_payload(rt, m, cog, None)


@builtin("set_target_payload", "m", "cog", "inertia", required=1)
def set_target_payload(rt: ScriptProgram, m: Any, cog: Any, inertia: Any) -> None:
    mass = float(num(m, "payload mass"))
    if mass < 0:
        raise ScriptRuntimeError(f"payload mass must be ≥ 0, got {to_str(m)}")
    p = rt.arm.payload
    p["mass"] = mass
    if cog is not None:
        p["cog"] = vec(cog, 3, "payload cog")
    if inertia is not None:
        p["inertia"] = vec(inertia, 6, "payload inertia")


@builtin("get_target_payload")
def get_target_payload(rt: ScriptProgram) -> float:
    return float(rt.arm.payload["mass"])


@builtin("get_target_payload_cog")
def get_target_payload_cog(rt: ScriptProgram) -> list[float]:
    return list(rt.arm.payload["cog"])


@builtin("get_target_payload_inertia")
def get_target_payload_inertia(rt: ScriptProgram) -> list[float]:
    return list(rt.arm.payload["inertia"])


# --- RTDE registers and watchdog -------------------------------------------------------------------------------

def _reg(i: Any, n: int, what: str) -> int:
    if type(i) is not int or not 0 <= i < n:
        raise ScriptRuntimeError(f"{what}: register {to_str(i)} outside 0 to {n - 1}")
    return i


@builtin("read_input_integer_register", "address")
def read_input_integer_register(rt: ScriptProgram, i: Any) -> int:
    return rt.arm.input_ints[_reg(i, 48, "read_input_integer_register")]


@builtin("read_input_float_register", "address")
def read_input_float_register(rt: ScriptProgram, i: Any) -> float:
    return rt.arm.input_doubles[_reg(i, 48, "read_input_float_register")]


@builtin("read_input_boolean_register", "address")
def read_input_boolean_register(rt: ScriptProgram, i: Any) -> bool:
    return rt.arm.input_bits[_reg(i, 128, "read_input_boolean_register")]


@builtin("read_output_integer_register", "address")
def read_output_integer_register(rt: ScriptProgram, i: Any) -> int:
    return rt.arm.output_ints[_reg(i, 48, "read_output_integer_register")]


@builtin("read_output_float_register", "address")
def read_output_float_register(rt: ScriptProgram, i: Any) -> float:
    return rt.arm.output_doubles[_reg(i, 48, "read_output_float_register")]


@builtin("read_output_boolean_register", "address")
def read_output_boolean_register(rt: ScriptProgram, i: Any) -> bool:
    return rt.arm.output_bits[_reg(i, 128, "read_output_boolean_register")]


@builtin("write_output_integer_register", "address", "value")
def write_output_integer_register(rt: ScriptProgram, i: Any, v: Any) -> None:
    if type(v) is not int or not -(2 ** 31) <= v < 2 ** 31:
        raise ScriptRuntimeError(f"write_output_integer_register: {to_str(v)} is not a 32-bit integer")
    rt.arm.output_ints[_reg(i, 48, "write_output_integer_register")] = v


@builtin("write_output_float_register", "address", "value")
def write_output_float_register(rt: ScriptProgram, i: Any, v: Any) -> None:
    rt.arm.output_doubles[_reg(i, 48, "write_output_float_register")] = float(num(v, "register value"))


@builtin("write_output_boolean_register", "address", "value")
def write_output_boolean_register(rt: ScriptProgram, i: Any, v: Any) -> None:
    rt.arm.output_bits[_reg(i, 128, "write_output_boolean_register")] = as_bool(v, "register value")


@builtin("rtde_set_watchdog", "variable_name", "min_frequency", "action", required=2)
def rtde_set_watchdog(rt: ScriptProgram, name: Any, hz: Any, action: Any) -> None:
    act = _opt(action, "pause")
    if type(name) is not str or name not in INPUT_VARIABLES:
        raise ScriptRuntimeError(f"rtde_set_watchdog: {to_str(name)} is not an RTDE input variable")
    freq = float(num(hz, "min_frequency"))
    if not freq > 0:
        raise ScriptRuntimeError(f"rtde_set_watchdog: min_frequency must be > 0, got {to_str(hz)}")
    if act not in ("ignore", "pause", "stop"):
        raise ScriptRuntimeError(f"rtde_set_watchdog: action {to_str(act)} is not \"ignore\", \"pause\" or \"stop\"")
    rt.arm.arm_watchdog(name, freq, act)


# --- digital outputs (kept as state) ---------------------------------------------------------------------------

@builtin("set_standard_digital_out", "n", "b")
def set_standard_digital_out(rt: ScriptProgram, n: Any, b: Any) -> None:
    rt.arm.digital_out[_reg(n, 8, "set_standard_digital_out")] = as_bool(b, "digital output")


BUILTINS["set_digital_out"] = BUILTINS["set_standard_digital_out"]


@builtin("get_standard_digital_out", "n")
def get_standard_digital_out(rt: ScriptProgram, n: Any) -> bool:
    return rt.arm.digital_out[_reg(n, 8, "get_standard_digital_out")]


BUILTINS["get_digital_out"] = BUILTINS["get_standard_digital_out"]


@builtin("get_standard_digital_in", "n")
def get_standard_digital_in(rt: ScriptProgram, n: Any) -> bool:
    _reg(n, 8, "get_standard_digital_in")
    return False  # nothing is wired to the simulated controller's inputs


BUILTINS["get_digital_in"] = BUILTINS["get_standard_digital_in"]


# --- messages --------------------------------------------------------------------------------------------------

def _text(v: Any) -> str:
    return v if type(v) is str else to_str(v)


@builtin("textmsg", "s1", "s2", required=1)
def textmsg(rt: ScriptProgram, s1: Any, s2: Any) -> None:
    rt.text(_text(s1) + ("" if s2 is None else _text(s2)))


@builtin("popup", "s", "title", "warning", "error", "blocking", required=1)
def popup(rt: ScriptProgram, s: Any, title: Any, warning: Any, error: Any, blocking: Any) -> None:
    rt.text(f"popup {_text(_opt(title, 'Popup'))}: {_text(s)}")
    rt.arm.popup_open = True
    if blocking is True:
        rt.arm.pause("blocking popup")


# --- poses ------------------------------------------------------------------------------------------------------

@builtin("pose_trans", "p_from", "p_from_to")
def pose_trans(rt: ScriptProgram, a: Any, b: Any) -> URPose:
    return _urpose(matrix_to_pose(pose_to_matrix(vec(a, 6, "pose_trans p_from"))
                                  @ pose_to_matrix(vec(b, 6, "pose_trans p_from_to"))))


@builtin("pose_inv", "p_from")
def pose_inv(rt: ScriptProgram, a: Any) -> URPose:
    return _urpose(matrix_to_pose(np.linalg.inv(pose_to_matrix(vec(a, 6, "pose_inv p_from")))))


def _rot(v: list[float]) -> np.ndarray:
    return pose_to_matrix(v)[:3, :3]


def _compose(pos: np.ndarray, rot: np.ndarray) -> URPose:
    t = np.eye(4)
    t[:3, :3] = rot
    t[:3, 3] = pos
    return _urpose(matrix_to_pose(t))


@builtin("pose_add", "p_1", "p_2")
def pose_add(rt: ScriptProgram, a: Any, b: Any) -> URPose:
    pa, pb = vec(a, 6, "pose_add p_1"), vec(b, 6, "pose_add p_2")
    return _compose(np.add(pa[:3], pb[:3]), _rot(pa) @ _rot(pb))


@builtin("pose_sub", "p_to", "p_from")
def pose_sub(rt: ScriptProgram, a: Any, b: Any) -> URPose:
    pa, pb = vec(a, 6, "pose_sub p_to"), vec(b, 6, "pose_sub p_from")
    return _compose(np.subtract(pa[:3], pb[:3]), _rot(pa) @ _rot(pb).T)


@builtin("point_dist", "p_from", "p_to")
def point_dist(rt: ScriptProgram, a: Any, b: Any) -> float:
    pa, pb = vec(a, 6, "point_dist p_from"), vec(b, 6, "point_dist p_to")
    return float(np.linalg.norm(np.subtract(pa[:3], pb[:3])))


@builtin("interpolate_pose", "p_from", "p_to", "alpha")
def interpolate_pose(rt: ScriptProgram, a: Any, b: Any, alpha: Any) -> URPose:
    pa, pb = vec(a, 6, "interpolate_pose p_from"), vec(b, 6, "interpolate_pose p_to")
    f = float(num(alpha, "alpha"))
    r0, r1 = _rot(pa), _rot(pb)
    rot = r0 @ rotvec_to_matrix(fast_rotvec(r0.T @ r1) * f)
    return _compose(np.add(pa[:3], np.subtract(pb[:3], pa[:3]) * f), rot)


# --- math -------------------------------------------------------------------------------------------------------

def _math1(name: str, fn: Callable[[float], float], result: Callable[[float], Any] = float) -> None:
    def apply(rt: ScriptProgram, x: Any) -> Any:
        try:
            return result(fn(float(num(x, name))))
        except (ValueError, OverflowError):
            raise ScriptRuntimeError(f"{name}({to_str(x)}): outside the function's domain") from None
    BUILTINS[name] = Builtin(apply, ("f",), 1, False)


for _name, _fn in (("sin", math.sin), ("cos", math.cos), ("tan", math.tan), ("asin", math.asin),
                   ("acos", math.acos), ("atan", math.atan), ("sqrt", math.sqrt), ("d2r", math.radians),
                   ("r2d", math.degrees)):
    _math1(_name, _fn)
_math1("floor", math.floor, int)
_math1("ceil", math.ceil, int)


@builtin("atan2", "y", "x")
def atan2(rt: ScriptProgram, y: Any, x: Any) -> float:
    return math.atan2(num(y, "atan2 y"), num(x, "atan2 x"))


@builtin("pow", "base", "exponent")
def pow_(rt: ScriptProgram, base: Any, exponent: Any) -> float:
    try:
        return float(math.pow(num(base, "pow base"), num(exponent, "pow exponent")))
    except (ValueError, OverflowError):
        raise ScriptRuntimeError(f"pow({to_str(base)}, {to_str(exponent)}): outside the domain") from None


@builtin("log", "b", "f")
def log(rt: ScriptProgram, b: Any, f: Any) -> float:
    try:
        return math.log(num(f, "log f"), num(b, "log b"))
    except (ValueError, ZeroDivisionError):
        raise ScriptRuntimeError(f"log({to_str(b)}, {to_str(f)}): outside the domain") from None


@builtin("norm", "a")
def norm(rt: ScriptProgram, a: Any) -> float:
    if is_number(a):
        return float(abs(a))
    if isinstance(a, list) and all(is_number(x) for x in a):
        return float(math.sqrt(sum(float(x) * float(x) for x in a)))
    raise ScriptRuntimeError(f"norm: expected a number, list or pose, got {type_name(a)}")


@builtin("normalize", "v")
def normalize(rt: ScriptProgram, v: Any) -> list[float]:
    n = norm(rt, v)
    if not isinstance(v, list) or n == 0:
        raise ScriptRuntimeError("normalize: expected a non-zero list")
    return [float(x) / n for x in v]


@builtin("random")
def random_(rt: ScriptProgram) -> float:
    return rt.rng.random()


@builtin("get_list_length", "v")
def get_list_length(rt: ScriptProgram, v: Any) -> int:
    if not isinstance(v, list):
        raise ScriptRuntimeError(f"get_list_length: expected a list, got {type_name(v)}")
    return len(v)


@builtin("to_str", "val")
def to_str_(rt: ScriptProgram, v: Any) -> str:
    return _text(v)


@builtin("str_cat", "op1", "op2")
def str_cat(rt: ScriptProgram, a: Any, b: Any) -> str:
    return _text(a) + _text(b)


@builtin("str_len", "str")
def str_len(rt: ScriptProgram, s: Any) -> int:
    if type(s) is not str:
        raise ScriptRuntimeError(f"str_len: expected a string, got {type_name(s)}")
    return len(s)


def _string(v: Any, what: str) -> str:
    if type(v) is not str:
        raise ScriptRuntimeError(f"{what}: expected a string, got {type_name(v)}")
    return v


@builtin("str_sub", "src", "index", "len", required=2)
def str_sub(rt: ScriptProgram, s: Any, index: Any, length: Any) -> str:
    text, i = _string(s, "str_sub"), int(num(index, "str_sub index"))
    if not 0 <= i <= len(text):
        raise ScriptRuntimeError(f"str_sub: index {i} outside 0 to {len(text)}")
    return text[i:] if length is None else text[i:i + int(num(length, "str_sub len"))]


@builtin("str_find", "s1", "s2", "start_from", required=2)
def str_find(rt: ScriptProgram, s1: Any, s2: Any, start: Any) -> int:
    return _string(s1, "str_find").find(_string(s2, "str_find"), int(num(_opt(start, 0), "str_find start_from")))


@builtin("str_at", "src", "index")
def str_at(rt: ScriptProgram, s: Any, index: Any) -> str:
    text, i = _string(s, "str_at"), int(num(index, "str_at index"))
    return text[i] if 0 <= i < len(text) else ""


@builtin("str_empty", "str")
def str_empty(rt: ScriptProgram, s: Any) -> bool:
    return _string(s, "str_empty") == ""


@builtin("set_tool_digital_out", "n", "b")
def set_tool_digital_out(rt: ScriptProgram, n: Any, b: Any) -> None:
    rt.arm.tool_digital_out[_reg(n, 2, "set_tool_digital_out")] = as_bool(b, "tool digital output")


@builtin("get_tool_digital_out", "n")
def get_tool_digital_out(rt: ScriptProgram, n: Any) -> bool:
    return rt.arm.tool_digital_out[_reg(n, 2, "get_tool_digital_out")]


@builtin("get_tool_digital_in", "n")
def get_tool_digital_in(rt: ScriptProgram, n: Any) -> bool:
    _reg(n, 2, "get_tool_digital_in")
    return False  # nothing is wired to the simulated tool connector


@builtin("to_num", "str")
def to_num(rt: ScriptProgram, s: Any) -> int | float:
    text = str(s).strip()
    try:
        return int(text)
    except ValueError:
        try:
            return float(text)
        except ValueError:
            raise ScriptRuntimeError(f"to_num: '{text}' is not a number") from None


MOTION = frozenset(_motion)

#: URScript functions the double knows by name but does not simulate: calling one is a compile error naming it.
UNSUPPORTED = frozenset((
    "movec", "movep", "position_deviation_warning", "set_safety_mode_transition_hardness", "path_offset_enable",
    "path_offset_disable", "path_offset_set", "path_offset_set_alpha_filter", "path_offset_set_max_offset",
    "force_mode_example", "get_flange_pose", "socket_open", "socket_close", "socket_send_string",
    "socket_send_line", "socket_send_byte", "socket_send_int", "socket_read_ascii_float",
    "socket_read_binary_integer", "socket_read_byte_list", "socket_read_string", "socket_read_line",
    "socket_get_var", "socket_set_var", "rpc_factory", "set_analog_out", "set_standard_analog_out",
    "get_analog_in", "get_standard_analog_in", "get_analog_out", "get_standard_analog_out",
    "set_analog_inputrange", "set_analog_outputdomain", "set_tool_voltage", "set_tool_communication",
    "get_tool_analog_in",
    "set_configurable_digital_out", "get_configurable_digital_in", "get_configurable_digital_out",
    "set_euromap_output", "get_euromap_input", "get_euromap_output", "modbus_add_signal", "modbus_delete_signal",
    "modbus_get_signal_status", "modbus_send_custom_command", "modbus_set_output_register",
    "modbus_set_output_signal", "modbus_set_runstate_dependent_choice", "modbus_set_signal_update_frequency",
    "read_port_bit", "read_port_register", "write_port_bit", "write_port_register", "conveyor_pulse_decode",
    "encoder_enable_pulse_decode", "encoder_enable_set_tick_count", "encoder_get_tick_count",
    "encoder_set_tick_count", "encoder_unwind_delta_tick_count", "track_conveyor_linear",
    "track_conveyor_circular", "stop_conveyor_tracking", "set_conveyor_tick_count", "get_conveyor_tick_count",
    "screw_driving", "end_screw_driving", "get_controller_temp", "get_joint_temp", "get_tool_current",
    "get_tool_accelerometer_reading", "set_input_actions_to_default", "set_standard_digital_input_action",
    "set_tool_digital_input_action", "set_gp_boolean_input_action", "set_configurable_digital_input_action",
    "set_runstate_standard_digital_output_to_value", "set_runstate_tool_digital_output_to_value",
    "set_runstate_configurable_digital_output_to_value", "set_runstate_gp_boolean_output_to_value",
    "interpreter_mode", "clear_interpreter", "end_interpreter", "skipbuffer", "get_target_tcp_pose_along_path",
    "get_target_tcp_speed_along_path", "get_jacobian", "get_jacobian_time_derivative", "get_mass_matrix",
    "get_coriolis_and_centrifugal_torques", "get_target_joint_accelerations", "direct_torque", "pose_dist",
    "get_actual_joint_positions_history_time",
    "integer_to_binary_list", "binary_list_to_integer", "set_gp_boolean_output", "get_gp_boolean_output",
    "set_flag", "get_flag", "set_safety_mode",
))
