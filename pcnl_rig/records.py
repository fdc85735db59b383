"""Small typed records that cross parts: wrenches, poses, robot state.

Frozen dataclasses with slots: safe to hand between threads.  Units are SI (N, N·m, m, rad, s) unless a field
name says otherwise.  The records a driver creates at 500 Hz (:class:`Pose`, :class:`RobotState`) also have a
``fast`` constructor: all fields positional, slots set directly (a frozen dataclass's ``__init__`` goes through
``object.__setattr__`` once per field, three times the cost); the result is the same frozen record.
Poses follow UR's convention: position plus rotation vector (axis × angle), in the robot base frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import numpy as np


def _slot_constructor(cls: type) -> Callable[..., Any]:
    """A positional constructor of the frozen slots dataclass ``cls`` that sets its slots directly.

    Generated from the fields (our own text, names only): one unrolled call of each slot's setter, no defaults, no
    checks, so the driver's receive path builds a record in a third of ``__init__``'s time.  The instance is
    indistinguishable from one built by ``__init__`` (equal, hashable where the record is, frozen).
    """
    names = [f.name for f in fields(cls)]
    scope: dict[str, Any] = {"_new": object.__new__, "_cls": cls}
    scope.update({f"_set_{n}": getattr(cls, n).__set__ for n in names})
    body = "".join(f"    _set_{n}(o, {n})\n" for n in names)
    exec(f"def fast({', '.join(names)}):\n    o = _new(_cls)\n{body}    return o\n", scope)
    return scope["fast"]


@dataclass(frozen=True, slots=True)
class Wrench:
    """Force (N) and moment (N·m) in the frame named by the producer (the FT300 sensor frame unless stated)."""

    fx: float = 0.0
    fy: float = 0.0
    fz: float = 0.0
    mx: float = 0.0
    my: float = 0.0
    mz: float = 0.0

    @classmethod
    def from_seq(cls, values: list[float] | tuple[float, ...] | np.ndarray) -> Wrench:
        fx, fy, fz, mx, my, mz = (float(v) for v in values)
        return cls(fx, fy, fz, mx, my, mz)

    def as_tuple(self) -> tuple[float, float, float, float, float, float]:
        return (self.fx, self.fy, self.fz, self.mx, self.my, self.mz)

    def __sub__(self, other: Wrench) -> Wrench:
        return Wrench(*(a - b for a, b in zip(self.as_tuple(), other.as_tuple(), strict=True)))

    def __add__(self, other: Wrench) -> Wrench:
        return Wrench(*(a + b for a, b in zip(self.as_tuple(), other.as_tuple(), strict=True)))

    @property
    def force_norm(self) -> float:
        return float(np.sqrt(self.fx**2 + self.fy**2 + self.fz**2))


@dataclass(frozen=True, slots=True)
class WrenchSample:
    """One force-torque sample: host monotonic ns at receipt and the wrench (N, N·m)."""

    t_mono_ns: int
    wrench: Wrench


@dataclass(frozen=True, slots=True)
class Pose:
    """A TCP pose: position (m) and rotation vector (rad), UR convention, in the robot base frame."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    rx: float = 0.0
    ry: float = 0.0
    rz: float = 0.0

    #: ``Pose.fast(x, y, z, rx, ry, rz)``: the same pose, built faster (see the module docstring).
    fast: ClassVar[Callable[..., Pose]]

    @classmethod
    def from_seq(cls, values: list[float] | tuple[float, ...] | np.ndarray) -> Pose:
        x, y, z, rx, ry, rz = (float(v) for v in values)
        return cls(x, y, z, rx, ry, rz)

    def as_list(self) -> list[float]:
        return [self.x, self.y, self.z, self.rx, self.ry, self.rz]

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z])

    @property
    def rotvec(self) -> np.ndarray:
        return np.array([self.rx, self.ry, self.rz])

    def rotation_matrix(self) -> np.ndarray:
        """3×3 rotation matrix of the rotation vector (Rodrigues)."""
        return rotvec_to_matrix(self.rotvec)

    def tool_z(self) -> np.ndarray:
        """Unit vector of the tool's z axis (the insertion axis) in the base frame."""
        return self.rotation_matrix()[:, 2]

    def quaternion_xyzw(self) -> tuple[float, float, float, float]:
        """Orientation as a unit quaternion (x, y, z, w), for Foxglove and rerun."""
        v = self.rotvec
        angle = float(np.linalg.norm(v))
        if angle < 1e-12:
            return (0.0, 0.0, 0.0, 1.0)
        axis = v / angle
        s = np.sin(angle / 2)
        return (float(axis[0] * s), float(axis[1] * s), float(axis[2] * s), float(np.cos(angle / 2)))

    def translated(self, delta_m: np.ndarray | list[float]) -> Pose:
        """The same orientation, moved by ``delta_m`` (base frame)."""
        d = np.asarray(delta_m, dtype=float)
        # Plain floats, not numpy scalars: poses are formatted into URScript and JSON.
        return Pose(float(self.x + d[0]), float(self.y + d[1]), float(self.z + d[2]), self.rx, self.ry, self.rz)

    def along_tool_z(self, distance_m: float) -> Pose:
        """The pose moved ``distance_m`` along its own tool z axis (what ``pose_trans(p, p[0,0,d,0,0,0])`` gives)."""
        return self.translated(self.tool_z() * distance_m)


def rotvec_to_matrix(v: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (Rodrigues' formula)."""
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.eye(3)
    k = np.asarray(v, dtype=float) / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * (kx @ kx)


def matrix_to_rotvec(r: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix (inverse of :func:`rotvec_to_matrix`)."""
    from scipy.spatial.transform import Rotation

    return np.asarray(Rotation.from_matrix(r).as_rotvec())


@dataclass(frozen=True, slots=True)
class RobotState:
    """One state package from the arm, stamped on the host clock at the controller's sampling time.

    :param t_mono_ns: host monotonic ns when the controller sampled it (its timestamp mapped to the host clock, never
        after receipt).
    :param controller_time_s: the controller's own ``timestamp`` (uptime, s), kept beside host time.
    """

    t_mono_ns: int
    controller_time_s: float
    tcp_pose: Pose
    tcp_speed: tuple[float, ...] = (0.0,) * 6
    q: tuple[float, ...] = (0.0,) * 6
    qd: tuple[float, ...] = (0.0,) * 6
    robot_mode: int = -1
    safety_mode: int = 1
    runtime_state: int = 1
    robot_status_bits: int = 0
    safety_status_bits: int = 0
    program_state: int = 0
    extra: dict[str, object] = field(default_factory=dict)

    #: ``RobotState.fast(...)``: every field positional, in declaration order (``extra`` too); the same record,
    #: built faster (see the module docstring).
    fast: ClassVar[Callable[..., RobotState]]

    @property
    def protective_stopped(self) -> bool:
        return self.safety_mode == 3 or bool(self.safety_status_bits & (1 << 2))

    @property
    def emergency_stopped(self) -> bool:
        return self.safety_mode in (6, 7) or bool(self.safety_status_bits & ((1 << 5) | (1 << 6) | (1 << 7)))


Pose.fast = staticmethod(_slot_constructor(Pose))
RobotState.fast = staticmethod(_slot_constructor(RobotState))
