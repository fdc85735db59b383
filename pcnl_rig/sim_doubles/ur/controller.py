"""The simulated UR controller: RTDE, dashboard and script servers around one simulated arm, stepped in real time.

The control loop runs at the controller's own cycle (8 ms as a CB3, 2 ms as an e-Series) on absolute deadlines:
each cycle it steps the URScript program's threads and the motion, tells the world where the TCP is, checks safety,
and sends the data packages.  Only this loop calls the world.
"""

from __future__ import annotations

import random
import sys
import threading
import time
from types import TracebackType

import numpy as np

from pcnl_rig.drivers.ur.control_program import ProgramLayout
from pcnl_rig.drivers.ur.rtde_codec import TextMessage
from pcnl_rig.errors import RigError
from pcnl_rig.records import Pose
from pcnl_rig.sim_doubles.ur.arm import SimArm
from pcnl_rig.sim_doubles.ur.dashboard_server import DashboardServer
from pcnl_rig.sim_doubles.ur.faults import URFaults
from pcnl_rig.sim_doubles.ur.rtde_server import DEFAULTS, RTDEServer
from pcnl_rig.sim_doubles.ur.secondary_server import ScriptServer
from pcnl_rig.sim_doubles.ur.urscript.parser import warm_parser
from pcnl_rig.sim_doubles.ur.world import MotionWorld
from pcnl_rig.timebase import monotonic_ns

DEFAULT_POSE = Pose(0.4, -0.1, 0.3, np.pi, 0.0, 0.0)
CB3_VERSION = (3, 15, 7, 106331)
E_SERIES_VERSION = (5, 11, 0, 108249)
#: The port numbers of a real controller (``controller_ports=True``); 30011–30013 are the read-only interfaces.
CONTROLLER_PORTS = {"dashboard": 29999, "primary": 30001, "secondary": 30002, "realtime": 30003, "rtde": 30004,
                    "primary_read_only": 30011, "secondary_read_only": 30012, "realtime_read_only": 30013}
#: Controller uptime at our start: a real controller has been up for a while.
UPTIME_AT_START_S = 1234.5
#: The interpreter's GIL switch interval while a double runs.  Python's default (5 ms) lets any other thread that
#: computes (a server thread compiling a 42 kB upload, a client in the same process) keep the control loop off the
#: GIL for more than two 2 ms cycles; a real controller's cycle is hard real time.
SWITCH_INTERVAL_S = 0.0005


class _SwitchInterval:
    """Lowers ``sys.setswitchinterval`` while any double runs, and restores the host's value after the last."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._users = 0
        self._saved = sys.getswitchinterval()

    def acquire(self) -> None:
        with self._lock:
            if self._users == 0:
                self._saved = sys.getswitchinterval()
                sys.setswitchinterval(min(self._saved, SWITCH_INTERVAL_S))
            self._users += 1

    def release(self) -> None:
        with self._lock:
            self._users -= 1
            if self._users == 0:
                sys.setswitchinterval(self._saved)


_SWITCH = _SwitchInterval()


#: The register lists a recipe can ask for, in ``_Values``' snapshot order, and the number of registers of each.
_REGISTER_LISTS = (("output_int_register_", "output_ints", 48), ("output_double_register_", "output_doubles", 48),
                   ("input_int_register_", "input_ints", 48), ("input_double_register_", "input_doubles", 48),
                   ("output_bit_register_", "output_bits", 128), ("input_bit_register_", "input_bits", 128))
#: Register name → (list in the snapshot, index): ur_rtde's recipes ask for dozens of registers every cycle.
_REGISTER_AT = {f"{prefix}{i}": (k, i) for k, (prefix, _, n) in enumerate(_REGISTER_LISTS) for i in range(n)}


class _Values(dict[str, object]):
    """One cycle's output values; registers and unsimulated variables are looked up only when a recipe asks."""

    def __init__(self, fixed: dict[str, object], arm: SimArm) -> None:
        super().__init__(fixed)
        self._regs: list[list[int] | list[float] | list[bool]] = [
            list(getattr(arm, attr)) for _, attr, _ in _REGISTER_LISTS]

    def __missing__(self, name: str) -> object:
        at = _REGISTER_AT.get(name)
        value = self._regs[at[0]][at[1]] if at is not None else DEFAULTS[name]
        self[name] = value  # the next client's recipe finds it directly
        return value


