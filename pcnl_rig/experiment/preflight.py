"""Preflight of a rig (``pcnl-rig check``): every device reached and questioned, nothing moved.

Each check is a :class:`Check` (ok / warn / fail, what was found, and for warn and fail the fix in a technician's
words).  The production drivers do the talking, with short timeouts and no reconnection, so an unplugged device fails
its check in seconds.  A check that cannot run because an earlier one failed (no dashboard, no sensor) is left out:
the failure that blocks it is the line to act on.

Nothing here moves the arm: the dashboard is only asked questions, the RTDE connections set up recipes and read one
package but never write an input, and no control program is uploaded.
"""

from __future__ import annotations

import math
import statistics
import threading
import time
from dataclasses import asdict, dataclass
from enum import StrEnum

from pcnl_rig.config import FT300Config, RigConfig, RobotConfig
from pcnl_rig.drivers.ft300.facade import FT300
from pcnl_rig.drivers.ur.control_program import ProgramLayout
from pcnl_rig.drivers.ur.dashboard import DashboardClient
from pcnl_rig.drivers.ur.modes import RobotMode, SafetyMode
from pcnl_rig.drivers.ur.rtde_client import RTDEClient
from pcnl_rig.drivers.ur.rtde_variables import UPPER_REGISTER_RANGE
from pcnl_rig.errors import RigError
from pcnl_rig.experiment.plan import INSERTION_AXIS
from pcnl_rig.records import Wrench, WrenchSample

#: A UR5's reach from the base (m), to the wrist: UR's datasheet figure.
UR5_REACH_M = 0.85
#: Height of the UR5's shoulder axis above the base (m): the reach is a sphere about it (DH d1).
UR5_SHOULDER_Z_M = 0.089159
#: The FT300's measuring range (N), each force axis.
FT300_RANGE_N = 300.0
#: The FT300's nominal stream rate and the band read as healthy (Hz); users report 62.5 Hz from bad set-ups.
FT300_RATE_HZ = 100.0
FT300_RATE_BAND_HZ = (90.0, 110.0)
#: A force spread (standard deviation, N) at rest above this means the needle is touched or shaking: the recommended
#: FT300 detection threshold (2 N; the datasheet's noise is 0.5–1.2 N).
AT_REST_SPREAD_N = 2.0


class Status(StrEnum):
    OK = "ok"
    WARN = "warn"
    FAIL = "fail"


@dataclass(frozen=True, slots=True)
class Check:
    """One preflight check.

    :param device: ``robot``, ``rtde``, ``ft300`` or ``limits``.
    :param name: what was checked (``remote control``, ``stream rate``, …).
    :param status: ok, warn (runs, but look at it) or fail (a run would be refused or fail).
    :param detail: what was found, with the address or value.
    :param fix: what to do about it (empty when ok).
    """

    device: str
    name: str
    status: Status
    detail: str
    fix: str = ""

    def as_dict(self) -> dict[str, str]:
        return {k: str(v) for k, v in asdict(self).items()}


@dataclass(frozen=True, slots=True)
class Preflight:
    """Every check of one rig, in the order they ran."""

    rig: str
    checks: tuple[Check, ...]

    @property
    def ok(self) -> bool:
        """True when no check failed (warnings allowed)."""
        return all(c.status is not Status.FAIL for c in self.checks)

    def failed(self) -> list[Check]:
        return [c for c in self.checks if c.status is Status.FAIL]

    def find(self, device: str, name: str) -> Check | None:
        return next((c for c in self.checks if c.device == device and c.name == name), None)


def run_preflight(rig: RigConfig, *, timeout_s: float = 3.0, stream_window_s: float = 1.0) -> Preflight:
    """Check the rig's controller, RTDE interface, force sensor and limits.  Moves nothing.

    :param timeout_s: the longest any one connection or reply may take.
    :param stream_window_s: how long the force stream is measured.
    """
    checks = [*dashboard_checks(rig.robot, timeout_s), *rtde_checks(rig.robot, timeout_s),
              *ft300_checks(rig.ft300, timeout_s, stream_window_s, rig.limits.max_force_n), *reach_checks(rig)]
    return Preflight(rig.name, tuple(checks))


# --- the controller's dashboard --------------------------------------------------------------------------------------

