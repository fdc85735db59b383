"""The double's URScript builtins against hand-computed values, and pose/kinematics builtins against numpy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from urscript_helpers import TCP, run_to_end, start

from pcnl_rig.drivers.ur.motion_timing import trapezoid_duration


def _rot(rv: np.ndarray) -> np.ndarray:
    """Rodrigues' formula, written out here independently of the package."""
    angle = float(np.linalg.norm(rv))
    if angle < 1e-12:
        return np.eye(3)
    k = rv / angle
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def _mat(p: list[float]) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = _rot(np.asarray(p[3:], float))
    t[:3, 3] = p[:3]
    return t


def _same_pose(got: list[float], want: np.ndarray, atol: float = 1e-9) -> bool:
    return bool(np.allclose(_mat(got), want, atol=atol))


def _dh_forward(q: list[float], tool: tuple[float, ...]) -> np.ndarray:
    d = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
    a = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
    alpha = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
    t = np.eye(4)
    for i in range(6):
        ct, st, ca, sa = math.cos(q[i]), math.sin(q[i]), math.cos(alpha[i]), math.sin(alpha[i])
        t = t @ np.array([[ct, -st * ca, st * sa, a[i] * ct], [st, ct * ca, -ct * sa, a[i] * st],
                          [0, sa, ca, d[i]], [0, 0, 0, 1]])
    return t @ _mat(list(tool))


A = [0.2, 0.5, 0.1, 1.57, 0.0, 0.0]
B = [0.2, 0.5, 0.6, 1.57, 0.0, 0.0]


def _pose_text(p: list[float]) -> str:
    return "p[" + ", ".join(repr(v) for v in p) + "]"


def test_pose_trans_matches_the_manual_and_numpy() -> None:
    g = run_to_end(f"r = pose_trans({_pose_text(A)}, {_pose_text(B)})").g
    assert np.allclose(g["r"], [0.4, -0.0996, 0.60048, 3.14, 0, 0], atol=1e-3)  # the script manual's example
    assert _same_pose(g["r"], _mat(A) @ _mat(B))


def test_pose_inv_add_sub() -> None:
    g = run_to_end(f"""
        a = {_pose_text(A)}
        b = {_pose_text(B)}
        inv = pose_inv(a)
        added = pose_add(a, b)
        sub = pose_sub(a, b)
        back = pose_add(sub, b)
    """).g
    assert _same_pose(g["inv"], np.linalg.inv(_mat(A)))
    assert np.allclose(g["added"], [0.4, 1.0, 0.7, 3.14, 0, 0], atol=1e-9)  # the script manual's example
    want_sub = np.eye(4)
    want_sub[:3, :3] = _rot(np.array(A[3:])) @ _rot(np.array(B[3:])).T
    want_sub[:3, 3] = np.subtract(A[:3], B[:3])
    assert _same_pose(g["sub"], want_sub)
    assert _same_pose(g["back"], _mat(A))


def test_forward_and_inverse_kinematics_against_numpy() -> None:
    q = [0.1, -1.2, 1.4, -1.7, -1.5, 0.3]
    run = run_to_end(f"""
        fk = get_forward_kin({q})
        fk_tool = get_forward_kin({q}, p[0, 0, 0.2, 0, 0, 0])
        ik = get_inverse_kin(fk, qnear={[v + 0.05 for v in q]})
        has = get_inverse_kin_has_solution(fk)
        far = get_inverse_kin_has_solution(p[3, 0, 0, 0, 0, 0])
        current = get_forward_kin()
        flange = get_actual_tool_flange_pose()
    """)
    g, arm = run.g, run.arm
    assert _same_pose(g["fk"], _dh_forward(q, TCP))
    assert _same_pose(g["fk_tool"], _dh_forward(q, (0, 0, 0.2, 0, 0, 0)))
    assert np.allclose(g["ik"], q, atol=1e-7) and g["has"] is True and g["far"] is False
    assert _same_pose(g["current"], _dh_forward(list(arm.q), TCP))
    assert _same_pose(g["flange"], _dh_forward(list(arm.q), (0,) * 6))


