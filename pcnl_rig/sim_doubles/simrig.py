"""SimRig: the whole simulated rig in one context manager.

Starts the simulated UR controller (TCP servers on 127.0.0.1, ephemeral ports) and the simulated FT300 (a fresh
pseudo-terminal, plus its URCap sockets) around one shared :class:`~pcnl_rig.sim_doubles.world.World`, and yields a
:class:`~pcnl_rig.config.RigConfig` pointing at them.  Code above the drivers cannot tell it from hardware except by
the addresses in that rig configuration.  ``pcnl-rig sim serve`` runs the same thing as a process.
"""

from __future__ import annotations

import math
from contextlib import ExitStack
from dataclasses import dataclass
from types import TracebackType
from typing import TYPE_CHECKING, Any

from pcnl_rig.config import LimitsConfig, RigConfig, ToolConfig, rig_from_dict
from pcnl_rig.records import Pose
from pcnl_rig.sim_doubles.ft300 import FT300Double
from pcnl_rig.sim_doubles.ur import URControllerDouble
from pcnl_rig.sim_doubles.world import GelScene, World

if TYPE_CHECKING:
    from pcnl_rig.model import ModelParams

#: Stream timing of a rig file for the doubles.  The doubles run as ordinary processes on a general-purpose, often
#: virtual and shared, machine, which can deschedule them where a real controller and sensor never pause: 100–350 ms
#: with a bare 10 ms sleep loop, and a 1003 ms gap in the FT300 double's stream at load average 9–10 on 2 cores (a
#: README flow test, which then tripped on stale_force).  So the simulated rig allows 2 s of silence before a stream
#: counts as stale and feeds the control program's watchdog at ≥ 1 Hz (the least the rig file allows).  Injected
#: stalls and drops still trip it; a rig file for hardware keeps its own, tight values (100 ms, 10 Hz).  The drivers'
#: own stall detection follows the same limits (one limit per stream, in the rig file's [limits]).
SIM_STALE_S = 2.0
SIM_WATCHDOG_MIN_HZ = 1.0

#: The rig-file name of a simulated rig around the default scene (``pcnl-rig sim serve``); another scene gets another
#: name.  Names are for people: what a dry run knows of the gel comes from the rig file's ``[[gel]]`` volumes.
SIM_RIG_NAME = "simulated-rig"
CUSTOM_SCENE_RIG_NAME = "simulated-rig-custom-scene"

#: The arm starts 50 mm above the first site, needle pointing straight down (tool z = −base z).
DEFAULT_STANDOFF_M = 0.05
NEEDLE_DOWN_ROTVEC = (math.pi, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class SimAddresses:
    """Where the doubles serve (what ``pcnl-rig sim serve`` prints as JSON)."""

    host: str
    rtde_port: int | None
    dashboard_port: int | None
    secondary_port: int | None
    ft300_port: str | None
    urcap_stream_port: int | None
    urcap_command_port: int | None
    #: Everything the UR double serves (primary, real-time, read-only ports, version), when it runs.
    ur_endpoints: dict[str, Any] | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "ur": None
            if self.rtde_port is None
            else {
                "host": self.host,
                "rtde_port": self.rtde_port,
                "dashboard_port": self.dashboard_port,
                "secondary_port": self.secondary_port,
                **(self.ur_endpoints or {}),
            },
            "ft300": None
            if self.ft300_port is None
            else {
                "port": self.ft300_port,
                "urcap_host": "127.0.0.1",
                "urcap_stream_port": self.urcap_stream_port,
                "urcap_command_port": self.urcap_command_port,
            },
        }