def dashboard_checks(robot: RobotConfig, timeout_s: float) -> list[Check]:
    """Reachable, software version, remote control, robot mode, safety, program state."""
    dash = DashboardClient(robot.host, robot.dashboard_port, timeout_s=timeout_s)
    try:
        dash.connect()
    except RigError as err:
        return [Check("robot", "dashboard reachable", Status.FAIL, str(err),
                      "switch the controller on and wait for PolyScope to finish booting; check [robot] host and "
                      "dashboard_port in the rig file and the network cable")]
    out = [Check("robot", "dashboard reachable", Status.OK, f"dashboard server at {dash.address}")]
    try:
        reply = dash.polyscope_version()
        version = parse_polyscope_version(reply)
        if version is None:
            out.append(Check("robot", "software version", Status.WARN, f"PolyscopeVersion answered {reply!r}",
                             "check the controller's software version on the pendant (About); it is assumed 3.x"))
            version = (3, 0)
        else:
            kind = "e-Series" if version[0] >= 5 else "CB3"
            out.append(Check("robot", "software version", Status.OK, f"{reply} ({kind})"))
        out.append(_remote_check(dash, version))
        out.append(_robot_mode_check(dash.robot_mode(), robot.power_on))
        if version >= (5, 4):
            out.append(_safety_check(dash.safety_status(), "safetystatus"))
        else:
            out.append(_safety_check(dash.safety_mode(), "safetymode"))
        out.append(_program_check(*dash.program_state()))
    except RigError as err:
        out.append(Check("robot", "dashboard queries", Status.FAIL, str(err),
                         "the controller stopped answering: check it is not rebooting, then run the check again"))
    finally:
        dash.quit()
    return out


def parse_polyscope_version(reply: str) -> tuple[int, int] | None:
    """``"URSoftware 5.11.0.108249 (…)"`` → ``(5, 11)``; None for a reply of another shape."""
    for word in reply.split():
        parts = word.split(".")
        if len(parts) >= 2 and parts[0].isdigit() and parts[1].isdigit():
            return int(parts[0]), int(parts[1])
    return None


def _remote_check(dash: DashboardClient, version: tuple[int, int]) -> Check:
    if version < (5, 6):
        return Check("robot", "remote control", Status.OK,
                     "not applicable: software before 5.6 has no local/remote mode")
    reply = dash.command("is in remote control").strip().lower()
    if reply == "true":
        return Check("robot", "remote control", Status.OK, "in remote control")
    if reply == "false":
        return Check("robot", "remote control", Status.FAIL, "the teach pendant is in local control",
                     "switch the pendant to remote control (top-right Local/Remote toggle; enable it first under "
                     "Settings > System > Remote Control)")
    return Check("robot", "remote control", Status.WARN, f"'is in remote control' answered {reply!r}",
                 "check on the pendant that remote control is on (Settings > System > Remote Control)")


def _robot_mode_check(mode: RobotMode, power_on: bool) -> Check:
    detail = f"robot mode {mode.name}"
    if mode == RobotMode.RUNNING:
        return Check("robot", "robot mode", Status.OK, detail + " (powered, brakes released)")
    if mode in (RobotMode.POWER_OFF, RobotMode.POWER_ON, RobotMode.IDLE):
        if power_on:
            return Check("robot", "robot mode", Status.WARN, detail,
                         "the run will power the arm on and release its brakes ([robot] power_on = true): keep the "
                         "arm clear")
        return Check("robot", "robot mode", Status.FAIL, detail,
                     "power the arm on and release the brakes on the pendant (or set [robot] power_on = true in the "
                     "rig file, with the arm clear)")
    if mode == RobotMode.BACKDRIVE:
        fix = "leave backdrive (freedrive) on the pendant, then release the brakes"
    elif mode == RobotMode.CONFIRM_SAFETY:
        fix = "confirm the safety configuration on the pendant"
    else:
        fix = "wait for the controller to finish booting or updating, then power on from the pendant"
    return Check("robot", "robot mode", Status.FAIL, detail, fix)


