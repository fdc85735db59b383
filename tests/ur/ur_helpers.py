"""Helpers for the UR tests (a module of its own: test modules cannot import one directory's conftest reliably)."""

from __future__ import annotations

from pcnl_rig.drivers.ur.ur5 import UR5
from pcnl_rig.sim_doubles.simrig import SIM_STALE_S, SIM_WATCHDOG_MIN_HZ
from pcnl_rig.sim_doubles.ur import URControllerDouble


def make_ur5(d: URControllerDouble, **kwargs: object) -> UR5:
    """A facade pointed at the double (not yet connected), with the simulated rig's watchdog and stale threshold: a
    busy test machine can hold this process off the CPU for longer than a hardware rig's 100 ms watchdog, and the
    double for longer than the driver's default 10 cycles (20 ms) of silence, after which the facade refuses to move
    and stops through the dashboard as well (tests of the watchdog or of staleness set their own)."""
    options: dict[str, object] = {"frequency_hz": d.frequency_hz, "watchdog_min_hz": SIM_WATCHDOG_MIN_HZ,
                                  "stale_cycles": round(SIM_STALE_S * d.frequency_hz)}
    options.update(kwargs)
    return UR5(d.host, rtde_port=d.rtde_port, dashboard_port=d.dashboard_port,
               secondary_port=d.secondary_port, **options)  # type: ignore[arg-type]