class URControllerDouble:
    """A wire-level simulated UR5 controller on 127.0.0.1.

    :param world: the shared world (free space by default).
    :param frequency_hz: 125 (a CB3) or 500 (an e-Series); also decides the reported controller version.
    :param seed: seeds every random fault.
    :param faults: scheduled faults and impairments.
    :param initial_pose: TCP pose at start.
    :param tcp_offset: the installation's TCP (flange → needle tip); defaults to the rig's default tool.
    :param protective_stop_force_n: a tool force above this triggers a protective stop.
    :param powered: start powered and with brakes released.
    :param clock_drift_ppm: the controller clock runs this much slow (positive) against the host: its cycle lasts
        (1 + drift) host periods (tests clock alignment).
    :param rtde_protocols: RTDE protocol versions accepted ((1,) is a controller older than 3.5).
    :param controller_ports: listen on a real controller's port numbers (29999, 30001–30004, 30011–30013) instead
        of the ports given (ephemeral by default); use a loopback address of its own (127.0.0.2, …).
    """

    def __init__(self, world: MotionWorld | None = None, *, frequency_hz: float = 125.0, seed: int = 0,
                 faults: URFaults | None = None, host: str = "127.0.0.1", rtde_port: int = 0,
                 dashboard_port: int = 0, secondary_port: int = 0, initial_pose: Pose = DEFAULT_POSE,
                 tcp_offset: tuple[float, ...] = (0.0, 0.0, 0.262, 0.0, 0.0, 0.0),
                 protective_stop_force_n: float = 150.0, powered: bool = True,
                 clock_drift_ppm: float = 0.0, rtde_protocols: tuple[int, ...] = (1, 2),
                 controller_ports: bool = False) -> None:
        if frequency_hz not in (125.0, 500.0):
            raise RigError(f"frequency_hz = {frequency_hz}: the double runs as a CB3 (125) or an e-Series (500)")
        self.frequency_hz = float(frequency_hz)
        self.period_ns = round(1e9 / frequency_hz)
        self.faults = faults or URFaults()
        self.host = host
        self.version = E_SERIES_VERSION if frequency_hz == 500.0 else CB3_VERSION
        self.arm = SimArm(world, initial_pose, tcp_offset, protective_stop_force_n, powered, 1.0 / self.frequency_hz)
        self._rng = random.Random(seed)
        self._remote = self.faults.remote_control
        self._drift = clock_drift_ppm * 1e-6
        polyscope = f"URSoftware {'.'.join(str(v) for v in self.version)} (simulated)"
        ports = dict.fromkeys(CONTROLLER_PORTS, 0)
        ports.update(rtde=rtde_port, dashboard=dashboard_port, secondary=secondary_port)
        if controller_ports:
            ports = dict(CONTROLLER_PORTS)
        period_s = 1.0 / self.frequency_hz
        remote = self.remote_control
        self.rtde = RTDEServer(self.arm, host, ports["rtde"], self.frequency_hz, self.version,
                               self.faults.fieldbus_registers, rtde_protocols)
        self.dashboard = DashboardServer(self.arm, host, ports["dashboard"], self.version[0], polyscope, remote)
        self.primary = ScriptServer(self.arm, host, ports["primary"], remote, period_s, "primary")
        self.secondary = ScriptServer(self.arm, host, ports["secondary"], remote, period_s, "secondary")
        self.realtime = ScriptServer(self.arm, host, ports["realtime"], remote, period_s, "realtime", messages=False)
        self.read_only = [ScriptServer(self.arm, host, ports[f"{name}_read_only"], remote, period_s,
                                       f"{name}-read-only", messages=name != "realtime", read_only=True)
                          for name in ("primary", "secondary", "realtime")]
        self._servers = [self.rtde, self.dashboard, self.primary, self.secondary, self.realtime, *self.read_only]
        self._message_servers = [self.primary, self.secondary, self.read_only[0], self.read_only[1]]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="ur-double-control", daemon=True)
        self._stall_until_cycle = -1
        self._hold: tuple[threading.Event, threading.Event] | None = None
        self._pending_drop = threading.Event()
        self._pending_pstop = threading.Event()
        self._pending_estop = threading.Event()
        self._fired: set[str] = set()
        self._lateness: list[int] = []
        self._lateness_lock = threading.Lock()
        self.cycles = 0
        self.overruns = 0
        self._started = threading.Event()
        self._switching = False

    # --- lifecycle ---------------------------------------------------------------------------------------------

    def __enter__(self) -> URControllerDouble:
        self.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def start(self) -> None:
        """Start the servers and the control loop."""
        warm_parser()  # building the URScript parser takes a while: not while the loop runs
        if not self._switching:
            self._switching = True
            _SWITCH.acquire()
        for server in self._servers:
            server.start()
        self._thread.start()
        self._started.wait(5)

    def close(self) -> None:
        """Stop the loop and close every server and connection."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        for server in self._servers:
            server.close()
        if self._switching:
            self._switching = False
            _SWITCH.release()

    @property
    def rtde_port(self) -> int:
        return self.rtde.port

    @property
    def dashboard_port(self) -> int:
        return self.dashboard.port

    @property
    def secondary_port(self) -> int:
        return self.secondary.port

    @property
    def primary_port(self) -> int:
        return self.primary.port

    @property
    def realtime_port(self) -> int:
        return self.realtime.port

    def remote_control(self) -> bool:
        """Whether the pendant is in remote control now."""
        return self._remote

    def endpoints(self) -> dict[str, object]:
        """Where the double listens (what ``sim serve`` prints)."""
        return {"host": self.host, "rtde_port": self.rtde_port, "dashboard_port": self.dashboard_port,
                "secondary_port": self.secondary_port, "primary_port": self.primary_port,
                "realtime_port": self.realtime_port,
                "read_only_ports": [s.port for s in self.read_only], "rtde_frequency_hz": self.frequency_hz,
                "controller_version": ".".join(str(v) for v in self.version)}

    # --- observation -------------------------------------------------------------------------------------------

    @property
    def tcp_pose(self) -> Pose:
        with self.arm.lock:
            return self.arm.pose

    @property
    def tcp_speed(self) -> tuple[float, ...]:
        with self.arm.lock:
            return tuple(float(v) for v in self.arm.speed)

    @property
    def is_moving(self) -> bool:
        with self.arm.lock:
            return self.arm.moving

    @property
    def program_running(self) -> bool:
        with self.arm.lock:
            return self.arm.program is not None

    def send_lateness_ns(self) -> np.ndarray:
        """How late each cycle's packages went out against their absolute deadline (ns), since start."""
        with self._lateness_lock:
            return np.asarray(self._lateness, dtype=np.int64)

    # --- fault injection ---------------------------------------------------------------------------------------

    def inject_protective_stop(self) -> None:
        """Trigger a protective stop on the next cycle."""
        self._pending_pstop.set()

    def inject_emergency_stop(self) -> None:
        """Press the robot emergency stop on the next cycle."""
        self._pending_estop.set()

    def inject_program_stop(self) -> None:
        """Stop the running program now, as the pendant's stop button (or the dashboard's ``stop``) does."""
        with self.arm.lock:
            self.arm.stop_program("stopped by the operator (injected)")

    def release_emergency_stop(self) -> None:
        with self.arm.lock:
            self.arm.release_emergency_stop()

    def drop_connections(self) -> None:
        """Close every client connection now (servers keep listening)."""
        self._pending_drop.set()
        for server in self._servers:
            server.drop_all()

    def stall_stream(self, seconds: float) -> None:
        """Send no data packages for ``seconds`` (connections stay open)."""
        self._stall_until_cycle = self.cycles + int(seconds * self.frequency_hz)

    def hold_off(self, release: threading.Event) -> threading.Event:
        """Hold the control loop off the CPU until ``release`` is set, as a busy test machine does to the double.

        Returns an event set once the loop is held (between two cycles).  The sockets keep serving meanwhile.
        """
        held = threading.Event()
        self._hold = (held, release)
        return held

    def set_remote_control(self, remote: bool) -> None:
        """Switch the pendant between remote (True) and local (False) control."""
        self._remote = remote

    def set_tool_force_limit(self, newtons: float) -> None:
        with self.arm.lock:
            self.arm.protective_stop_force_n = newtons

    # --- the control loop --------------------------------------------------------------------------------------

    def _scheduled_faults(self, t: float) -> None:
        # Each scheduled fault fires once, on the first cycle at or after its time (even if the double skipped the
        # exact cycle while it was descheduled).
        f = self.faults
        for name, at, action in (("drop", f.drop_connection_at_s, self.drop_connections),
                                 ("stall", f.stall_at_s, lambda: self.stall_stream(f.stall_s)),
                                 ("pstop", f.protective_stop_at_s, self._pending_pstop.set),
                                 ("estop", f.emergency_stop_at_s, self._pending_estop.set),
                                 ("stop", f.stop_program_at_s, self.inject_program_stop)):
            if at is not None and t >= at and name not in self._fired:
                self._fired.add(name)
                action()

    def _values(self, arm: SimArm, cycle: int) -> dict[str, object]:
        pose = tuple(arm.pose.as_list())
        speed = tuple(float(v) for v in arm.speed)
        values: dict[str, object] = {
            "timestamp": UPTIME_AT_START_S + cycle / self.frequency_hz,
            "actual_q": arm.q, "target_q": arm.q, "actual_qd": arm.qd, "target_qd": arm.qd,
            "actual_TCP_pose": pose, "target_TCP_pose": pose,
            "actual_TCP_speed": speed, "target_TCP_speed": speed,
            "actual_TCP_force": (0.0, 0.0, arm.force_n, 0.0, 0.0, 0.0), "tcp_force_scalar": arm.force_n,
            "robot_mode": int(arm.robot_mode), "safety_mode": int(arm.safety_mode),
            "safety_status": int(arm.safety_mode), "runtime_state": int(arm.runtime_state),
            "robot_status_bits": arm.robot_status_bits, "safety_status_bits": arm.safety_status_bits,
            "speed_scaling": 1.0, "target_speed_fraction": 1.0,
            "joint_mode": (253,) * 6 if arm.robot_mode == 7 else (236,) * 6,
            "actual_execution_time": 0.3, "actual_main_voltage": 48.0, "actual_robot_voltage": 48.0,
            "joint_temperatures": (30.0,) * 6, "payload": 0.25, "actual_tool_accelerometer": (0.0, 0.0, -9.81),
        }
        return _Values(values, arm)

    def _loop(self) -> None:
        start = monotonic_ns()
        period = self.period_ns * (1.0 + self._drift)
        cycle = 0
        self._started.set()
        while not self._stop.is_set():
            if self._hold is not None:
                (held, release), self._hold = self._hold, None
                held.set()
                release.wait()
            deadline = start + int(cycle * period)
            now = monotonic_ns()
            if deadline > now:
                time.sleep((deadline - now) / 1e9)
            elif now - deadline > 2 * self.period_ns:
                # Far behind (the machine was busy): skip the missed cycles, as a controller short of resources
                # skips packages and sends only the latest.
                skipped = int((now - deadline) // int(period))
                self.overruns += skipped
                cycle += skipped
                deadline = start + int(cycle * period)
                # The double itself was descheduled (a busy test machine), so it could not read inputs either:
                # do not let its own stall trip the host's watchdog.
                with self.arm.lock:
                    self.arm.forgive(skipped / self.frequency_hz)
            self._cycle(cycle, deadline)
            with self._lateness_lock:
                self._lateness.append(monotonic_ns() - deadline)
                if len(self._lateness) > 600_000:
                    del self._lateness[:100_000]
            cycle += 1
            self.cycles = cycle

    def _cycle(self, cycle: int, t_mono_ns: int) -> None:
        t = cycle / self.frequency_hz
        self._scheduled_faults(t)
        arm = self.arm
        with arm.lock:
            if self._pending_pstop.is_set():
                self._pending_pstop.clear()
                arm.protective_stop("injected", at_s=t)  # this cycle's time, also after a skip of cycles
            if self._pending_estop.is_set():
                self._pending_estop.clear()
                arm.emergency_stop()
            arm.step(t, t_mono_ns)
            values = self._values(arm, cycle)
            messages: list[TextMessage] = list(arm.messages)
            arm.messages.clear()
            robot_messages = b"".join(arm.robot_messages)
            arm.robot_messages.clear()
        if robot_messages:
            for server in self._message_servers:
                server.broadcast(robot_messages)
        if self.faults.jitter_s > 0:
            time.sleep(self._rng.uniform(0.0, min(self.faults.jitter_s, 0.9 / self.frequency_hz)))
        hold = 0
        if self.faults.late_probability > 0 and self._rng.random() < self.faults.late_probability:
            hold = self._rng.randint(1, max(1, self.faults.late_max_cycles))
        self.rtde.publish(cycle, values, messages, cycle >= self._stall_until_cycle, hold)


__all__ = ["ProgramLayout", "URControllerDouble"]
