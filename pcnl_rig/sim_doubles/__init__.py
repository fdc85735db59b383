"""Wire-level simulated devices backed by the needle–tissue model.

*sim*, not *mock*: a simulated UR controller (RTDE, dashboard and secondary-interface servers on 127.0.0.1) and a
simulated FT300 (a pseudo-terminal speaking Modbus RTU and the 100 Hz stream, plus the URCap sockets), sharing one
:class:`~pcnl_rig.sim_doubles.world.World`.  :class:`~pcnl_rig.sim_doubles.simrig.SimRig` starts both.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pcnl_rig.sim_doubles.simrig import SimRig
    from pcnl_rig.sim_doubles.world import GelScene, World

__all__ = ["GelScene", "SimRig", "World"]


def __getattr__(name: str) -> Any:
    # Lazy, so that importing one double does not import the model and the other double.
    if name == "SimRig":
        from pcnl_rig.sim_doubles.simrig import SimRig

        return SimRig
    if name in ("GelScene", "World"):
        from pcnl_rig.sim_doubles import world

        return getattr(world, name)
    raise AttributeError(name)