def _safety_check(mode: SafetyMode, command: str) -> Check:
    detail = f"{command}: {mode.name}"
    if mode == SafetyMode.NORMAL:
        return Check("robot", "safety", Status.OK, detail)
    if mode == SafetyMode.REDUCED:
        return Check("robot", "safety", Status.WARN, detail,
                     "the arm is in reduced mode (a safety plane or input): speeds are limited; check the safety "
                     "configuration if that is not intended")
    if mode == SafetyMode.PROTECTIVE_STOP:
        fix = ("inspect the cause of the protective stop, then unlock it on the pendant (or dashboard 'unlock "
               "protective stop', 5 s after the stop)")
    elif mode in (SafetyMode.ROBOT_EMERGENCY_STOP, SafetyMode.SYSTEM_EMERGENCY_STOP):
        fix = "release the emergency stop button, then reset the robot on the pendant and power it on"
    elif mode in (SafetyMode.SAFEGUARD_STOP, SafetyMode.AUTOMATIC_MODE_SAFEGUARD_STOP):
        fix = "clear the safeguard stop input (light curtain, door switch), then resume on the pendant"
    else:
        fix = "read the pendant's safety message, clear the cause and restart safety (Settings > Safety)"
    return Check("robot", "safety", Status.FAIL, detail, fix)


def _program_check(state: str, name: str) -> Check:
    detail = f"programState: {state} {name}".rstrip()
    if state == "STOPPED":
        return Check("robot", "program state", Status.OK, detail)
    return Check("robot", "program state", Status.WARN, detail,
                 "a program is running on the controller: a run stops it and starts its own control program; make "
                 "sure nobody else is using the arm (stop it on the pendant)")


# --- RTDE ------------------------------------------------------------------------------------------------------------

def rtde_checks(robot: RobotConfig, timeout_s: float) -> list[Check]:
    """Reachable and streaming, the protocol negotiated, the control program's input registers free."""
    probe = RTDEClient(robot.host, robot.rtde_port, outputs=("timestamp",), frequency_hz=robot.rtde_frequency_hz,
                       timeout_s=timeout_s, reconnect=False)
    try:
        probe.connect()
        probe.wait_for_package(0, timeout_s)
    except RigError as err:
        probe.close()
        fix = ("check [robot] host and rtde_port, the network, and that RTDE is enabled (e-Series: Settings > "
               "Security > Services); lower [robot] rtde_frequency_hz if the controller refused it (CB3: 125 Hz)")
        return [Check("rtde", "RTDE reachable", Status.FAIL, str(err), fix)]
    version = ".".join(map(str, probe.controller_version or ()))
    protocol = probe.protocol_version
    probe.close()
    out = [Check("rtde", "RTDE reachable", Status.OK,
                 f"RTDE at {probe.address} streams (controller {version}, {robot.rtde_frequency_hz:g} Hz)")]
    if protocol == 2:
        out.append(Check("rtde", "RTDE protocol", Status.OK, "protocol version 2 negotiated"))
    else:
        out.append(Check("rtde", "RTDE protocol", Status.WARN, f"protocol version {protocol} negotiated (controller "
                         "before 3.5)", "update the controller's software to 3.5 or later for RTDE protocol 2"))
    out.append(_register_check(robot, timeout_s))
    return out


def _register_check(robot: RobotConfig, timeout_s: float) -> Check:
    names = ProgramLayout(robot.register_base, robot.watchdog_min_hz).input_names()
    base = robot.register_base
    ints = [n for n in names if "int" in n]
    span = (f"input_int_register_{base}–{base + len(ints) - 1}, "
            f"input_double_register_{base}–{base + len(names) - len(ints) - 1}")
    # Setting up the inputs is how a controller tells whether another client holds them: it answers IN_USE.
    client = RTDEClient(robot.host, robot.rtde_port, outputs=("timestamp",), frequency_hz=robot.rtde_frequency_hz,
                        inputs=names, timeout_s=timeout_s, reconnect=False)
    try:
        client.connect()
    except RigError as err:
        low = [i for i in range(base, base + len(names)) if i not in UPPER_REGISTER_RANGE]
        if low:
            fix = (f"registers {low[0]}–{low[-1]} belong to a fieldbus adapter when EtherNet/IP, PROFINET or MODBUS "
                   f"is enabled: set [robot] register_base = 24 in the rig file, or disable the adapter in the "
                   f"installation")
        else:
            fix = ("another RTDE client (another pcnl-rig, ur_rtde, a URCap) holds these registers: close it, or "
                   "choose another [robot] register_base (24–40)")
        return Check("rtde", "input registers", Status.FAIL, f"{span}: {err}", fix)
    finally:
        client.close()
    return Check("rtde", "input registers", Status.OK, f"{span} free")


