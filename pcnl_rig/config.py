"""The rig configuration file (TOML): where the devices are, how the needle is mounted, the rig's hard limits.

The rig file describes the *hardware* and is shared by every protocol run on it; a protocol's own limits may only be
tighter than these (checked by the experiment's validation).  See ``rigs/example.toml`` for a documented example.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, PrivateAttr, model_validator

from pcnl_rig.resources import resolve_shipped
from pcnl_rig.validation import StrictModel as FrozenModel
from pcnl_rig.validation import load_toml_model, validate

Port = Annotated[int, Field(ge=1, le=65535)]
Vec3 = tuple[float, float, float]
#: A position in the base frame (m): a UR5 reaches 0.85 m, so anything beyond 2 m is a typo (mm for m).
Coord = Annotated[float, Field(ge=-2.0, le=2.0)]
#: A tool-frame offset (m) and rotation-vector component (rad).
Offset = Annotated[float, Field(ge=-1.0, le=1.0)]
Angle = Annotated[float, Field(ge=-2 * math.pi, le=2 * math.pi)]
Vec6 = tuple[Offset, Offset, Offset, Angle, Angle, Angle]


class RobotConfig(FrozenModel):
    """The UR controller's network interfaces."""

    host: str = Field(default="127.0.0.1", min_length=1, max_length=253, pattern=r"^[A-Za-z0-9.:_-]+$")
    rtde_port: Port = 30004
    dashboard_port: Port = 29999
    secondary_port: Port = 30002
    #: RTDE output frequency: ≤ 125 Hz on a CB3, ≤ 500 Hz on an e-Series.
    rtde_frequency_hz: float = Field(default=125.0, gt=0, le=500)
    #: First RTDE input/output register the control program uses (24–47 is the range meant for external clients;
    #: 0–23 are taken by EtherNet/IP when it is enabled).
    register_base: int = Field(default=24, ge=0, le=40)
    #: The control program stops the arm when the host updates its inputs less often than this.
    watchdog_min_hz: float = Field(default=10.0, ge=1, le=500)
    connect_timeout_s: float = Field(default=5.0, gt=0, le=120)
    #: Power on and release the brakes when connecting (through the dashboard).
    power_on: bool = False
    _stale_cycles: int = PrivateAttr(default=13)

    @property
    def stale_cycles(self) -> int:
        """Missed cycles the RTDE client calls stale — for its own log and reconnect only.  Derived from the rig's
        one robot-stream limit, ``[limits] robot_stale_s``, which the safety monitor alone enforces."""
        return self._stale_cycles


class FT300Config(FrozenModel):
    """How to reach the FT300: its serial port (USB RS-485 adapter), or Robotiq's URCap sockets on the UR."""

    transport: Literal["serial", "urcap"] = "serial"
    #: A device path (``/dev/ttyUSB0``), ``auto`` (probe candidate ports), or a pyserial URL.
    port: str = Field(default="auto", min_length=1, max_length=255, pattern=r"^[^\x00-\x1f]+$")
    baudrate: int = Field(default=19200, ge=1200, le=115200)
    slave_id: int = Field(default=9, ge=1, le=247)
    urcap_host: str = Field(default="127.0.0.1", min_length=1, max_length=253, pattern=r"^[A-Za-z0-9.:_-]+$")
    urcap_stream_port: Port = 63351
    urcap_command_port: Port = 63350
    #: Samples averaged by software zeroing.
    zero_samples: int = Field(default=100, ge=1, le=10000)
    _stall_timeout_s: float = PrivateAttr(default=0.1)

    @property
    def stall_timeout_s(self) -> float:
        """No frame for this long is a stall to the driver (its log and reconnect only): the rig's one force-stream
        limit, ``[limits] force_stale_s``, which the safety monitor alone enforces."""
        return self._stall_timeout_s


class ToolConfig(FrozenModel):
    """The needle and sensor mounted on the wrist."""

    #: TCP offset from the flange to the needle tip: x, y, z (m), rx, ry, rz (rad).
    tcp_offset: Vec6 = (0.0, 0.0, 0.262, 0.0, 0.0, 0.0)
    #: Sensor frame relative to the flange: x, y, z (m), rx, ry, rz (rad).  The FT300 sits on the flange.
    sensor_frame: Vec6 = (0.0, 0.0, 0.0375, 0.0, 0.0, 0.0)
    needle_length_mm: float = Field(default=200.0, gt=0, le=500)
    needle_gauge: int = Field(default=18, ge=10, le=34)
    #: Mass of everything hanging below the sensor (adapter + needle holder + needle), kg.
    payload_kg: float = Field(default=0.25, ge=0, le=5)