class SimRig:
    """Both simulated devices around one world.

    :param scene: the gel volumes (default: :meth:`GelScene.default`, gel under every site of the shipped protocols).
    :param params: model parameters or a preset name (default ``"gel10"``, 10 % ballistic gel).
    :param seed: seeds every source of noise and every injected fault.
    :param ur_frequency_hz: 125 (CB3) or 500 (e-Series).
    :param with_ur, with_ft300: start only one double (``sim serve --only``).
    :param ur_options, ft300_options: passed to the doubles (fault injection, ports, noise).
    """

    def __init__(
        self,
        scene: GelScene | None = None,
        params: ModelParams | str = "gel10",
        *,
        seed: int = 0,
        ur_frequency_hz: float = 125.0,
        tool: ToolConfig | None = None,
        limits: LimitsConfig | None = None,
        with_ur: bool = True,
        with_ft300: bool = True,
        ur_options: dict[str, Any] | None = None,
        ft300_options: dict[str, Any] | None = None,
    ) -> None:
        self.scene = scene if scene is not None else GelScene.default()
        self.tool = tool if tool is not None else ToolConfig()
        self.limits = limits if limits is not None else LimitsConfig()
        self.world = World(self.scene, params, self.tool)
        self.seed = seed
        self.ur_frequency_hz = ur_frequency_hz
        self._with_ur = with_ur
        self._with_ft300 = with_ft300
        self._ur_options = dict(ur_options or {})
        self._ft300_options = dict(ft300_options or {})
        self._stack = ExitStack()
        self.ur: Any = None
        self.ft300: Any = None
        self.rig: RigConfig = RigConfig()

    def home_pose(self) -> Pose:
        """Where the arm starts: above the first site at the stand-off, needle down."""
        x, y, z = self.scene.volumes[0].entry_m if self.scene.volumes else (0.4, 0.0, 0.1)
        return Pose(x, y, z + DEFAULT_STANDOFF_M, *NEEDLE_DOWN_ROTVEC)

    def __enter__(self) -> SimRig:
        try:
            if self._with_ur:
                options: dict[str, Any] = {
                    "frequency_hz": self.ur_frequency_hz,
                    "seed": self.seed,
                    "initial_pose": self.home_pose(),
                    "tcp_offset": tuple(self.tool.tcp_offset),
                }
                options.update(self._ur_options)
                self.ur = self._stack.enter_context(URControllerDouble(self.world, **options))
            if self._with_ft300:
                ft_options: dict[str, Any] = {"seed": self.seed}
                ft_options.update(self._ft300_options)
                self.ft300 = self._stack.enter_context(FT300Double(self.world, **ft_options))
            self.rig = self._build_rig()
        except BaseException:
            self._stack.close()
            raise
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._stack.close()

    @property
    def addresses(self) -> SimAddresses:
        return SimAddresses(
            host=self.ur.host if self.ur is not None else "127.0.0.1",
            rtde_port=self.ur.rtde_port if self.ur is not None else None,
            dashboard_port=self.ur.dashboard_port if self.ur is not None else None,
            secondary_port=self.ur.secondary_port if self.ur is not None else None,
            ft300_port=self.ft300.port_path if self.ft300 is not None else None,
            urcap_stream_port=self.ft300.urcap_stream_port if self.ft300 is not None else None,
            urcap_command_port=self.ft300.urcap_command_port if self.ft300 is not None else None,
            ur_endpoints=self.ur.endpoints() if self.ur is not None else None,
        )

    def _build_rig(self) -> RigConfig:
        a = self.addresses
        robot: dict[str, Any] = {
            "host": a.host,
            "rtde_frequency_hz": self.ur_frequency_hz,
            "watchdog_min_hz": SIM_WATCHDOG_MIN_HZ,
        }
        if a.rtde_port is not None:
            robot.update(rtde_port=a.rtde_port, dashboard_port=a.dashboard_port, secondary_port=a.secondary_port)
        ft300: dict[str, Any] = {
            "transport": "serial",
            "port": a.ft300_port or "auto",
            "urcap_host": "127.0.0.1",  # the FT300 double's URCap sockets stay on 127.0.0.1
        }
        if a.urcap_stream_port is not None:
            ft300.update(urcap_stream_port=a.urcap_stream_port, urcap_command_port=a.urcap_command_port)
        return rig_from_dict(
            {
                "name": SIM_RIG_NAME if self.scene == GelScene.default() else CUSTOM_SCENE_RIG_NAME,
                "robot": robot,
                "ft300": ft300,
                "tool": self.tool.model_dump(),
                "gel": [v.model_dump() for v in self.scene.as_config()],
                "limits": self.limits.model_copy(
                    update={
                        "force_stale_s": max(self.limits.force_stale_s, SIM_STALE_S),
                        "robot_stale_s": max(self.limits.robot_stale_s, SIM_STALE_S),
                    }
                ).model_dump(),
            },
            source="<SimRig>",
        )
