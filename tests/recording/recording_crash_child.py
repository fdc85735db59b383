"""Child process of the crash test: records at rig rates in real time until it is killed.

Prints ``READY`` once the file is open, then one line ``SENT <t_mono_ns> <wrench_index>`` per tenth of a second: the
newest sample handed to the recorder.  Sample ``i`` of the wrench stream carries ``fx = i`` so the parent can check
that what survives is a contiguous prefix.
"""

from __future__ import annotations

import sys
import time

from pcnl_rig.recording import Recorder
from pcnl_rig.records import Pose, RobotState, Wrench, WrenchSample
from pcnl_rig.timebase import monotonic_ns


def main(path: str) -> None:
    rec = Recorder(path, run_start={"run_id": "crash-test"}, flush_interval_s=1.0)
    rec.phase("insert", trial=1)
    print("READY", flush=True)
    i = 0
    next_report = monotonic_ns()
    start = monotonic_ns()
    while True:
        # 500 Hz wrench, 125 Hz robot state and needle, paced on the monotonic clock.
        due = start + i * 2_000_000
        now = monotonic_ns()
        if due > now:
            time.sleep((due - now) / 1e9)
        t = monotonic_ns()
        rec.record_wrench(WrenchSample(t, Wrench(float(i), 0.0, -0.001 * i)), Wrench(float(i), 0.0, 0.0))
        if i % 4 == 0:
            rec.record_robot_state(RobotState(t, t / 1e9, Pose(0.4, 0.1, 0.3 - 1e-6 * i, 0.0, 3.14, 0.0)))
            rec.record_needle(t, 0.002 * i, 5.0, 0.001 * i)
        if t >= next_report:
            print(f"SENT {t} {i}", flush=True)
            next_report = t + 100_000_000
        i += 1


if __name__ == "__main__":
    main(sys.argv[1])