class Workspace(FrozenModel):
    """An axis-aligned box (base frame, m) the TCP must stay in."""

    x: tuple[Coord, Coord] = (-0.8, 0.8)
    y: tuple[Coord, Coord] = (-0.8, 0.8)
    z: tuple[Coord, Coord] = (-0.2, 0.9)

    @model_validator(mode="after")
    def _ordered(self) -> Workspace:
        for axis in ("x", "y", "z"):
            lo, hi = getattr(self, axis)
            if lo >= hi:
                raise ValueError(f"{axis}: lower bound {lo} must be below upper bound {hi}; allowed: [lower, upper] "
                                 "with lower < upper")
        return self

    def contains(self, xyz: Vec3 | list[float]) -> bool:
        return all(lo <= v <= hi for v, (lo, hi) in zip(xyz, (self.x, self.y, self.z), strict=True))


class LimitsConfig(FrozenModel):
    """The rig's hard limits: no protocol may exceed them."""

    #: Largest axial force magnitude on the needle (N); the FT300's range is ±300 N.
    max_force_n: float = Field(default=60.0, gt=0, le=300)
    #: Largest insertion depth below a gel surface (mm).
    max_depth_mm: float = Field(default=160.0, gt=0, le=300)
    #: Largest TCP speed (mm/s) — the thesis inserted at 20 mm/s.
    max_speed_mm_s: float = Field(default=200.0, gt=0, le=1000)
    #: Largest TCP acceleration (mm/s²).
    max_acceleration_mm_s2: float = Field(default=2000.0, gt=0, le=10000)
    #: A force stream with no sample for this long trips the run (s): the one limit of the force stream.
    force_stale_s: float = Field(default=0.1, gt=0, le=5)
    #: A robot state stream with no package for this long trips the run (s): the one limit of the robot stream.
    robot_stale_s: float = Field(default=0.1, gt=0, le=5)
    workspace: Workspace = Workspace()


class GelVolumeConfig(FrozenModel):
    """One gel volume on the table, when the rig knows where its gel is (``[[gel]]``)."""

    name: str = Field(min_length=1, max_length=40, pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
    #: The entry site on the volume's flat surface (base frame, m).
    entry_m: tuple[Coord, Coord, Coord]
    #: Half-width of the volume's footprint around the entry site (m).
    radius_m: float = Field(default=0.03, gt=0, le=1)
    #: Gel thickness below the surface (m).
    depth_m: float = Field(default=0.20, gt=0, le=1)
    #: The surface's outward normal (base frame, unit vector).
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)


class RigConfig(FrozenModel):
    """A whole rig file."""

    name: str = Field(default="pcnl-rig", min_length=1, max_length=80)
    robot: RobotConfig = RobotConfig()
    ft300: FT300Config = FT300Config()
    tool: ToolConfig = ToolConfig()
    limits: LimitsConfig = LimitsConfig()
    #: Where the gel is, when the rig knows it: the simulated rig writes its scene here, so a dry run can name the
    #: sites with no gel under them.  A hardware rig file leaves it out (only the run's no-contact check can tell).
    gel: tuple[GelVolumeConfig, ...] | None = None

    @model_validator(mode="after")
    def _stream_limits(self) -> RigConfig:
        # One limit per stream, in [limits]; the drivers' own stall detection follows it (copies: defaults are shared).
        robot, ft300 = self.robot.model_copy(), self.ft300.model_copy()
        robot._stale_cycles = max(2, math.ceil(self.limits.robot_stale_s * robot.rtde_frequency_hz))
        ft300._stall_timeout_s = self.limits.force_stale_s
        object.__setattr__(self, "robot", robot)
        object.__setattr__(self, "ft300", ft300)
        return self


def load_rig(path: str | Path) -> RigConfig:
    """Load and validate a rig file (or a shipped one by name, e.g. ``rigs/example.toml``:
    :func:`~pcnl_rig.resources.resolve_shipped`).

    :raises ConfigError: naming the file, the field, the value and the allowed range.
    """
    return load_toml_model(RigConfig, resolve_shipped(path, "rig"))


def rig_from_dict(data: dict[str, object], source: str = "<rig>") -> RigConfig:
    """Validate a rig configuration given as a mapping (e.g. built by ``SimRig``)."""
    return validate(RigConfig, dict(data), source)


def rig_to_toml(rig: RigConfig) -> str:
    """Render a rig configuration as TOML (what ``pcnl-rig sim serve`` prints for other tools)."""
    lines = [f'name = "{rig.name}"', ""]
    for section in ("robot", "ft300", "tool", "limits"):
        model = getattr(rig, section)
        lines.append(f"[{section}]")
        nested = []
        for key, value in model.model_dump().items():
            if isinstance(value, dict):
                nested.append((key, value))
                continue
            lines.append(f"{key} = {_toml_value(value)}")
        for key, table in nested:
            lines.append("")
            lines.append(f"[{section}.{key}]")
            for k, v in table.items():
                lines.append(f"{k} = {_toml_value(v)}")
        lines.append("")
    for volume in rig.gel or ():
        lines.append("[[gel]]")
        lines += [f"{key} = {_toml_value(value)}" for key, value in volume.model_dump().items()]
        lines.append("")
    return "\n".join(lines)


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)
