"""The simulated rig's world: the gel scene, the needle in it, and the wrench the sensor feels.

One :class:`World` is shared by the simulated UR controller and the simulated FT300, so the sensor feels what the arm
does.  The UR double calls :meth:`World.set_tcp` every control cycle (it implements the double's ``MotionWorld``
protocol); the FT300 double calls :meth:`World.wrench_at` at 100 Hz (its ``WrenchSource`` protocol).

Geometry: the needle lies along the tool z axis and the TCP is the needle tip.  Each gel volume of the
:class:`GelScene` has a flat surface with an outward normal (default +z of the base frame) and an entry site on it; the
tip depth is its distance below the surface of the volume whose footprint it is in.  Each volume owns one model
stepper, so every volume remembers its own puncture history ("fresh gel" per volume, as in the thesis' second setup).

Sign convention (documented for the driver and the runner): the wrench is the force the needle exerts on the sensor,
in the sensor frame (z along the needle, pointing from the flange to the tip).  Insertion resistance pushes the needle
back towards the flange, so it shows as *negative* ``fz``; the runner's axial force is ``-fz`` of the zeroed wrench.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from pcnl_rig import model
from pcnl_rig.config import GelVolumeConfig, ToolConfig
from pcnl_rig.records import Pose, Wrench, rotvec_to_matrix
from pcnl_rig.timebase import monotonic_ns

if TYPE_CHECKING:
    from pcnl_rig.model import ModelParams, StepOutput

GRAVITY_M_S2 = 9.81


#: Model steps kept for sensor reads at past times: ~1 s of 2 ms steps, as far back as the FT300 double catches up.
HISTORY_STATES = 512
#: Longest a sensor read waits for the arm to reach the read's time (s, on the host clock since the arm's newest
#: cycle): the UR double held off the CPU catches up within this; an arm that stopped being stepped (its double
#: closed) leaves the world as it is, and reads are answered at once again.
CATCH_UP_S = 0.5
#: A read counts as ahead of the arm when it is more than this many of the arm's control cycles past its newest.
AHEAD_CYCLES = 3


@dataclass(frozen=True, slots=True)
class GelVolume:
    """One gel volume: an entry site on its flat surface (base frame, m) and its extent."""

    name: str
    entry_m: tuple[float, float, float]
    #: Half-width of the volume's footprint around the entry site (m): a tip outside it is not in this volume.
    radius_m: float = 0.03
    #: Gel thickness below the surface (m).
    depth_m: float = 0.20
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def tip_depth_m(self, tip: np.ndarray) -> float | None:
        """Depth of ``tip`` below this volume's surface (m; ≤ 0 above it), or None when outside its footprint."""
        n = np.asarray(self.normal, dtype=float)
        rel = tip - np.asarray(self.entry_m, dtype=float)
        depth = -float(rel @ n)
        lateral = rel + depth * n
        if float(np.linalg.norm(lateral)) > self.radius_m or depth > self.depth_m:
            return None
        return depth


#: Entry sites of the default scene's glass pipe: four separate gel volumes (the thesis' second setup, the depth series
#: ``protocols/thesis-depth-series.toml``), surfaces at z = 0.10 m.
DEFAULT_SITES: tuple[tuple[float, float, float], ...] = (
    (0.40, -0.12, 0.10),
    (0.40, -0.04, 0.10),
    (0.40, 0.04, 0.10),
    (0.40, 0.12, 0.10),
)
#: Entry points of the default scene's open gel block (the velocity series ``protocols/thesis-velocity-series.toml``):
#: 60 mm apart on one surface at z = 0.10 m, 100 mm in front of the pipe so the two never share gel.
BLOCK_SITES: tuple[tuple[float, float, float], ...] = tuple((0.30, y, 0.10) for y in (-0.12, -0.06, 0.0, 0.06, 0.12))
#: Footprint half-width of each block entry point (m): entries at least 15 mm apart count as fresh gel (the thesis'
#: rule), so the block is modelled as one fresh volume per entry point, each wide enough for a site measured a few
#: millimetres off, and narrower than half the 60 mm spacing so no two overlap.
BLOCK_ENTRY_RADIUS_M = 0.025


