"""The FT300 driver's time rules, pure: the sensor's cadence, per-frame stamps within a burst, the stall default.

Why the stall default is 0.25 s (it was 0.05 s).  A stall is the reader seeing no valid frame for that long while it
is awake (the reader decides; a consumer thread never judges from the sample age, so a reader that was descheduled
and wakes to a backlog reports no stall: its first read returns the backlog).  What can hold frames back from an
awake reader on a healthy link: the USB adapter's latency timer (FTDI: 16 ms by default), the kernel's tty flip
buffer work, which runs in a worker thread that a loaded host delays like any other thread, and the reader's own
10 ms poll.  On the 2-core development machine, loaded by eight test runs at once, a thread asking for a 10 ms
sleep overslept by up to 22 ms in 60 s (p99.9 14 ms); the doubles there were seen descheduled for 100–350 ms.  50 ms
left one such hiccup between a healthy sensor and a reported stall; 0.25 s is 25 sensor periods, ten times the
latency timer plus the worst oversleep seen, and still trips within a quarter second of a sensor that really stopped.
It is the one FT300 staleness figure a rig file sets (``ft300.stall_timeout_s``).
"""

from __future__ import annotations

#: The sensor's stream period: 100 Hz.
SENSOR_PERIOD_NS = 10_000_000
#: Default time without a valid frame (reader awake) that counts as a stall; see the module docstring.
DEFAULT_STALL_S = 0.25


def burst_stamps(arrival_ns: int, previous_ns: int, n: int, period_ns: int = SENSOR_PERIOD_NS) -> list[int]:
    """Host monotonic stamps for ``n`` frames that arrived together at ``arrival_ns``.

    The sensor sent them ``period_ns`` apart, so the last gets the arrival time and each earlier one a period less;
    when that would reach back to or before the previous stamp (the frames came faster than 100 Hz, e.g. after the
    OS held them), they are spread evenly between the previous stamp and the arrival instead.  The stamps are
    strictly increasing after ``previous_ns`` (when time has moved at all) and never later than the arrival.

    :param previous_ns: the last stamp given (or the stream's start time).
    """
    if n <= 0:
        return []
    step = period_ns
    if arrival_ns - (n - 1) * step <= previous_ns:
        step = max(0, arrival_ns - previous_ns) // n
    return [arrival_ns - (n - 1 - i) * step for i in range(n)]


#: The longest hole, beyond one period, that a burst following on from the previous frame may fill: a longer one is
#: a stall (the same 0.25 s), and the stamps start again from the arrival.
MAX_FOLLOW_ON_HOLE_NS = int(DEFAULT_STALL_S * 1e9)
#: How long stamps may follow on from each other before one is taken from an arrival again.  Bounds what a sensor
#: clock that runs slow of 100 Hz can add up (100 ppm: 0.1 ms in a second) while the stamps follow the cadence.
MAX_FOLLOW_ON_SPAN_NS = 1_000_000_000


def follow_on_stamps(arrival_ns: int, previous_ns: int, n: int, period_ns: int = SENSOR_PERIOD_NS) -> list[int] | None:
    """Stamps for a burst that comes straight after the previous frame, placed at the sensor's cadence from it.

    Only for frames the caller knows follow on (no byte skipped since the previous frame, no restart): the sensor
    never pauses, so when :func:`burst_stamps` would leave a hole after the previous stamp (more than half a
    period, at most :data:`MAX_FOLLOW_ON_HOLE_NS`), the burst was held on its way (a USB adapter's latency timer, a
    busy host, the simulated sensor's own writer thread) and its frames were sampled a period apart right after the
    previous one.  Stamped from the arrival instead, its first frames would be placed the whole delay late and a
    record taken at speed would have a hole before them (a 160 mm/s needle crossed the 5 mm first-contact window in
    such a hole).  None when there is no such hole: stamp from the arrival.  Never later than the arrival.
    """
    if n <= 0:
        return None
    hole = (arrival_ns - (n - 1) * period_ns) - previous_ns - period_ns
    if not period_ns // 2 < hole <= MAX_FOLLOW_ON_HOLE_NS:
        return None
    return [previous_ns + (i + 1) * period_ns for i in range(n)]


class Backoff:
    """Reconnection delays: ``first_s``, doubling up to ``max_s``."""

    def __init__(self, first_s: float, max_s: float) -> None:
        self.first_s = first_s
        self.max_s = max(first_s, max_s)
        self._next = first_s

    def next_delay(self) -> float:
        delay = self._next
        self._next = min(self._next * 2, self.max_s)
        return delay