# --- the FT300 -------------------------------------------------------------------------------------------------------

def ft300_checks(cfg: FT300Config, timeout_s: float, window_s: float, max_force_n: float) -> list[Check]:
    """Reachable, identity, stream rate over ``window_s``, the reading at rest."""
    ft = FT300.from_config(cfg)
    ft.reconnect = False  # a preflight reports a lost link; it does not wait a minute for it to come back
    ft.close_timeout_s = min(ft.close_timeout_s, timeout_s)
    try:
        ft.open()
    except RigError as err:
        return [Check("ft300", "sensor reachable", Status.FAIL, str(err), _ft300_reach_fix(cfg))]
    out: list[Check] = []
    try:
        ident = ft.identity
        out += [Check("ft300", "sensor reachable", Status.OK, f"FT300 on {ft.backend.address}"),
               Check("ft300", "identity", Status.OK,
                     f"serial {ident.serial_number}, firmware {ident.firmware}, year {ident.year}")]
        out += _stream_checks(ft, timeout_s, window_s, max_force_n)
    finally:
        try:
            ft.close()
        except RigError as err:
            out.append(Check("ft300", "stream stopped", Status.FAIL, str(err),
                             "power-cycle the sensor: it may still be streaming and then ignores Modbus requests"))
    return out


def _ft300_reach_fix(cfg: FT300Config) -> str:
    if cfg.transport == "urcap":
        return ("check that Robotiq's FT URCap is installed and active on the controller, the sensor is on the tool "
                "connector, and [ft300] urcap_host, urcap_stream_port and urcap_command_port in the rig file")
    return ("plug in the USB RS-485 adapter and check the sensor's power and wiring; set [ft300] port to the "
            "adapter's device (ls /dev/ttyUSB* /dev/serial/by-id/), or port = \"auto\" to probe")


def _stream_checks(ft: FT300, timeout_s: float, window_s: float, max_force_n: float) -> list[Check]:
    samples: list[WrenchSample] = []
    lock = threading.Lock()
    first = threading.Event()
    window_open = threading.Event()

    def collect(sample: WrenchSample) -> None:
        first.set()
        if window_open.is_set():
            with lock:
                samples.append(sample)

    ft.subscribe(collect)
    try:
        ft.start_stream()
    except RigError as err:
        return [Check("ft300", "stream rate", Status.FAIL, f"the stream did not start: {err}",
                      "power-cycle the sensor, then run the check again")]
    if not first.wait(timeout_s):
        return [Check("ft300", "stream rate", Status.FAIL, f"no valid frame within {timeout_s:g} s of starting the "
                      "stream", "check the wiring (RS-485 A/B swapped?) and the baud rate ([ft300] baudrate = "
                      "19200), then power-cycle the sensor")]
    window_open.set()
    started = time.monotonic()
    time.sleep(window_s)  # the measurement itself: counting what arrives in a fixed window
    window_open.clear()
    elapsed = time.monotonic() - started
    with lock:
        got = list(samples)
    return [_rate_check(len(got) / elapsed, elapsed), _rest_check([s.wrench for s in got], max_force_n)]


def _rate_check(rate_hz: float, elapsed_s: float) -> Check:
    detail = f"{rate_hz:.1f} Hz over {elapsed_s:.2f} s (nominal {FT300_RATE_HZ:g} Hz)"
    lo, hi = FT300_RATE_BAND_HZ
    if lo <= rate_hz <= hi:
        return Check("ft300", "stream rate", Status.OK, detail)
    if rate_hz == 0:
        return Check("ft300", "stream rate", Status.FAIL, detail, "no valid frame arrived: check the wiring and "
                     "power-cycle the sensor")
    return Check("ft300", "stream rate", Status.WARN, detail,
                 "frames are lost or late: use a short, shielded RS-485 cable and a dedicated USB port, keep the "
                 "host unloaded, and check [ft300] baudrate = 19200")