@pytest.mark.parametrize(("expr", "want"), [
    ("norm(-3)", 3.0), ("norm([3, 4])", 5.0), ("norm(p[1, 2, 2, 0, 0, 0])", 3.0),
    ("point_dist(p[1, 0, 0, 1, 0, 0], p[1, 3, 4, 0, 2, 0])", 5.0),
    ("sqrt(16)", 4.0), ("pow(2, 10)", 1024.0), ("atan2(1, 1)", math.pi / 4), ("sin(d2r(30))", 0.5),
    ("acos(0)", math.pi / 2), ("r2d(3.141592653589793)", 180.0), ("log(10, 1000)", 3.0), ("floor(2.7)", 2),
    ("ceil(2.2)", 3), ("to_str(p[1, 0.5, 0, 0, 0, 0])", "p[1.0, 0.5, 0.0, 0.0, 0.0, 0.0]"),
    ("to_str([1, True, 2.5])", "[1, True, 2.5]"), ("str_cat(\"a\", 5)", "a5"), ("str_len(\"abc\")", 3),
    ("to_num(\"2.5\")", 2.5), ("get_list_length([1, 2, 3])", 3), ("str_sub(\"abcdef\", 2, 3)", "cde"),
    ("str_find(\"abcabc\", \"c\", 3)", 5), ("str_at(\"abc\", 1)", "b"), ("str_empty(\"\")", True),
    ("interpolate_pose(p[0, 0, 0, 0, 0, 0], p[1, 2, 0, 0, 0, 1], 0.5)", [0.5, 1.0, 0.0, 0.0, 0.0, 0.5]),
    ("get_steptime()", 0.002), ("is_within_safety_limits([0, 0, 0, 0, 0, 7])", False),
    ("is_within_safety_limits(p[3, 0, 0, 0, 0, 0])", False),
])
def test_math_string_and_misc_builtins(expr: str, want: object) -> None:
    got = run_to_end(f"r = {expr}").g["r"]
    if isinstance(want, float):
        assert got == pytest.approx(want, abs=1e-12)
    elif isinstance(want, list):
        assert np.allclose(got, want, atol=1e-12)
    else:
        assert got == want and type(got) is type(want)


def test_registers_and_watchdog() -> None:
    run = start("""
        write_output_integer_register(24, -5)
        write_output_float_register(3, 1.25)
        write_output_boolean_register(70, True)
        i = read_input_integer_register(25)
        d = read_input_float_register(26)
        b = read_input_boolean_register(65)
        oi = read_output_integer_register(24)
        rtde_set_watchdog("input_int_register_24", 20, "stop")
    """)
    run.arm.input_ints[25] = 42
    run.arm.input_doubles[26] = -0.5
    run.arm.input_bits[65] = True
    run.until_done()
    g, arm = run.g, run.arm
    assert arm.output_ints[24] == -5 and arm.output_doubles[3] == 1.25 and arm.output_bits[70] is True
    assert (g["i"], g["d"], g["b"], g["oi"]) == (42, -0.5, True, -5)
    assert arm.watchdog is None  # removed when the program ended, as the manual says


@pytest.mark.parametrize("call", ["read_input_integer_register(48)", "read_input_float_register(48)",
                                  "write_output_integer_register(48, 1)", "read_input_integer_register(-1)"])
def test_a_register_index_past_the_last_is_a_script_error(call: str) -> None:
    # 48 integer and 48 float registers: 0 to 47.  The controller stops the program with a runtime error.
    run = run_to_end(f"x = {call}")
    assert len(run.errors) == 1
    assert "outside 0 to 47" in run.errors[0].text, run.errors[0].text
    assert "x" not in run.g


def test_watchdog_stops_the_program_when_its_input_is_not_updated() -> None:
    run = start("""
        rtde_set_watchdog("input_int_register_24", 10, "stop")
        while True:
          sync()
        end
    """)
    run.step(2)
    assert run.arm.watchdog == ("input_int_register_24", 10.0, "stop")
    run.step(60)  # 120 ms without an update at 10 Hz
    assert run.arm.program is None and run.arm.last_stop_reason == "RTDE watchdog"


