"""One clock for the whole rig.

Every sample carries the host's monotonic time in nanoseconds taken at receipt (``time.monotonic_ns``); MCAP
``log_time`` is host wall-clock time in ns.  :class:`HostClock` maps between the two; :class:`DeviceClockFit` maps a
device's own clock (e.g. the RTDE ``timestamp``, controller uptime in seconds) onto host monotonic time, with offset
and drift, so device clocks are kept beside host time and never trusted alone.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

NS_PER_S = 1_000_000_000
#: The drift is estimated only from pairs spanning at least this much device time.
MIN_DRIFT_SPAN_S = 1.0
#: The drift is fitted through the least-delayed pair of each of this many consecutive stretches of the window.
ENVELOPE_SEGMENTS = 8


def monotonic_ns() -> int:
    """Host monotonic time in ns: the time base of every sample."""
    return time.monotonic_ns()


def wall_ns() -> int:
    """Host wall-clock time in ns since the Unix epoch."""
    return time.time_ns()


@dataclass(frozen=True, slots=True)
class HostClock:
    """A pair of simultaneous readings of the monotonic and wall clocks, to convert between them.

    Wall time can jump (NTP); monotonic cannot.  Converting with one anchor taken at the start of a run keeps a run's
    ``log_time`` values monotonic.
    """

    mono_anchor_ns: int
    wall_anchor_ns: int

    @classmethod
    def now(cls) -> HostClock:
        # Read monotonic on both sides of the wall-clock read and take the midpoint: the anchor error is then at most
        # half the (sub-microsecond) read time.
        m0 = time.monotonic_ns()
        w = time.time_ns()
        m1 = time.monotonic_ns()
        return cls(mono_anchor_ns=(m0 + m1) // 2, wall_anchor_ns=w)

    def to_wall_ns(self, mono_ns: int) -> int:
        """Wall-clock ns corresponding to a monotonic reading."""
        return self.wall_anchor_ns + (mono_ns - self.mono_anchor_ns)

    def to_mono_ns(self, wall_ns_: int) -> int:
        """Monotonic ns corresponding to a wall-clock reading."""
        return self.mono_anchor_ns + (wall_ns_ - self.wall_anchor_ns)


class DeviceClockFit:
    """Online fit of ``host_mono_ns ≈ offset + (1 + drift) · device_s · 1e9``.

    Each received package gives a pair (device time, host receipt time).  Receipt time = send time + a positive,
    jittery transport delay, so the *lower envelope* of the pairs is the best estimate of the true mapping.  The fit
    keeps a sliding window, and estimates drift by least squares through its lower envelope and the offset from the
    minimum residual (the packet that was delayed least).

    :param window: number of recent pairs kept.
    """

    def __init__(self, window: int = 2000) -> None:
        if window < 2:
            raise ValueError("window must be at least 2")
        self._pairs: deque[tuple[float, int]] = deque(maxlen=window)
        self._offset_ns: float | None = None
        self._drift: float = 0.0

    def reset(self) -> None:
        """Forget every pair (after a reconnect the controller clock may have restarted)."""
        self._pairs.clear()
        self._offset_ns = None
        self._drift = 0.0

    def add(self, device_s: float, host_mono_ns: int) -> None:
        """Add one (device time, host receipt time) pair and refresh the estimate."""
        self._pairs.append((device_s, host_mono_ns))
        n = len(self._pairs)
        if n == 1:
            self._offset_ns = host_mono_ns - device_s * NS_PER_S
            return
        # Recompute cheaply: refit drift every 64 pairs (drift changes slowly), offset on every pair.
        refit = n % 64 == 0 or n < 64
        if refit:
            self._refit_drift()
        scale = (1.0 + self._drift) * NS_PER_S
        candidate = host_mono_ns - device_s * scale
        if refit:
            # The offset belongs to one drift: after a refit, take the lower envelope again with the new one.
            self._offset_ns = min(h - d * scale for d, h in self._pairs)
        elif self._offset_ns is None or candidate < self._offset_ns:
            self._offset_ns = candidate

    def _refit_drift(self) -> None:
        """Drift from the lower envelope: the least-delayed pair of each of :data:`ENVELOPE_SEGMENTS` stretches.

        A least-squares line through every pair follows the delays too: on a busy host the packages of the last
        second can all arrive ~15 ms late, which tilted a 4 s fit by 3700 ppm (5660 ppm read for 2000).  One pair
        per stretch that got through quickly is enough for the envelope, and a busy host still lets some through.
        """
        n = len(self._pairs)
        if n < 2:
            return
        d0, h0 = self._pairs[0]
        if self._pairs[-1][0] - d0 < MIN_DRIFT_SPAN_S:
            # Over a short span, receipt jitter swamps any real drift: keep the previous estimate.
            return
        segments = min(ENVELOPE_SEGMENTS, n)
        lows: list[tuple[float, float]] = []
        for k in range(segments):
            lo, hi = k * n // segments, (k + 1) * n // segments
            best: tuple[float, float] | None = None
            for i in range(lo, hi):
                d, h = self._pairs[i]
                x, y = d - d0, (h - h0) / NS_PER_S
                if best is None or y - x < best[1] - best[0]:
                    best = (x, y)
            if best is not None:
                lows.append(best)
        m = len(lows)
        sx = sum(x for x, _ in lows)
        sy = sum(y for _, y in lows)
        sxx = sum(x * x for x, _ in lows)
        sxy = sum(x * y for x, y in lows)
        den = m * sxx - sx * sx
        if den <= 1e-12:
            return
        slope = (m * sxy - sx * sy) / den
        self._drift = slope - 1.0

    @property
    def ready(self) -> bool:
        """True once at least one pair was seen."""
        return self._offset_ns is not None

    @property
    def offset_ns(self) -> float:
        """Host monotonic ns at device time zero."""
        if self._offset_ns is None:
            raise RuntimeError("no clock pairs yet")
        return self._offset_ns

    @property
    def drift_ppm(self) -> float:
        """Device clock rate error, parts per million (positive: the device clock runs slow)."""
        return self._drift * 1e6

    def to_host_ns(self, device_s: float) -> int:
        """Host monotonic ns at which the device's clock read ``device_s``."""
        return int(self.offset_ns + device_s * (1.0 + self._drift) * NS_PER_S)