@dataclass(frozen=True, slots=True)
class GelScene:
    """The gel volumes on the table."""

    volumes: tuple[GelVolume, ...] = field(default_factory=tuple)

    @classmethod
    def default(cls) -> GelScene:
        """The simulated rig's table: the pipe's four volumes and the block's five entry points, so every site of the
        shipped protocols has gel under it and the two series can run one after the other on one rig."""
        pipe = [GelVolume(f"V{i + 1}", s) for i, s in enumerate(DEFAULT_SITES)]
        block = [GelVolume(f"B{i + 1}", s, radius_m=BLOCK_ENTRY_RADIUS_M) for i, s in enumerate(BLOCK_SITES)]
        return cls((*pipe, *block))

    @classmethod
    def from_sites(cls, sites: Sequence[Sequence[float]], radius_m: float = 0.03, depth_m: float = 0.20) -> GelScene:
        """A scene with one gel volume per entry site ``(x, y, z_surface)`` (base frame, m)."""
        return cls(
            tuple(
                GelVolume(f"site{i}", (float(s[0]), float(s[1]), float(s[2])), radius_m=radius_m, depth_m=depth_m)
                for i, s in enumerate(sites)
            )
        )

    @classmethod
    def from_config(cls, volumes: Sequence[GelVolumeConfig]) -> GelScene:
        """The scene a rig file's ``[[gel]]`` volumes describe."""
        return cls(tuple(GelVolume(v.name, v.entry_m, v.radius_m, v.depth_m, v.normal) for v in volumes))

    def as_config(self) -> tuple[GelVolumeConfig, ...]:
        """This scene as a rig file's ``[[gel]]`` volumes."""
        return tuple(GelVolumeConfig(name=v.name, entry_m=v.entry_m, radius_m=v.radius_m, depth_m=v.depth_m,
                                     normal=v.normal) for v in self.volumes)

    def with_gel_under(self, sites: Sequence[Sequence[float]], radius_m: float = BLOCK_ENTRY_RADIUS_M) -> GelScene:
        """This scene plus a fresh volume under each site ``(x, y, z_surface)`` that has no gel under it yet (for a
        layout of one's own: ``pcnl-rig sim serve --gel-under PROTOCOL``)."""
        volumes = list(self.volumes)
        for site in sites:
            if GelScene(tuple(volumes)).volume_under(site) is None:
                entry = (float(site[0]), float(site[1]), float(site[2]))
                volumes.append(GelVolume(f"extra{len(volumes) - len(self.volumes) + 1}", entry, radius_m=radius_m))
        return GelScene(tuple(volumes))

    def volume_under(self, point: Sequence[float], depth_mm: float = 1.0) -> GelVolume | None:
        """The first volume a tip pushed straight down from ``point`` (base frame, m) to ``depth_mm`` below it meets
        (checked every millimetre), or None: there is no gel under that point."""
        for k in range(1, max(1, math.ceil(depth_mm)) + 1):
            tip = np.asarray([point[0], point[1], point[2] - min(k, depth_mm) / 1000.0], dtype=float)
            for v in self.volumes:
                depth = v.tip_depth_m(tip)
                if depth is not None and depth > 0.0:
                    return v
        return None


@dataclass(frozen=True, slots=True)
class ContactState:
    """What the needle feels at one instant (for tests and live views)."""

    t_mono_ns: int = 0
    volume: str | None = None
    depth_m: float = 0.0
    velocity_m_s: float = 0.0
    axial_force_n: float = 0.0
    lateral_force_n: tuple[float, float] = (0.0, 0.0)