def test_tcp_pose_and_offset_builtins() -> None:
    run = run_to_end("""
        before = get_actual_tcp_pose()
        offset = get_tcp_offset()
        set_tcp(p[0, 0, 0.3, 0, 0, 0])
        after = get_actual_tcp_pose()
        q = get_actual_joint_positions()
        speed = get_actual_tcp_speed()
    """)
    g, arm = run.g, run.arm
    assert g["offset"] == list(TCP) and _same_pose(g["before"], _dh_forward(list(arm.q), TCP))
    assert _same_pose(g["after"], _dh_forward(list(arm.q), (0, 0, 0.3, 0, 0, 0))) and g["q"] == list(arm.q)
    assert g["speed"] == [0.0] * 6


def test_movel_blocks_for_the_profile_time_and_reaches_the_target() -> None:
    run = start("""
        start = get_actual_tcp_pose()
        target = pose_trans(start, p[0, 0, 0.05, 0, 0, 0])
        movel(target, a=0.5, v=0.05)
        arrived = get_actual_tcp_pose()
    """)
    cycles = run.until_done()
    expected = trapezoid_duration(0.05, 0.05, 0.5) * 500
    assert abs(cycles - expected) <= 2
    assert np.allclose(run.g["arrived"][:3], run.g["target"][:3], atol=1e-9)


def test_movej_with_a_time_takes_that_time() -> None:
    run = start("""
        q = get_actual_joint_positions()
        q[0] = q[0] + 0.2
        movej(q, t=1.5)
        reached = get_actual_joint_positions()
    """)
    cycles = run.until_done()
    assert abs(cycles - 750) <= 2 and np.allclose(run.g["reached"], run.g["q"], atol=1e-12)


def test_speedl_holds_its_speed_for_t_then_the_controller_stops_the_arm() -> None:
    run = start("""
        speedl([0, 0.02, 0, 0, 0, 0], 0.5, t=0.5)
        after = get_actual_tcp_speed()
        while True:
          sync()
        end
    """)
    run.step(100)
    assert run.arm.speed[1] == pytest.approx(0.02, abs=1e-12)
    run.step(300)
    assert not run.arm.moving and not any(run.arm.speed)  # no new speed command after t: stopped
    assert run.g["after"][1] == pytest.approx(0.02, abs=1e-12)


def test_stopl_stopj_and_servoj() -> None:
    run = start("""
        speedl([0.03, 0, 0, 0, 0, 0], 1.0, t=0.2)
        stopl(0.5)
        moved = get_actual_tcp_pose()
        q = get_actual_joint_positions()
        q[5] = q[5] + 0.01
        servoj(q, t=0.01, lookahead_time=0.1, gain=300)
        served = get_actual_joint_positions()
        speedj([0, 0, 0, 0, 0, 0.2], 2.0, t=0.1)
        stopj(2.0)
        rest = get_actual_joint_speeds()
    """)
    run.until_done()
    g = run.g
    assert np.allclose(g["served"], g["q"], atol=1e-12) and g["rest"] == [0.0] * 6
    # Ramp to 0.03 m/s at 1 m/s² (0.03 s, 0.00045 m), hold for the rest of 0.2 s (0.17 s, 0.0051 m), then to
    # rest at 0.5 m/s² (0.0009 m); one cycle of the stop is not yet sampled when stopl is issued.
    assert g["moved"][0] - 0.4 == pytest.approx(0.00045 + 0.0051 + 0.0009, abs=1e-6)


def test_textmsg_and_popup_reach_the_message_streams() -> None:
    run = run_to_end('textmsg("value: ", 2.5)\npopup("hello", title="T")')
    texts = [m.message for m in run.arm.messages]
    assert "value: 2.5" in texts and "popup T: hello" in texts and len(run.arm.robot_messages) == 2
    assert b"value: 2.5" in run.arm.robot_messages[0] and run.arm.popup_open


def test_protective_stop_builtin() -> None:
    run = start("protective_stop()\nsync()")
    run.step(2)
    assert run.arm.safety_mode.name == "PROTECTIVE_STOP" and run.arm.program is None