def _rest_check(wrenches: list[Wrench], max_force_n: float) -> Check:
    if len(wrenches) < 2:
        return Check("ft300", "reading at rest", Status.FAIL, f"{len(wrenches)} sample(s): nothing to average",
                     "fix the stream first")
    axes = ("fx", "fy", "fz")
    mean = {a: statistics.fmean(getattr(w, a) for w in wrenches) for a in (*axes, "mx", "my", "mz")}
    spread = max(statistics.stdev(getattr(w, a) for w in wrenches) for a in axes)
    detail = (f"zero F ({mean['fx']:.2f}, {mean['fy']:.2f}, {mean['fz']:.2f}) N, M ({mean['mx']:.3f}, "
              f"{mean['my']:.3f}, {mean['mz']:.3f}) N·m; spread {spread:.2f} N over {len(wrenches)} samples")
    if spread > AT_REST_SPREAD_N:
        return Check("ft300", "reading at rest", Status.WARN, detail,
                     f"the force varies by more than {AT_REST_SPREAD_N:g} N at rest: make sure nothing touches the "
                     "needle or the cable and the table does not vibrate")
    worst = max(abs(mean[a]) for a in axes)
    if worst + max_force_n > FT300_RANGE_N:
        return Check("ft300", "reading at rest", Status.WARN, detail,
                     f"the sensor's offset ({worst:.1f} N) leaves less than [limits] max_force_n = {max_force_n:g} N "
                     f"of its ±{FT300_RANGE_N:g} N range: power-cycle the sensor, or lower max_force_n")
    return Check("ft300", "reading at rest", Status.OK, detail)


# --- limits against the arm's reach ----------------------------------------------------------------------------------

def reach_checks(rig: RigConfig) -> list[Check]:
    """Each bound of the rig's workspace box against the reach of the needle tip, needle down as every plan moves.

    The UR5 reaches :data:`UR5_REACH_M` about its shoulder; with the needle along :data:`~.plan.INSERTION_AXIS` the
    tip's reach is that sphere moved along the axis by the tool's length.  A bound the tip cannot reach never trips
    (a warning: tighten it to what it means); a box wholly out of reach leaves nothing to run (a failure).
    """
    centre = _tip_reach_centre(rig)
    ws = rig.limits.workspace
    out: list[Check] = []
    for i, axis in enumerate(("x", "y", "z")):
        lo, hi = getattr(ws, axis)
        reach_lo, reach_hi = centre[i] - UR5_REACH_M, centre[i] + UR5_REACH_M
        for side, value, inside in (("lower", lo, _at_least(lo, reach_lo)), ("upper", hi, _at_least(reach_hi, hi))):
            name = f"workspace {axis} {side}"
            detail = (f"[limits.workspace] {axis} {side} bound {value:g} m; the needle tip reaches {axis} "
                      f"{reach_lo:.3f} to {reach_hi:.3f} m")
            if inside:
                out.append(Check("limits", name, Status.OK, detail))
            else:
                bound = reach_lo if side == "lower" else reach_hi
                out.append(Check("limits", name, Status.WARN, detail,
                                 f"the arm cannot reach this bound, so it never trips: set it to {bound:.3f} m or "
                                 "closer, the limit you mean"))
    nearest = [min(max(c, lo), hi) for c, (lo, hi) in zip(centre, (ws.x, ws.y, ws.z), strict=True)]
    gap = math.dist(nearest, centre) - UR5_REACH_M
    if gap > 0:
        out.append(Check("limits", "workspace reachable", Status.FAIL,
                         f"no point of the workspace box is within the UR5's {UR5_REACH_M * 1000:.0f} mm reach "
                         f"({gap * 1000:.0f} mm short)", "correct [limits.workspace] in the rig file (metres, base "
                         "frame)"))
    else:
        out.append(Check("limits", "workspace reachable", Status.OK,
                         f"the workspace box meets the UR5's {UR5_REACH_M * 1000:.0f} mm reach"))
    return out


def _at_least(a: float, b: float) -> bool:
    # A bound exactly at the reach is within it (rounding of the figures must not warn).
    return a >= b - 1e-9


def _tip_reach_centre(rig: RigConfig) -> tuple[float, float, float]:
    length = math.dist(rig.tool.tcp_offset[:3], (0.0, 0.0, 0.0))
    shoulder = (0.0, 0.0, UR5_SHOULDER_Z_M)
    return (shoulder[0] + length * INSERTION_AXIS[0], shoulder[1] + length * INSERTION_AXIS[1],
            shoulder[2] + length * INSERTION_AXIS[2])

