"""Motion timing: how long a trapezoidal move takes, and the timeout a wait gets (duration + margin)."""

from __future__ import annotations

import math

#: Waits get this factor on the profile time plus a fixed margin (controller latency, program start).
TIMEOUT_FACTOR = 1.25
TIMEOUT_MARGIN_S = 2.0


def trapezoid_duration(distance: float, speed: float, accel: float) -> float:
    """Time of a rest-to-rest trapezoidal move (s); triangular when the distance is too short to reach ``speed``."""
    if distance <= 0:
        return 0.0
    if distance >= speed * speed / accel:
        return distance / speed + speed / accel
    return 2.0 * math.sqrt(distance / accel)


def motion_timeout(distance: float, speed: float, accel: float) -> float:
    """The timeout a wait for this move gets."""
    return TIMEOUT_FACTOR * trapezoid_duration(distance, speed, accel) + TIMEOUT_MARGIN_S