class World:
    """The shared scene stepped by the UR double and sampled by the FT300 double.

    :param scene: the gel volumes.
    :param params: model parameters (a :class:`pcnl_rig.model.ModelParams`, or a preset name).
    :param tool: the tool mounting (sensor frame, TCP offset, payload).
    :param dt_s: the model's step; longer control cycles are sub-stepped.
    """

    def __init__(
        self,
        scene: GelScene | None = None,
        params: ModelParams | str = "gel10",
        tool: ToolConfig | None = None,
        dt_s: float = 0.002,
    ) -> None:
        self.scene = scene if scene is not None else GelScene.default()
        self.params: ModelParams = model.model_params(params)
        self.tool = tool if tool is not None else ToolConfig()
        self.dt_s = dt_s
        self._lock = threading.Lock()
        self._stepped = threading.Condition(self._lock)  # notified whenever the arm's newest cycle moves on
        self._cycle_ns = 0  # the arm's control cycle: the shortest step between two of its cycles seen
        #: Sensor reads that had to wait for the arm to reach their time (the UR double held off the CPU).
        self.reads_waited = 0
        self._steppers = {v.name: model.InsertionStepper(self.params, dt_s=dt_s) for v in self.scene.volumes}
        self._last_t: dict[str, float] = {}
        self._last_depth: dict[str, float] = {}
        self._pose = Pose()
        self._state = ContactState()
        # The last second or so of (time, pose, contact), newest last: a sensor thread that runs late (a busy host)
        # still reads each frame at the frame's own time, as the real sensor samples on its own clock.
        self._history: deque[tuple[int, Pose, ContactState]] = deque(maxlen=HISTORY_STATES)
        # Lever arm from the sensor origin to the tip, in the sensor frame (both on the tool z axis by construction).
        self._tip_from_sensor_m = float(self.tool.tcp_offset[2] - self.tool.sensor_frame[2])

    # -- MotionWorld (called by the UR double every control cycle) -------------------------------------------------
    def set_tcp(self, t_mono_ns: int, pose: Pose, tcp_speed: tuple[float, ...]) -> None:
        """Advance the physics to ``t_mono_ns`` with the tip at ``pose`` moving at ``tcp_speed`` (base frame).

        A step longer than the model's (a CB3's 8 ms cycle, or cycles the UR double skipped while it was held off
        the CPU) is taken in model steps with the tip moved linearly between the two cycles, and each one is kept
        for the sensor: frames sampled meanwhile read the needle where it was then, not frozen before the skip and
        then jumped (a 104 ms hold of the UR double once hid a 160 mm/s needle's whole surface crossing).
        """
        with self._lock:
            last = self._history[-1] if self._history else None
        steps = []
        if last is not None:
            gap_ns = t_mono_ns - last[0]
            if gap_ns > 0 and (self._cycle_ns == 0 or gap_ns < self._cycle_ns):
                self._cycle_ns = gap_ns
            n = math.ceil(gap_ns / (self.dt_s * 1e9) - 1e-9) if 0 < gap_ns <= 1e9 else 1
            a, b = last[1].position, pose.position
            for k in range(1, n):
                x, y, z = (float(v) for v in a + k / n * (b - a))
                steps.append(self._step(last[0] + gap_ns * k // n, Pose(x, y, z, pose.rx, pose.ry, pose.rz), tcp_speed))
        steps.append(self._step(t_mono_ns, pose, tcp_speed))
        # The cycle is published whole, after its steps are computed: a sensor read woken part-way through a long
        # cycle would find the arm "close enough" to its time and read a step short of it (seen under load).
        with self._lock:
            self._history.extend(steps)
            _, self._pose, self._state = steps[-1]
            self._stepped.notify_all()

    def _step(self, t_mono_ns: int, pose: Pose, tcp_speed: tuple[float, ...]) -> tuple[int, Pose, ContactState]:
        """One model step with the tip at ``pose``: the history entry it makes (published by :meth:`set_tcp`)."""
        tip = pose.position
        axis = pose.tool_z()
        velocity = float(np.asarray(tcp_speed[:3], dtype=float) @ axis)
        t_s = t_mono_ns / 1e9
        active: ContactState | None = None
        for volume in self.scene.volumes:
            depth = volume.tip_depth_m(tip)
            if depth is None:
                continue
            out = self._advance(volume.name, t_s, depth, velocity)
            lateral = out.lateral_force_n
            state = ContactState(
                t_mono_ns,
                volume.name,
                depth,
                velocity,
                float(out.axial_force_n),
                (float(lateral[0]), float(lateral[1])),
            )
            if active is None or abs(state.axial_force_n) > abs(active.axial_force_n):
                active = state
        return t_mono_ns, pose, active if active is not None else ContactState(t_mono_ns, None, 0.0, velocity)

    def _at(self, t_mono_ns: int) -> tuple[Pose, ContactState]:
        """The pose and contact of the newest cycle at or before ``t_mono_ns``: the current ones for a read at or after
        the newest cycle, the oldest kept for a read before them all (call with the lock held)."""
        if not self._history or t_mono_ns >= self._history[-1][0]:
            return self._pose, self._state
        for t, pose, state in reversed(self._history):
            if t <= t_mono_ns:
                return pose, state
        return self._history[0][1], self._history[0][2]

    def wait_for_the_arm(self, t_mono_ns: int) -> bool:
        """Wait (bounded) until the arm has been stepped to about ``t_mono_ns``; True if it had to wait.

        The FT300 double calls this before the frames due at that time, so that the frames that fell due meanwhile
        go out together with the first, as the backlog a sensor's host reads in one go (the driver then stamps
        each a sensor period apart, at its own time).
        """
        with self._lock:
            return self._wait_for_the_arm(t_mono_ns)

    def _wait_for_the_arm(self, t_mono_ns: int) -> bool:
        """A read well past the arm's newest cycle, while the arm is being stepped on the host clock, waits (bounded)
        for the arm to get there: the UR double was held off the CPU, and the needle went on moving meanwhile (call
        with the lock held).  Read at once, the frame would show the needle frozen before the hold.
        """
        def behind() -> bool:
            newest = self._history[-1][0] if self._history else None
            return (newest is not None and t_mono_ns - newest > AHEAD_CYCLES * self._cycle_ns > 0
                    and monotonic_ns() - newest < CATCH_UP_S * 1e9)

        if not behind():
            return False
        self.reads_waited += 1
        self._stepped.wait_for(lambda: not behind(), CATCH_UP_S)
        return True

    def _advance(self, name: str, t_s: float, depth_m: float, velocity_m_s: float) -> StepOutput:
        """Step one volume's model to ``t_s``, sub-stepping a long control cycle with interpolated depth."""
        stepper = self._steppers[name]
        last_t = self._last_t.get(name)
        last_depth = self._last_depth.get(name, depth_m)
        self._last_t[name] = t_s
        self._last_depth[name] = depth_m
        if last_t is None or t_s - last_t > 1.0:
            # First contact with this volume, or a long pause: no history to interpolate over.
            return stepper.step(t_s, depth_m, velocity_m_s)
        n = max(1, math.ceil((t_s - last_t) / self.dt_s - 1e-9))
        out = stepper.last
        for k in range(1, n + 1):
            f = k / n
            out = stepper.step(last_t + f * (t_s - last_t), last_depth + f * (depth_m - last_depth), velocity_m_s)
        return out

    def tool_force_n(self) -> float:
        """Magnitude of the contact force on the tool (N): the UR double's protective-stop input."""
        with self._lock:
            s = self._state
        return math.hypot(s.axial_force_n, s.lateral_force_n[0], s.lateral_force_n[1])

    # -- WrenchSource (called by the FT300 double) -------------------------------------------------------------------
    def wrench_at(self, t_mono_ns: int) -> Wrench:
        """The true wrench in the sensor frame (N, N·m): contact force plus the payload's weight, no bias or noise."""
        with self._lock:
            self._wait_for_the_arm(t_mono_ns)
            pose, s = self._at(t_mono_ns)
        # Contact: axial resistance along −z, lateral forces along the sensor's x and y; they act at the tip.
        f_contact = np.array([s.lateral_force_n[0], s.lateral_force_n[1], -s.axial_force_n])
        r_tip = np.array([0.0, 0.0, self._tip_from_sensor_m])
        # Payload weight, rotated into the sensor frame (sensor axes = tool axes), acting at half the tip lever arm.
        rot = rotvec_to_matrix(pose.rotvec)
        f_gravity = rot.T @ np.array([0.0, 0.0, -self.tool.payload_kg * GRAVITY_M_S2])
        r_cm = r_tip / 2
        force = f_contact + f_gravity
        moment = np.cross(r_tip, f_contact) + np.cross(r_cm, f_gravity)
        return Wrench(*(float(v) for v in force), *(float(v) for v in moment))

    # -- introspection ----------------------------------------------------------------------------------------------
    @property
    def contact(self) -> ContactState:
        with self._lock:
            return self._state

    def reset(self) -> None:
        """Fresh gel in every volume."""
        with self._lock:
            for stepper in self._steppers.values():
                stepper.reset()
            self._last_t.clear()
            self._last_depth.clear()
            self._history.clear()
            self._state = ContactState()
