"""The UR5 facade end to end against the controller double: insertion speed, stop, watchdog, safety, reconnect."""

from __future__ import annotations

import logging
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from ur_helpers import make_ur5

from pcnl_rig.drivers.ur import control_program as cp
from pcnl_rig.drivers.ur import rtde_codec as c
from pcnl_rig.drivers.ur.ur5 import UR5
from pcnl_rig.errors import DeviceFault, RigTimeoutError
from pcnl_rig.records import Pose, RobotState
from pcnl_rig.sim_doubles.ur import URControllerDouble, URFaults
from pcnl_rig.sim_doubles.ur.controller import UPTIME_AT_START_S
from pcnl_rig.timebase import monotonic_ns


def _speed(s: RobotState) -> float:
    return float(np.linalg.norm(s.tcp_speed[:3]))


def _wait_until(pred: object, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():  # type: ignore[operator]
            return True
        time.sleep(0.005)  # polling the double's state from outside: it has no event for "at rest"
    return False


@pytest.mark.parametrize("hz", [125.0, 500.0])
def test_constant_speed_insertion_is_within_one_percent(hz: float) -> None:
    with URControllerDouble(frequency_hz=hz) as d, make_ur5(d) as ur:
        states: list[RobotState] = []
        ur.subscribe(states.append)
        start = ur.latest_state
        assert start is not None
        result = ur.insert(0.03, 0.02, 0.5)
        assert result.completed
        axis = start.tcp_pose.tool_z()
        p0 = start.tcp_pose.position
        # One snapshot: the receive thread goes on appending states while this reads them.
        states = list(states)
        depth = [float((s.tcp_pose.position - p0) @ axis) for s in states]
        # Constant phase: well past the 0.4 mm ramp at each end.
        cruise = [(s, x) for s, x in zip(states, depth, strict=True) if 0.004 < x < 0.026]
        (s1, x1), (s2, x2) = cruise[0], cruise[-1]
        by_controller = (x2 - x1) / (s2.controller_time_s - s1.controller_time_s)
        assert by_controller == pytest.approx(0.02, rel=0.01)
        reported = [_speed(s) for s, _ in cruise]
        assert min(reported) == pytest.approx(0.02, rel=0.01) and max(reported) == pytest.approx(0.02, rel=0.01)
        # The needle went straight down its own axis, and ended at the commanded depth.
        end = states[-1].tcp_pose
        assert float((end.position - p0) @ axis) == pytest.approx(0.03, abs=1e-5)
        assert float(np.linalg.norm(np.cross(end.position - p0, axis))) < 1e-6


def test_stop_latency_and_deceleration(ur5: UR5, double: URControllerDouble) -> None:
    states: list[RobotState] = []
    ur5.subscribe(states.append)
    ur5.insert(0.15, 0.05, 1.0, wait=False)
    assert _wait_until(lambda: ur5.latest_state is not None and _speed(ur5.latest_state) > 0.0499, 5)
    t_stop = monotonic_ns()
    # A gentle stop: 0.5 s of ramp.  The double skips the cycles it missed when the machine held it up (as a
    # controller short of resources sends only the latest package); a 2 m/s² stop's 25 ms ramp once fell into one
    # such gap and left a single sample to fit.
    ur5.stop(decel_m_s2=0.1)
    done = ur5.wait_motion_done(5)
    after = [s for s in states if s.t_mono_ns > t_stop]
    first_slower = next(s for s in after if _speed(s) < 0.0499)
    latency_s = (first_slower.t_mono_ns - t_stop) / 1e9
    # A few 2 ms cycles on a quiet machine; generous here because the test machine is shared.
    assert latency_s < 0.25
    # It decelerated at the commanded rate (speed against controller time: exact even if the double skipped cycles).
    ramp = [(s.controller_time_s, _speed(s)) for s in after if 0.0 < _speed(s) < 0.0499]
    assert len(ramp) >= 2
    slope = np.polyfit([t for t, _ in ramp], [v for _, v in ramp], 1)[0]
    assert slope == pytest.approx(-0.1, rel=0.02)
    assert _speed(done) == 0.0 and not double.is_moving


def test_a_stop_written_while_the_double_was_held_off_does_not_carry_the_arm_through_the_hold(
        ur5: UR5, double: URControllerDouble) -> None:
    # A busy test machine can hold the double off the CPU.  When it runs again it skips the missed cycles; a stop
    # that arrived meanwhile is read in its first cycle, and its ramp starts from the arm's last state, so the arm
    # is not first carried through the whole hold at full speed.
    ur5.insert(0.15, 0.05, 1.0, wait=False)
    assert _wait_until(lambda: ur5.latest_state is not None and _speed(ur5.latest_state) > 0.0499, 5)
    release = threading.Event()
    held = double.hold_off(release)
    try:
        assert held.wait(10)
        with double.arm.lock:
            at_hold = double.arm.pos.copy()
        ur5.stop(decel_m_s2=2.0)
        assert _wait_until(lambda: double.arm.input_ints[ur5.layout.register_base] == cp.CMD_STOP, 10)
        time.sleep(0.3)  # the hold itself (the fault's length, not a wait for anything): 15 mm at full speed
    finally:
        release.set()
    ur5.wait_motion_done(5)
    travelled_mm = float(np.linalg.norm(double.arm.pos - at_hold)) * 1e3
    print(f"held off 0.3 s: {travelled_mm:.3f} mm from the hold's start to rest ({double.overruns} cycles skipped)")
    # From the hold's start: at most a couple of cycles at 50 mm/s, then 0.625 mm of ramp at 2 m/s².
    assert travelled_mm < 1.0, travelled_mm
    assert double.overruns >= 0.3 * 500 * 0.9  # the packages of the hold were skipped, not sent late


def test_a_move_written_while_the_double_was_held_off_starts_when_it_runs_again_not_during_the_hold(
        ur5: UR5, double: URControllerDouble) -> None:
    # The converse of the stop above, from a loaded run: the arm at rest, the double held off, the move written
    # meanwhile.  The arm cannot have moved before the move arrived, so its first moving state shows at most a
    # cycle of motion; started from the last state before the hold, it showed a 0.3 s hold's worth (~14 mm here).
    start = ur5.latest_state
    assert start is not None and _speed(start) == 0.0
    states: list[RobotState] = []
    ur5.subscribe(states.append)
    release = threading.Event()
    held = double.hold_off(release)
    try:
        assert held.wait(10)
        ur5.insert(0.15, 0.05, 1.0, wait=False)
        assert _wait_until(lambda: double.arm.input_ints[ur5.layout.register_base] == cp.CMD_INSERT, 10)
        time.sleep(0.3)  # the hold itself (the fault's length, not a wait for anything)
    finally:
        release.set()
    assert _wait_until(lambda: ur5.latest_state is not None and _speed(ur5.latest_state) > 0.0499, 10)
    ur5.stop(decel_m_s2=2.0)
    ur5.wait_motion_done(5)
    axis, p0 = start.tcp_pose.tool_z(), start.tcp_pose.position
    first = next(s for s in list(states) if _speed(s) > 0.0)
    first_mm = float((first.tcp_pose.position - p0) @ axis) * 1e3
    print(f"held off 0.3 s with a move written: first moving state {first_mm:.4f} mm in, "
          f"{1e3 * _speed(first):.2f} mm/s ({double.overruns} cycles skipped)")
    # One 2 ms cycle at 1 m/s² is 2 µm and 2 mm/s; a few cycles if the machine held the double again just then.
    assert first_mm < 0.1, first_mm
    assert _speed(first) < 0.02, _speed(first)
    assert double.overruns >= 0.3 * 500 * 0.9


def test_stop_from_a_state_callback_ends_a_waiting_insert(ur5: UR5) -> None:
    # As a safety monitor does: stop() on the receive thread, from a state callback, while the main thread waits.
    start = ur5.latest_state
    assert start is not None
    stopped: list[float] = []

    def monitor(s: RobotState) -> None:
        depth = float((s.tcp_pose.position - start.tcp_pose.position) @ start.tcp_pose.tool_z())
        if depth > 0.005 and not stopped:
            stopped.append(depth)
            ur5.stop(decel_m_s2=2.0)

    ur5.subscribe(monitor)
    result = ur5.insert(0.05, 0.02, 0.5, wait=True)
    assert stopped and not result.completed
    end = ur5.latest_state
    assert end is not None
    depth = float((end.tcp_pose.position - start.tcp_pose.position) @ start.tcp_pose.tool_z())
    # Within a few cycles plus 0.1 mm of deceleration on a quiet machine; room for a descheduled test process.
    assert 0.005 < depth < 0.010


def _raw_program_client(d: URControllerDouble, layout: cp.ProgramLayout) -> tuple[object, c.Recipe]:
    """A bare client: RTDE inputs set up by hand, the control program sent over a plain socket."""
    import socket

    s = socket.create_connection(("127.0.0.1", d.rtde_port))
    framer = c.Framer()

    def ask(msg: c.Message) -> c.Message:
        s.sendall(c.encode(msg))
        while True:
            frames = framer.feed(s.recv(65536))
            if frames:
                return c.decode_from_controller(*frames[0])

    ask(c.RequestProtocolVersion(2))
    ask(c.SetupOutputs(("timestamp",), 125.0))
    reply = ask(c.SetupInputs(layout.input_names()))
    assert isinstance(reply, c.SetupReply)
    recipe = c.Recipe(layout.input_names(), reply.types, reply.recipe_id)
    s.sendall(c.encode(c.DataPackage(recipe.recipe_id, recipe.pack([0, 0] + [0.0] * 8))))
    with socket.create_connection(("127.0.0.1", d.secondary_port)) as sec:
        sec.sendall(cp.render(layout).encode())
    return s, recipe


def _program_ready(d: URControllerDouble, layout: cp.ProgramLayout, seq: int) -> bool:
    """The control program reports ready in its output registers and has taken ``seq`` as its last command."""
    with d.arm.lock:
        b = layout.register_base
        return d.arm.program is not None and d.arm.output_ints[b] == cp.STATE_READY and d.arm.output_ints[b + 1] == seq


def _keep_feeding(sock: object, packages: list[bytes], stop: threading.Event) -> threading.Thread:
    """Send the newest of ``packages`` every 20 ms until ``stop`` or the socket closes: the host keeps its inputs (the
    watchdog's food) fresh, as the driver does."""
    def feed() -> None:
        while not stop.wait(0.02):
            try:
                sock.sendall(packages[-1])  # type: ignore[attr-defined]
            except OSError:
                return

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    return feeder


#: The watchdog rate of the two tests below: 2 Hz, so that only a host silent for 0.5 s trips it early. At the
#: driver's 10 Hz a loaded test machine once held the bare client 0.1 s between the program's start and its first
#: command, and the watchdog rightly stopped the program before the arm moved.
_TEST_WATCHDOG_HZ = 2.0


def _assert_the_watchdog_stopped_the_program(double: URControllerDouble, silent_from_s: float) -> None:
    """The program was stopped by the RTDE watchdog one watchdog period after the host's last input package, on the
    controller's clock (a busy test machine stretches the host's), and the arm came to rest."""
    assert _wait_until(lambda: not double.is_moving, 30)
    arm = double.arm
    with arm.lock:
        stopped_at, reason, silence = arm.last_stop_t, arm.last_stop_reason, arm.watchdog_silence_s
    assert reason == "RTDE watchdog" and stopped_at is not None and silence is not None
    assert stopped_at - silence >= silent_from_s - 1.0 / _TEST_WATCHDOG_HZ  # fed until the host went away
    cycle = 1.0 / double.frequency_hz
    assert 1.0 / _TEST_WATCHDOG_HZ < silence <= 1.0 / _TEST_WATCHDOG_HZ + 2 * cycle
    assert not double.program_running


def test_watchdog_stops_the_arm_when_the_host_socket_closes(double: URControllerDouble) -> None:
    layout = cp.ProgramLayout(24, _TEST_WATCHDOG_HZ)
    sock, recipe = _raw_program_client(double, layout)
    package = [c.encode(c.DataPackage(recipe.recipe_id, recipe.pack([0, 0] + [0.0] * 8)))]
    closed = threading.Event()
    feeder = _keep_feeding(sock, package, closed)
    try:
        # The program takes the sequence register's value at its start as "no new command": a command sent before
        # it reports ready may become that baseline and never run (a quiet pass once lost this race). Wait for the
        # ready state and its acknowledgement of sequence 0, as the driver does.
        assert _wait_until(lambda: _program_ready(double, layout, 0), 5)
        target = double.tcp_pose.translated([0.0, 0.0, -0.2])
        package.append(c.encode(c.DataPackage(recipe.recipe_id,
                                              recipe.pack([cp.CMD_MOVEL, 1, *target.as_list(), 1.0, 0.05]))))
        assert _wait_until(lambda: float(np.linalg.norm(double.tcp_speed[:3])) > 0.049, 30)
        assert double.program_running, "the watchdog tripped while the host was feeding it"
    finally:
        closed.set()
        feeder.join(5)
    with double.arm.lock:
        closed_at = double.arm.t
    sock.close()  # type: ignore[attr-defined]
    _assert_the_watchdog_stopped_the_program(double, closed_at)


def test_a_command_left_in_the_registers_when_the_program_starts_is_not_run(double: URControllerDouble) -> None:
    """The program takes the sequence register's value at its start as "nothing new": a command written before it
    ran (a crashed host's last move, or one sent before the program reported ready) must not move the arm."""
    layout = cp.ProgramLayout(24, _TEST_WATCHDOG_HZ)
    base = layout.register_base
    release = threading.Event()
    closed = threading.Event()
    sock: object = None
    try:
        assert double.hold_off(release).wait(30)  # the program is accepted but its first cycle cannot run yet
        sock, recipe = _raw_program_client(double, layout)
        assert _wait_until(lambda: double.program_running, 30)
        start = double.tcp_pose
        target = start.translated([0.0, 0.0, -0.2])
        package = c.encode(c.DataPackage(recipe.recipe_id,
                                         recipe.pack([cp.CMD_MOVEL, 1, *target.as_list(), 1.0, 0.05])))
        sock.sendall(package)  # type: ignore[attr-defined]
        assert _wait_until(lambda: double.arm.input_ints[base + 1] == 1, 30)
        assert not _program_ready(double, layout, 0)
        release.set()
        _keep_feeding(sock, [package], closed)  # the watchdog fed with the same (old) command
        assert _wait_until(lambda: _program_ready(double, layout, 1) or double.is_moving, 30)
        with double.arm.lock:
            started_at = double.arm.t
        assert _wait_until(lambda: double.arm.t >= started_at + 0.3 or double.is_moving, 30)  # controller's clock
        with double.arm.lock:
            assert not double.arm.moving and not np.any(double.arm.speed)
            assert double.arm.program is not None and double.arm.output_ints[base] == cp.STATE_READY
        moved_mm = 1000 * float(np.linalg.norm(np.subtract(double.tcp_pose.as_list()[:3], start.as_list()[:3])))
        assert moved_mm < 1e-6, f"the arm moved {moved_mm:.3f} mm on a command written before the program ran"
    finally:
        release.set()
        closed.set()
        if sock is not None:
            sock.close()  # type: ignore[attr-defined]


_CHILD = """
import sys, time
from pcnl_rig.drivers.ur.ur5 import UR5
ur = UR5("127.0.0.1", rtde_port={rtde}, dashboard_port={dash}, secondary_port={sec}, frequency_hz=500.0,
         watchdog_min_hz={hz})
ur.connect()
ur.insert(0.2, 0.05, 1.0, wait=False)
print("moving", flush=True)
time.sleep(60)
"""


def test_watchdog_stops_the_arm_when_the_client_process_is_killed(double: URControllerDouble) -> None:
    code = _CHILD.format(rtde=double.rtde_port, dash=double.dashboard_port, sec=double.secondary_port,
                         hz=_TEST_WATCHDOG_HZ)
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None
        assert child.stdout.readline().strip() == "moving"
        assert _wait_until(lambda: float(np.linalg.norm(double.tcp_speed[:3])) > 0.049, 30)
        assert double.program_running, "the watchdog tripped while the driver was feeding it"
        with double.arm.lock:
            killed_at = double.arm.t
        child.kill()
        child.wait(5)
    finally:
        child.kill()
        child.wait(5)
    _assert_the_watchdog_stopped_the_program(double, killed_at)


def test_protective_stop_is_detected_reported_and_recovered(ur5: UR5, double: URControllerDouble) -> None:
    timer = threading.Timer(0.3, double.inject_protective_stop)
    timer.start()
    with pytest.raises(DeviceFault, match="protective stop"):
        ur5.insert(0.05, 0.01, 0.5)
    timer.join()
    assert ur5.protective_stopped and not double.is_moving
    with pytest.raises(DeviceFault, match="protective-stopped"):
        ur5.insert(0.01, 0.01, 0.5)
    t0 = time.monotonic()
    ur5.recover_protective_stop(timeout=20)
    # The controller refuses the unlock for 5 s after the stop.
    assert time.monotonic() - t0 > 4.0
    assert not ur5.protective_stopped and ur5.program_running
    assert ur5.insert(0.002, 0.01, 0.5).completed


def test_a_waiter_never_sees_the_refusal_before_the_state_that_caused_it(ur5: UR5, double: URControllerDouble) -> None:
    # The receive thread descheduled just after it decided to disarm (here: held in its own log call) while the
    # waiting insert wakes on its 0.1 s poll.  The waiter must then see the protective stop with its state, not
    # the refusal alone (it once raised the stop while protective_stopped still read False).
    class _Hold(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            if "motion is refused" in record.getMessage():
                time.sleep(0.3)  # fault injection: the receive thread runs late, nothing waits on this

    hold = _Hold()
    logger = logging.getLogger("pcnl_rig.drivers.ur.ur5")
    logger.addHandler(hold)
    try:
        timer = threading.Timer(0.3, double.inject_protective_stop)
        timer.start()
        with pytest.raises(DeviceFault, match="protective"):
            ur5.insert(0.05, 0.01, 0.5)
        assert ur5.protective_stopped
        timer.join()
    finally:
        logger.removeHandler(hold)


class _GelStub:
    """A stiff surface 10 mm below the start: force grows with depth."""

    def __init__(self, surface_z: float, stiffness: float) -> None:
        self.surface_z = surface_z
        self.stiffness = stiffness
        self.z = surface_z + 1.0

    def set_tcp(self, t_mono_ns: int, pose: Pose, tcp_speed: tuple[float, ...]) -> None:
        self.z = pose.z

    def tool_force_n(self) -> float:
        return max(0.0, self.surface_z - self.z) * self.stiffness


def test_contact_force_over_the_limit_protective_stops() -> None:
    start_z = 0.3
    world = _GelStub(start_z - 0.01, 10_000.0)  # 150 N at 15 mm into the gel
    with URControllerDouble(world, frequency_hz=500.0, protective_stop_force_n=150.0) as d, make_ur5(d) as ur:
        with pytest.raises(DeviceFault, match="protective stop"):
            ur.insert(0.05, 0.02, 0.5)
        depth = (start_z - 0.01) - d.tcp_pose.z
        assert 0.015 <= depth < 0.017  # stopped just past the limit (5 m/s² safety deceleration)
        assert any("exceeds the limit" in m.message for m in ur.messages)


def test_local_control_is_refused_with_a_clear_error(double: URControllerDouble) -> None:
    double.set_remote_control(False)
    with pytest.raises(DeviceFault, match="local control"):
        make_ur5(double).connect()


def test_powered_off_robot_needs_power_on() -> None:
    with URControllerDouble(frequency_hz=500.0, powered=False) as d:
        with pytest.raises(DeviceFault, match="POWER_OFF"):
            make_ur5(d).connect()
        with make_ur5(d, power_on=True) as ur:
            assert ur.latest_state is not None and ur.latest_state.robot_mode == 7
            assert ur.insert(0.002, 0.01, 0.5).completed


def test_forward_kinematics_matches_the_controller_pose(ur5: UR5) -> None:
    ur5.move_linear(Pose(0.35, 0.05, 0.25, 2.9, 0.3, 0.1), 0.2, 1.0)
    s = ur5.latest_state
    assert s is not None
    fk = ur5.forward_kinematics(s.q)
    assert np.allclose(fk.position, s.tcp_pose.position, atol=1e-6)
    assert np.allclose(fk.rotation_matrix(), s.tcp_pose.rotation_matrix(), atol=1e-6)
    assert np.allclose(s.tcp_pose.as_list(), [0.35, 0.05, 0.25, 2.9, 0.3, 0.1], atol=1e-6)


def test_timeout_raises_and_stops_the_arm(ur5: UR5, double: URControllerDouble) -> None:
    with pytest.raises(RigTimeoutError, match=r"within 0\.2 s"):
        ur5.insert(0.1, 0.01, 0.5, timeout=0.2)
    assert _wait_until(lambda: not double.is_moving, 2)


def test_close_stops_motion_and_ends_the_program(double: URControllerDouble) -> None:
    ur = make_ur5(double)
    ur.connect()
    ur.insert(0.1, 0.02, 0.5, wait=False)
    assert _wait_until(lambda: double.is_moving, 5)
    ur.close()
    assert not double.is_moving and not double.program_running


def test_bad_motion_arguments_are_refused_before_anything_moves(ur5: UR5, double: URControllerDouble) -> None:
    from pcnl_rig.errors import ConfigError

    with pytest.raises(ConfigError, match="speed"):
        ur5.insert(0.01, 5.0, 0.5)
    with pytest.raises(ConfigError, match="depth"):
        ur5.insert(float("nan"), 0.01, 0.5)
    assert not double.is_moving


def test_scheduled_faults_are_seeded_and_survivable() -> None:
    faults = URFaults(late_probability=0.05, late_max_cycles=3, jitter_s=0.001)
    with URControllerDouble(frequency_hz=500.0, faults=faults, seed=3) as d, make_ur5(d) as ur:
        states: list[RobotState] = []
        ur.subscribe(states.append)
        assert ur.insert(0.01, 0.02, 0.5).completed
        stamps = np.array([s.controller_time_s for s in states])
        # Late packages arrive late but in order, and none is lost.
        assert np.all(np.diff(stamps) > 0)
        assert round((stamps[-1] - stamps[0]) * 500) + 1 - len(stamps) <= d.overruns
        assert d.rtde.held_cycles > 0  # some really were held back (their stamps: tests/ur/test_ur_state_times.py)


def test_stop_falls_back_to_the_dashboard_when_rtde_is_down(double: URControllerDouble) -> None:
    # A 1 Hz watchdog: if the arm stops sooner, it was the dashboard's stop, not the watchdog.
    with make_ur5(double, watchdog_min_hz=1.0) as ur:
        ur.insert(0.1, 0.02, 0.5, wait=False)
        assert _wait_until(lambda: double.is_moving, 5)
        ur.rtde.close()
        ur.stop()
        assert _wait_until(lambda: not double.is_moving, 5)
        assert double.arm.last_stop_reason == "dashboard stop"


def test_scheduled_faults_happen_at_their_time() -> None:
    faults = URFaults(drop_connection_at_s=0.5, protective_stop_at_s=1.5)
    states: list[RobotState] = []
    with URControllerDouble(frequency_hz=500.0, faults=faults) as d, make_ur5(d) as ur:
        ur.subscribe(states.append)
        assert _wait_until(lambda: ur.rtde.reconnects >= 1, 5)
        assert _wait_until(lambda: ur.protective_stopped, 5)
        stop_t = d.arm.protective_stop_t
    # On the controller's own clock: the stop came on the first cycle at or after 1.5 s (a busy machine may make the
    # double skip cycles, never fire early), and the first package that shows it carries that cycle's time.
    assert stop_t is not None and stop_t >= 1.5
    seen = list(states)
    first = next(i for i, s in enumerate(seen) if s.protective_stopped)
    assert seen[first].controller_time_s == pytest.approx(UPTIME_AT_START_S + stop_t, abs=1e-9)
    assert first > 0 and seen[first - 1].controller_time_s < UPTIME_AT_START_S + 1.5


def test_emergency_stop_during_a_move_is_reported() -> None:
    with URControllerDouble(frequency_hz=500.0) as d, make_ur5(d) as ur:
        threading.Timer(0.3, d.inject_emergency_stop).start()
        with pytest.raises(DeviceFault, match="emergency stop"):
            ur.insert(0.05, 0.01, 0.5)
        # Reported from the first emergency-stopped state, while the arm still ramps down (a category 1 stop).
        assert _wait_until(lambda: not d.is_moving, 30)
        assert ur.latest_state is not None and ur.latest_state.emergency_stopped
        with pytest.raises(DeviceFault, match="not a protective stop"):
            ur.recover_protective_stop()


def test_unreachable_target_stops_the_program_with_a_message(ur5: UR5, double: URControllerDouble) -> None:
    with pytest.raises(DeviceFault, match="out of reach"):
        ur5.move_linear(Pose(1.5, 0.0, 0.3, 3.14159, 0.0, 0.0), 0.1, 1.0)
    assert not double.is_moving


def test_the_tools_tcp_offset_becomes_the_controllers_tcp() -> None:
    from pcnl_rig.config import ToolConfig

    # The installation's TCP is the bare flange; the rig file's tool puts the needle tip 200 mm out.
    with URControllerDouble(frequency_hz=500.0, tcp_offset=(0.0,) * 6) as d:
        flange = d.tcp_pose
        tool = ToolConfig(tcp_offset=(0.0, 0.0, 0.2, 0.0, 0.0, 0.0))
        with make_ur5(d, tool=tool) as ur:
            s = ur.latest_state
            assert s is not None
            # Needle pointing down: the tip is 200 mm below the flange.
            assert np.allclose(s.tcp_pose.position, flange.position + flange.tool_z() * 0.2, atol=1e-9)
            assert np.allclose(ur.forward_kinematics(s.q).position, s.tcp_pose.position, atol=1e-9)


def test_waiting_inside_a_state_callback_is_refused(ur5: UR5) -> None:
    from pcnl_rig.errors import RigError

    errors: list[Exception] = []
    done = threading.Event()

    def callback(s: RobotState) -> None:
        if done.is_set():
            return
        try:
            ur5.wait_motion_done(1.0)
        except RigError as err:
            errors.append(err)
        done.set()

    ur5.subscribe(callback)
    assert done.wait(5)
    assert errors and "state callback" in str(errors[0])
